"""RMAPPO: recurrent MAPPO (Yu et al. 2022), the on-policy baseline of the paper's figures.

A shared recurrent actor pi(u_i | tau_i) (the agent RNN and a linear head over the masked
actions) and a centralised value V(s) on the global state, trained by PPO on the latest
episodes with GAE(gamma, lambda) advantages, standardised per batch, and value
normalisation (the critic regresses on returns standardised by running moments, as
MAPPO's ValueNorm).

On-policy through the same service: actors sample u_i ~ pi (evaluation: the argmax), and
each episode carries the behaviour policy's log-probabilities in the schema's per-factor
field: one factor per agent (``adjacency`` = identity, M = N) whose ``graph_logp`` is
log pi(u_i | tau_i). The learner keeps the latest ``replay.graph_episodes`` episodes (the
graph buffer, as for DDFG's graph policy) and hands them to ``graph_update`` every round;
the Q replay's ``update`` steps are no-ops here. ``algo.epsilon_*`` are not used (actions
are sampled from pi).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from ddfg.algos import register
from ddfg.algos.base import Algorithm, RecurrentPolicy, load_optimizer
from ddfg.algos.batch import Batch
from ddfg.algos.ops import gae, masked_mean, prev_actions
from ddfg.method.networks import AgentRNN
from ddfg.settings import AlgoConfig


@dataclass
class RMAPPOSettings(AlgoConfig):
    lr_actor: float = 5e-4
    lr_critic: float = 5e-4
    ppo_epochs: int = 5
    ppo_clip: float = 0.2
    gae_lambda: float = 0.95
    entropy_coef: float = 0.01
    value_coef: float = 1.0
    value_norm: bool = True
    """Regress V on returns standardised by running moments (MAPPO's ValueNorm)."""
    critic_hidden: int = 64

    def validate(self) -> None:
        super().validate()
        for k in ("lr_actor", "lr_critic"):
            self.need(getattr(self, k) > 0, k, "learning rates must be > 0")
        self.need(self.ppo_epochs >= 1, "ppo_epochs", "must be >= 1")
        self.need(0 < self.ppo_clip < 1, "ppo_clip", "must be in (0, 1)")
        self.need(0 <= self.gae_lambda <= 1, "gae_lambda", "must be in [0, 1]")


def masked_log_softmax(logits: Tensor, avail: Tensor) -> Tensor:
    """log pi over the available actions (unavailable: -inf)."""
    return torch.log_softmax(logits.masked_fill(~avail, float("-inf")), dim=-1)


class RMAPPOPolicy(RecurrentPolicy):
    """The shared recurrent actor (what actors run)."""

    def __init__(self, cfg, spec):
        super().__init__()
        a = cfg.algo
        self.rnn = AgentRNN.of(a, spec)
        self.head = nn.Linear(a.hidden_dim, spec.n_actions)
        nn.init.orthogonal_(self.head.weight, gain=0.01)  # a near-uniform start
        nn.init.zeros_(self.head.bias)
        self.n_agents = spec.n_agents
        self.n_factors = spec.n_agents  # one factor per agent: its action's log-prob
        self.register_buffer("eye", torch.eye(spec.n_agents, dtype=torch.bool), persistent=False)

    def initial_state(self, batch: int) -> Tensor:
        return self.rnn.initial_state(batch)

    def log_probs(self, obs: Tensor, actions: Tensor, avail: Tensor) -> Tensor:
        """Whole episodes -> log pi [B, T+1, N, A] (the RNN reads the previous actions)."""
        return masked_log_softmax(self.head(self.rnn(obs, prev_actions(actions))), avail)

    def decide(self, h, state, avail, alive, *, epsilon, greedy_graph, generator):
        logp = masked_log_softmax(self.head(h), avail)  # [G, N, A]
        if epsilon <= 0:  # evaluation: the most probable action
            actions = logp.argmax(dim=-1)
        else:
            flat = logp.exp().reshape(-1, logp.shape[-1])
            actions = torch.multinomial(flat, 1, generator=generator).reshape(logp.shape[:-1])
        taken = logp.gather(-1, actions.unsqueeze(-1)).squeeze(-1)  # [G, N]
        return actions, self.eye.expand(h.shape[0], -1, -1), taken


class Critic(nn.Module):
    """V(s): an MLP on the global state."""

    def __init__(self, state_dim: int, hidden: int):
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(state_dim, hidden),
            nn.ReLU(),
            nn.Linear(hidden, hidden),
            nn.ReLU(),
            nn.Linear(hidden, 1),
        )

    def forward(self, state: Tensor) -> Tensor:
        return self.net(state.float()).squeeze(-1)


class RunningMoments(nn.Module):
    """Running mean and variance of the value targets (their buffers are checkpointed)."""

    def __init__(self, beta: float = 0.99999):
        super().__init__()
        self.beta = beta
        self.register_buffer("mean", torch.zeros(()))
        self.register_buffer("mean_sq", torch.zeros(()))
        self.register_buffer("debias", torch.zeros(()))

    def update(self, x: Tensor) -> None:
        b = self.beta
        self.mean.mul_(b).add_(x.mean() * (1 - b))
        self.mean_sq.mul_(b).add_((x**2).mean() * (1 - b))
        self.debias.mul_(b).add_(1 - b)

    def stats(self) -> tuple[Tensor, Tensor]:
        d = self.debias.clamp(min=1e-5)
        mean, mean_sq = self.mean / d, self.mean_sq / d
        return mean, (mean_sq - mean**2).clamp(min=1e-2).sqrt()

    def normalise(self, x: Tensor) -> Tensor:
        mean, std = self.stats()
        return (x - mean) / std

    def denormalise(self, x: Tensor) -> Tensor:
        mean, std = self.stats()
        return x * std + mean


def ppo_losses(
    logp_all: Tensor,
    actions: Tensor,
    old_logp: Tensor,
    adv: Tensor,
    alive_mask: Tensor,
    *,
    clip: float,
) -> tuple[Tensor, Tensor, Tensor]:
    """PPO's clipped policy loss and the mean entropy over the agents' valid steps ->
    (policy loss, entropy, mean |ratio - 1|). logp_all [B, T, N, A] (now), actions
    Long[B, T, N], old_logp [B, T, N] (behaviour), adv [B, T] (shared by the agents),
    alive_mask [B, T, N]."""
    logp = logp_all.gather(-1, actions.unsqueeze(-1)).squeeze(-1)
    ratio = torch.exp(logp - old_logp)
    a = adv.unsqueeze(-1).expand_as(ratio)
    surrogate = torch.min(ratio * a, ratio.clamp(1 - clip, 1 + clip) * a)
    p = logp_all.exp()
    ent = -(p * torch.where(p > 0, logp_all, torch.zeros_like(logp_all))).sum(-1)
    dev = masked_mean((ratio.detach() - 1).abs(), alive_mask)
    return -masked_mean(surrogate, alive_mask), masked_mean(ent, alive_mask), dev


@register("rmappo", settings=RMAPPOSettings)
class RMAPPO(Algorithm):
    uses_graph_buffer = True  # the latest episodes, on-policy
    policy_cls = RMAPPOPolicy

    def __init__(self, cfg, spec):
        super().__init__(cfg, spec)
        a = cfg.algo
        self.net = self.policy_cls(cfg, spec)
        self.critic = Critic(spec.state_dim, a.critic_hidden)
        self.value_norm = RunningMoments()
        self.actor_opt = torch.optim.Adam(self.net.parameters(), lr=a.lr_actor, eps=a.adam_eps)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=a.lr_critic, eps=a.adam_eps)

    def update(self, batch: Batch, schedules=None) -> dict[str, float]:
        return {}  # on-policy: all training is in graph_update, on the latest episodes

    def advantages(self, batch: Batch) -> tuple[Tensor, Tensor]:
        """(standardised GAE [B, T], value targets [B, T]) with the critic as it is now."""
        a = self.cfg.algo
        mask = batch.mask.float()
        with torch.no_grad():
            v = self.critic(batch.state)  # [B, T+1], normalised units when value_norm
            if a.value_norm:
                v = self.value_norm.denormalise(v)
            cont = 1.0 - batch.terminated.float()
            delta = batch.rewards + a.gamma * cont * v[:, 1:] - v[:, :-1]
            adv = gae(delta.unsqueeze(-1), mask, a.gamma * a.gae_lambda).squeeze(-1)
            returns = adv + v[:, :-1]
            mean = masked_mean(adv, mask)
            std = masked_mean((adv - mean).pow(2), mask).sqrt()
        return (adv - mean) / (std + 1e-8), returns

    def graph_update(self, batch: Batch) -> dict[str, float]:
        """PPO epochs on the latest episodes: the actor on the clipped surrogate with an
        entropy bonus, the critic on the (normalised) returns."""
        a = self.cfg.algo
        T = batch.T
        adv, returns = self.advantages(batch)
        mask = batch.mask.float()
        alive = (batch.alive[:, :T] & batch.mask.unsqueeze(-1)).float()
        old = batch.graph_logp[:, :T]  # [B, T, N]: log pi_behaviour(u_i | tau_i)
        if a.value_norm:
            self.value_norm.update(returns[batch.mask])
            target = self.value_norm.normalise(returns)
        else:
            target = returns
        stats = {}
        for _ in range(a.ppo_epochs):
            logp_all = self.net.log_probs(batch.obs, batch.actions, batch.avail)[:, :T]
            pg, ent, dev = ppo_losses(logp_all, batch.actions, old, adv, alive, clip=a.ppo_clip)
            self.actor_opt.zero_grad(set_to_none=True)
            (pg - a.entropy_coef * ent).backward()
            gn = nn.utils.clip_grad_norm_(self.net.parameters(), a.grad_clip_q)
            self.actor_opt.step()
            v = self.critic(batch.state[:, :T])
            loss_v = masked_mean((v - target).pow(2), mask)
            self.critic_opt.zero_grad(set_to_none=True)
            (a.value_coef * loss_v).backward()
            nn.utils.clip_grad_norm_(self.critic.parameters(), a.grad_clip_q)
            self.critic_opt.step()
            stats = {
                "loss_actor": pg.item(),
                "loss_v": loss_v.item(),
                "policy_entropy": ent.item(),
                "ppo_ratio_dev": dev.item(),
                "grad_norm_actor": float(gn),
            }
        return stats

    def state_dict(self) -> dict:
        return {
            "net": self.net.state_dict(),
            "critic": self.critic.state_dict(),
            "value_norm": self.value_norm.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
        }

    def load_state_dict(self, state: dict) -> None:
        self.net.load_state_dict(state["net"])
        self.critic.load_state_dict(state["critic"])
        self.value_norm.load_state_dict(state["value_norm"])
        load_optimizer(self.actor_opt, state["actor_opt"])
        load_optimizer(self.critic_opt, state["critic_opt"])


__all__ = ["RMAPPO", "RMAPPOPolicy", "RMAPPOSettings", "ppo_losses"]
