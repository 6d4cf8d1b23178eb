"""MADDPG for discrete actions (Lowe et al., 2017): Gumbel-softmax actors, a central critic.

Actors. One recurrent actor shared by all agents (``AgentRNN``: observation, previous action
and agent id in, so agents can still act differently) with a linear head to logits over the
A actions; unavailable actions are masked out of every use of the logits.

Acting (``MADDPGPolicy.act``), and what the actors' ``epsilon`` means here:
- ``epsilon == 0`` (evaluation, and the actor's bookkeeping call on a final observation):
  greedy, the argmax of the masked logits;
- ``epsilon > 0`` (training): a hard Gumbel-softmax sample of each agent's masked logits (a
  sample of softmax(logits) by the Gumbel-max trick), then, with probability epsilon per
  agent, a uniformly random available action instead. The paper explores epsilon-greedily
  with the same schedule for every algorithm, so MADDPG keeps it on top of its own sampling.
  Because 0 means greedy, ``algo.epsilon_finish`` must stay > 0 for training to keep sampling.

Critic. One team critic Q(s, u_1..u_N): an MLP on the global state and all agents' one-hot
actions (the reward is the team's, so per-agent critics would all learn the same function).
  TD:    y = r + gamma * (1 - terminated) * Q'(s', onehot(u')),  u'_i ~ GumbelHard(pi'_i(s'))
         where pi' / Q' are the target actors / critic; truncation bootstraps.
  loss:  mean over valid steps of (Q(s, u) - y)^2, u the buffer's joint action.
Actor. For each agent i, its own action replaced by the straight-through hard Gumbel-softmax
sample of its current logits, the other agents' actions *from the buffer* (MADDPG's
Q_i(x, a_1, .., mu_i(o_i), .., a_N)):
  loss:  -mean_{t,i} Q(s_t, u_{-i}, g_i) + action_reg * mean(logits^2).
The critic is frozen during the actor step. Both steps clip gradients at ``grad_clip_q``.
Targets move softly, target <- (1 - tau) target + tau online, after every gradient step
(``target_update_episodes`` is not used). There is no factor graph: ``n_factors`` is 0.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from ddfg.algos import register
from ddfg.algos.base import Algorithm, RecurrentPolicy, epsilon_greedy, load_optimizer
from ddfg.algos.batch import Batch
from ddfg.algos.ops import masked_mean, prev_actions
from ddfg.method.networks import AgentRNN
from ddfg.settings import AlgoConfig

MASKED_LOGIT = -1e9  # unavailable actions: softmax weight exactly 0, never an argmax


def masked_logits(logits: Tensor, avail: Tensor) -> Tensor:
    """logits [..., A], avail Bool[..., A] -> logits with unavailable actions at -1e9."""
    return logits.masked_fill(~avail, MASKED_LOGIT)


def gumbel_softmax_hard(
    logits: Tensor, avail: Tensor, temperature: float, generator: torch.Generator | None = None
) -> tuple[Tensor, Tensor]:
    """Straight-through hard Gumbel-softmax over the available actions.

    logits [..., A], avail Bool[..., A] -> (y [..., A], index Long[...]). With g ~ Gumbel(0, 1)
    and z = masked logits, index = argmax(z + g) (a sample of softmax(z)); y is exactly
    one-hot(index) in the forward pass and has the gradient of softmax((z + g) / temperature).
    """
    z = masked_logits(logits, avail)
    u = torch.rand(z.shape, generator=generator, device=z.device)
    g = -torch.log(-torch.log(u.clamp(min=torch.finfo(u.dtype).tiny)))
    noisy = z + g
    soft = torch.softmax(noisy / temperature, dim=-1)
    index = noisy.argmax(dim=-1)
    hard = nn.functional.one_hot(index, z.shape[-1]).to(soft.dtype)
    # soft - soft.detach() is exactly 0 forward: the sample stays exactly one-hot
    return hard + (soft - soft.detach()), index


class MADDPGPolicy(RecurrentPolicy):
    """Inference-time MADDPG: the shared recurrent actor (what actors run and receive)."""

    def __init__(self, cfg, spec):
        super().__init__()
        a = cfg.algo
        self.n_actions, self.temperature = spec.n_actions, a.gumbel_temperature
        self.rnn = AgentRNN.of(a, spec)
        self.head = nn.Linear(a.hidden_dim, spec.n_actions)
        # near-uniform initial policy (the lineage's output gain 0.01)
        nn.init.orthogonal_(self.head.weight, gain=0.01)
        nn.init.zeros_(self.head.bias)

    def initial_state(self, batch: int) -> Tensor:
        return self.rnn.initial_state(batch)

    def logits(self, obs: Tensor, actions: Tensor) -> Tensor:
        """Whole episodes: obs [B, T+1, N, O], actions Long[B, T, N] -> logits [B, T+1, N, A]
        (the RNN reads the previous actions from the buffer)."""
        return self.head(self.rnn(obs, prev_actions(actions)))

    def decide(self, h, state, avail, alive, *, epsilon, greedy_graph, generator):
        logits = self.head(h)
        if epsilon <= 0:
            return masked_logits(logits, avail).argmax(dim=-1), None, None
        _, actions = gumbel_softmax_hard(logits, avail, self.temperature, generator)
        return epsilon_greedy(actions, avail, epsilon, generator), None, None


class TeamCritic(nn.Module):
    """Q(s, u_1..u_N): MLP on the state and the agents' one-hot (or relaxed) actions."""

    def __init__(self, state_dim: int, n_agents: int, n_actions: int, hidden_dim: int):
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(state_dim + n_agents * n_actions, hidden_dim),
            nn.ReLU(),
            nn.Linear(hidden_dim, hidden_dim),
            nn.ReLU(),
            nn.Linear(hidden_dim, 1),
        )

    def forward(self, state: Tensor, joint: Tensor) -> Tensor:
        """state [..., S], joint [..., N, A] -> Q [...]."""
        x = torch.cat([state.float(), joint.flatten(-2)], dim=-1)
        return self.net(x).squeeze(-1)


def soft_update(target: nn.Module, online: nn.Module, tau: float) -> None:
    """target <- (1 - tau) * target + tau * online, parameter by parameter."""
    with torch.no_grad():
        for pt, p in zip(target.parameters(), online.parameters(), strict=True):
            pt.lerp_(p, tau)


@dataclass
class MADDPGSettings(AlgoConfig):
    lr_actor: float = 5e-4
    """Actor learning rate (the critic uses lr_q)."""
    maddpg_tau: float = 0.01
    """Soft target update rate per gradient step."""
    gumbel_temperature: float = 1.0
    maddpg_action_reg: float = 1e-3
    """Weight of the actor-logit regulariser."""

    def validate(self) -> None:
        super().validate()
        self.need(self.lr_actor > 0, "lr_actor", "learning rates must be > 0")
        self.need(0 < self.maddpg_tau <= 1, "maddpg_tau", "must be in (0, 1]")
        self.need(self.gumbel_temperature > 0, "gumbel_temperature", "must be > 0")


@register("maddpg", settings=MADDPGSettings)
class MADDPG(Algorithm):
    policy_cls = MADDPGPolicy

    def __init__(self, cfg, spec):
        super().__init__(cfg, spec)
        a = cfg.algo
        self.actor = self.policy_cls(cfg, spec)
        self.critic = TeamCritic(spec.state_dim, spec.n_agents, spec.n_actions, a.hidden_dim)
        self.target_actor = copy.deepcopy(self.actor)
        self.target_critic = copy.deepcopy(self.critic)
        self.target_actor.requires_grad_(False)
        self.target_critic.requires_grad_(False)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=a.lr_actor, eps=a.adam_eps)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=a.lr_q, eps=a.adam_eps)
        self.steps = 0  # gradient steps (= soft target updates)

    @property
    def acting_net(self) -> MADDPGPolicy:
        return self.actor

    def soft_update(self) -> None:
        tau = self.cfg.algo.maddpg_tau
        soft_update(self.target_actor, self.actor, tau)
        soft_update(self.target_critic, self.critic, tau)

    def update(self, batch: Batch, schedules=None) -> dict[str, float]:
        """One critic step, one actor step, one soft target update. batch: obs [B,T+1,N,O],
        state [B,T+1,S], avail [B,T+1,N,A], alive [B,T+1,N], actions [B,T,N], rewards [B,T],
        terminated [B,T], mask [B,T]."""
        stats = self.critic_step(batch)
        stats.update(self.actor_step(batch))
        self.soft_update()
        self.steps += 1
        return stats

    def critic_step(self, batch: Batch) -> dict[str, float]:
        a = self.cfg.algo
        obs, actions = batch.obs, batch.actions.long()
        state, avail = batch.state.float(), batch.avail.bool()
        mask, rewards = batch.mask.float(), batch.rewards.float()
        cont = 1.0 - batch.terminated.float()
        T = actions.shape[1]
        taken = nn.functional.one_hot(actions, self.spec.n_actions).float()
        q = self.critic(state[:, :T], taken)  # [B, T]
        with torch.no_grad():
            logits_next = self.target_actor.logits(obs, actions)[:, 1:]
            u_next, _ = gumbel_softmax_hard(logits_next, avail[:, 1:], a.gumbel_temperature)
            y = rewards + a.gamma * cont * self.target_critic(state[:, 1:], u_next)
        loss = masked_mean((q - y).pow(2), mask)
        self.critic_opt.zero_grad(set_to_none=True)
        loss.backward()
        gn = nn.utils.clip_grad_norm_(self.critic.parameters(), a.grad_clip_q)
        self.critic_opt.step()
        return {
            "loss_q": loss.item(),
            "grad_norm_q": float(gn),
            "q_taken_mean": masked_mean(q.detach(), mask).item(),
        }

    def actor_step(self, batch: Batch) -> dict[str, float]:
        a = self.cfg.algo
        obs, actions = batch.obs, batch.actions.long()
        state, avail = batch.state.float(), batch.avail.bool()
        B, T, N = actions.shape
        A = self.spec.n_actions
        logits = self.actor.logits(obs, actions)[:, :T]  # [B, T, N, A]
        own, _ = gumbel_softmax_hard(logits, avail[:, :T], a.gumbel_temperature)
        # row i: agent i's sampled action, every other agent's action from the buffer
        taken = nn.functional.one_hot(actions, A).float()
        eye = torch.eye(N).view(1, 1, N, N, 1)
        joint = taken.unsqueeze(2) * (1 - eye) + own.unsqueeze(2) * eye  # [B, T, N, N, A]
        self.critic.requires_grad_(False)
        try:
            q_pi = self.critic(state[:, :T].unsqueeze(2).expand(-1, -1, N, -1), joint)
        finally:
            self.critic.requires_grad_(True)
        weight = batch.mask.float().unsqueeze(-1) * batch.alive[:, :T].float()
        objective = masked_mean(q_pi, weight)
        reg = masked_mean(logits.pow(2).mean(-1), weight)
        loss = -objective + a.maddpg_action_reg * reg
        self.actor_opt.zero_grad(set_to_none=True)
        loss.backward()
        gn = nn.utils.clip_grad_norm_(self.actor.parameters(), a.grad_clip_q)
        self.actor_opt.step()
        return {
            "loss_actor": loss.item(),
            "actor_q_mean": objective.item(),
            "actor_logit_sq": reg.item(),
            "grad_norm_actor": float(gn),
        }

    def state_dict(self) -> dict:
        return {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "target_actor": self.target_actor.state_dict(),
            "target_critic": self.target_critic.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "steps": self.steps,
        }

    def load_state_dict(self, state: dict) -> None:
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.target_actor.load_state_dict(state["target_actor"])
        self.target_critic.load_state_dict(state["target_critic"])
        load_optimizer(self.actor_opt, state["actor_opt"])
        load_optimizer(self.critic_opt, state["critic_opt"])
        self.steps = int(state["steps"])
