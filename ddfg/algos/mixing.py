"""Per-agent Q plus a mixer: the value-factorisation families VDN, QMIX, CW-QMIX, OW-QMIX
(and the shared base that QTRAN and QPLEX build on).

Every agent has a utility Q_i(tau_i, .) from the shared ``AgentRNN`` and an order-1 head; the
actors run only that and act by per-agent argmax over the available actions (all these
families satisfy IGM, so that is the greedy joint action of their Q_tot). The learner adds a
family's mixer. Targets are double Q: the online utilities pick the next greedy joint action,
the target networks score it; hard target copies every ``algo.target_update_episodes``.

VDN and DDFG: ``AgentQPolicy`` names its modules as ``DDFGPolicy`` does (``rnn``, ``heads``),
so a VDN state dict loads into DDFG with ``graph_policy=none`` and back. With
``qtot_scaling=sum`` the two are the same function, greedy policy and loss; with the default
``mean``, DDFG's Q_tot is (1/N) sum_i Q_i, i.e. VDN with the head's weights and bias
divided by N.
"""

from __future__ import annotations

import copy
import itertools
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from ddfg.algos import register
from ddfg.algos.base import (
    Algorithm,
    RecurrentPolicy,
    epsilon_greedy,
    load_optimizer,
    relative_action_bias,
)
from ddfg.algos.batch import Batch
from ddfg.algos.ops import masked_argmax, masked_mean, pick, prev_actions
from ddfg.method.mixers import FeedForwardMixer, QMixer
from ddfg.method.networks import AgentRNN, FactorHeads
from ddfg.settings import AlgoConfig


@dataclass
class MixerSettings(AlgoConfig):
    """Families with a mixing network (qmix, cw_qmix, ow_qmix, qplex, qtran)."""

    mixing_embed: int = 32
    """QMIX-style mixer width (qmix, cw_qmix, ow_qmix, qplex, qtran's joint net)."""
    hypernet_embed: int = 64
    """Hidden width of the mixer's hypernetworks."""

    def validate(self) -> None:
        super().validate()
        for k in ("mixing_embed", "hypernet_embed"):
            self.need(getattr(self, k) >= 1, k, "must be >= 1")


@dataclass
class WQMixSettings(MixerSettings):
    central_embed: int = 256
    """Width of the unrestricted central Q*."""
    wqmix_alpha: float = 0.1
    """Weight of the QMIX loss outside the "good" set."""

    def validate(self) -> None:
        super().validate()
        self.need(self.central_embed >= 1, "central_embed", "must be >= 1")
        self.need(self.wqmix_alpha >= 0, "wqmix_alpha", "must be >= 0")


class AgentQPolicy(RecurrentPolicy):
    """Per-agent utilities Q_i(tau_i, .): the shared GRU and DDFG's order-1 factor head."""

    def __init__(self, cfg, spec):
        super().__init__()
        a = cfg.algo
        self.rnn = AgentRNN.of(a, spec)
        # rank 1: the families that read algo.cp_rank are the coordination-graph ones
        self.heads = FactorHeads(a.hidden_dim, spec.n_actions, max_order=1, rank=1)

    def initial_state(self, batch: int) -> Tensor:
        return self.rnn.initial_state(batch)

    def q_values(self, h: Tensor) -> Tensor:
        """Normalised hidden states [..., N, H] -> utilities [..., N, A]."""
        return self.heads.cp(h, 1)[..., 0, :, :].sum(-2)

    def forward(self, obs: Tensor, prev: Tensor) -> tuple[Tensor, Tensor]:
        """Whole sequences: obs [B, T, N, O], prev Long[B, T, N] -> (h [B,T,N,H], q [B,T,N,A])."""
        h = self.rnn(obs, prev)
        return h, self.q_values(h)

    def decide(self, h, state, avail, alive, *, epsilon, greedy_graph, generator, action_bias=None):
        q = self.q_values(h)
        if action_bias is not None:
            q = q + relative_action_bias(q, avail, action_bias)
        actions = masked_argmax(q, avail)
        return epsilon_greedy(actions, avail, epsilon, generator), None, None


@dataclass
class Step:
    """One batch through the agent networks. B episodes, T steps (T+1 observations)."""

    obs: Tensor  # [B, T+1, N, O]
    prev: Tensor  # Long[B, T+1, N], previous actions (-1 at t=0)
    state: Tensor  # [B, T+1, S] float
    avail: Tensor  # Bool[B, T+1, N, A]
    actions: Tensor  # Long[B, T, N]
    rewards: Tensor  # [B, T]
    cont: Tensor  # [B, T], 0 after a terminal step (1 through a time-limit truncation)
    mask: Tensor  # [B, T], real steps
    gamma: float
    h: Tensor  # [B, T+1, N, H] online hidden states (with gradients)
    q: Tensor  # [B, T+1, N, A] online utilities (with gradients)
    greedy: Tensor  # Long[B, T+1, N], online per-agent argmax over available actions
    h_target: Tensor  # [B, T+1, N, H] target net (no gradients)
    q_target: Tensor  # [B, T+1, N, A]

    @property
    def T(self) -> int:
        return self.actions.shape[1]

    @property
    def q_taken(self) -> Tensor:
        """[B, T, N] online utilities of the executed actions."""
        return pick(self.q[:, : self.T], self.actions)

    @property
    def q_target_greedy(self) -> Tensor:
        """[B, T+1, N] target utilities at the online greedy actions (double Q)."""
        return pick(self.q_target, self.greedy)

    def td_target(self, next_value: Tensor) -> Tensor:
        """next_value [B, T+1] (value of each observation) -> y = r + gamma c V(t+1), [B, T]."""
        return self.rewards + self.gamma * self.cont * next_value[:, 1:]


class MixingAlgorithm(Algorithm):
    """Per-agent Q + a mixer. Subclasses set ``make_mixer`` (learner-only modules, or None),
    ``mix`` (Q_tot at the executed actions) and ``loss``; one Adam over everything."""

    supports_action_bias = True
    policy_cls = AgentQPolicy

    def __init__(self, cfg, spec):
        super().__init__(cfg, spec)
        a = cfg.algo
        self.net = self.policy_cls(cfg, spec)
        self.mixer = self.make_mixer()
        self.target = copy.deepcopy(self.net)
        self.target_mixer = copy.deepcopy(self.mixer)
        for p in self._modules(target=True):
            p.requires_grad_(False)
        self._params = list(self._modules(target=False))
        self.opt = torch.optim.Adam(self._params, lr=a.lr_q, eps=a.adam_eps)
        self.last_target_update = 0

    def _modules(self, *, target: bool):
        nets = (self.target, self.target_mixer) if target else (self.net, self.mixer)
        return itertools.chain(*(m.parameters() for m in nets if m is not None))

    # --- family-specific ---

    def make_mixer(self) -> nn.Module | None:
        return None

    def mix(self, s: Step) -> Tensor:
        """Q_tot at the executed actions [B, T] (with gradients)."""
        raise NotImplementedError

    def loss(self, s: Step) -> tuple[Tensor, dict[str, float]]:
        raise NotImplementedError

    # --- shared ---

    def on_episodes(self, total_episodes: int) -> None:
        if self.target_copy_due(total_episodes):
            self.target.load_state_dict(self.net.state_dict())
            if self.mixer is not None:
                self.target_mixer.load_state_dict(self.mixer.state_dict())

    def step(self, batch: Batch) -> Step:
        """The agent networks over a batch (format as ``DDFG.update``)."""
        obs, actions = batch.obs, batch.actions.long()
        prev = prev_actions(actions)
        avail = batch.avail.bool()
        h, q = self.net(obs, prev)
        with torch.no_grad():
            h_t, q_t = self.target(obs, prev)
        return Step(
            obs=obs,
            prev=prev,
            state=batch.state.float(),
            avail=avail,
            actions=actions,
            rewards=batch.rewards.float(),
            cont=1.0 - batch.terminated.float(),
            mask=batch.mask.float(),
            gamma=self.cfg.algo.gamma,
            h=h,
            q=q,
            greedy=masked_argmax(q.detach(), avail),
            h_target=h_t,
            q_target=q_t,
        )

    @torch.no_grad()
    def joint_q(self, batch: Batch) -> Tensor:
        """Q_tot at the batch's executed actions, [B, T] (no gradients)."""
        return self.mix(self.step(batch))

    def update(self, batch: Batch, schedules=None) -> dict[str, float]:
        """One gradient step. batch: obs [B,T+1,N,O], state [B,T+1,S], avail [B,T+1,N,A],
        actions [B,T,N], rewards [B,T], terminated [B,T], mask [B,T]."""
        s = self.step(batch)
        loss, stats = self.loss(s)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        gn = nn.utils.clip_grad_norm_(self._params, self.cfg.algo.grad_clip_q)
        self.opt.step()
        return {"loss_q": loss.item(), "grad_norm_q": float(gn), **stats}

    def td_loss(self, s: Step, q_tot: Tensor, next_value: Tensor) -> tuple[Tensor, dict]:
        """Plain squared TD error of Q_tot [B, T] against r + gamma next_value [B, T+1]."""
        loss = masked_mean((q_tot - s.td_target(next_value.detach())).pow(2), s.mask)
        return loss, {"q_taken_mean": masked_mean(q_tot.detach(), s.mask).item()}

    def state_dict(self) -> dict:
        out = {
            "net": self.net.state_dict(),
            "target": self.target.state_dict(),
            "opt": self.opt.state_dict(),
            "last_target_update": self.last_target_update,
        }
        if self.mixer is not None:
            out["mixer"] = self.mixer.state_dict()
            out["target_mixer"] = self.target_mixer.state_dict()
        return out

    def load_state_dict(self, state: dict) -> None:
        self.net.load_state_dict(state["net"])
        self.target.load_state_dict(state["target"])
        if self.mixer is not None:
            self.mixer.load_state_dict(state["mixer"])
            self.target_mixer.load_state_dict(state["target_mixer"])
        load_optimizer(self.opt, state["opt"])
        self.last_target_update = int(state["last_target_update"])


@register("vdn")
class VDN(MixingAlgorithm):
    """Q_tot = sum_i Q_i(tau_i, u_i); y = r + gamma sum_i Q_i^-(tau_i', argmax Q_i(tau_i', .))."""

    def mix(self, s: Step) -> Tensor:
        return s.q_taken.sum(-1)

    def loss(self, s: Step):
        return self.td_loss(s, self.mix(s), s.q_target_greedy.sum(-1))


@register("qmix", settings=MixerSettings)
class QMIX(MixingAlgorithm):
    """Q_tot = monotone mixer(Q_1..Q_N; s); TD on Q_tot with a target mixer."""

    def make_mixer(self) -> nn.Module:
        a = self.cfg.algo
        return QMixer(self.spec.n_agents, self.spec.state_dim, a.mixing_embed, a.hypernet_embed)

    def mix(self, s: Step) -> Tensor:
        return self.mixer(s.q_taken, s.state[:, : s.T])

    def loss(self, s: Step):
        return self.td_loss(s, self.mix(s), self.target_mixer(s.q_target_greedy, s.state))


class WQMixNets(nn.Module):
    """Weighted QMIX's learner-side networks: the QMIX mixer of Q_tot, and the unrestricted
    central Q*(s, u) = FF([s, Q*_1(tau_1, u_1) .. Q*_N(tau_N, u_N)]) whose agent utilities
    come from agent networks of its own (the WQMIX paper's architecture)."""

    def __init__(self, cfg, spec):
        super().__init__()
        a = cfg.algo
        N, S = spec.n_agents, spec.state_dim
        self.qmix = QMixer(N, S, a.mixing_embed, a.hypernet_embed)
        self.central_agents = AgentQPolicy(cfg, spec)
        self.central = FeedForwardMixer(N, S, a.central_embed, layers=3)

    def utilities(self, obs: Tensor, prev: Tensor) -> Tensor:
        """Q*'s agent utilities: obs [B, T', N, O], prev Long[B, T', N] -> [B, T', N, A]."""
        return self.central_agents(obs, prev)[1]

    def q_star(self, utilities: Tensor, actions: Tensor, state: Tensor) -> Tensor:
        """Q*(s, u): utilities [B, T', N, A], actions Long[B, T', N], state -> [B, T']."""
        return self.central(pick(utilities, actions), state)


class WeightedQMIX(MixingAlgorithm):
    """Weighted QMIX (Rashid et al. 2020). Both Q_tot (QMIX) and the central Q* regress onto
    y = r + gamma Q*^-(s', u*'), u*' = argmax Q_tot(s', .) (the online per-agent argmax);
    Q*'s loss is plain, Q_tot's is weighted by ``weight`` (1 on the "good" set, alpha else)."""

    def make_mixer(self) -> nn.Module:
        return WQMixNets(self.cfg, self.spec)

    def mix(self, s: Step) -> Tensor:
        return self.mixer.qmix(s.q_taken, s.state[:, : s.T])

    def weight(self, s: Step, q_tot: Tensor, y: Tensor, utilities: Tensor) -> Tensor:
        """Bool[B, T]: the "good" set (weight 1). utilities: Q*'s, detached, [B, T, N, A]."""
        raise NotImplementedError

    def loss(self, s: Step):
        T, alpha, nets = s.T, self.cfg.algo.wqmix_alpha, self.mixer
        state = s.state[:, :T]
        q_tot = self.mix(s)
        qc = nets.utilities(s.obs[:, :T], s.prev[:, :T])
        q_star = nets.q_star(qc, s.actions, state)
        with torch.no_grad():
            tq = self.target_mixer
            y = s.td_target(tq.q_star(tq.utilities(s.obs, s.prev), s.greedy, s.state))
            good = self.weight(s, q_tot.detach(), y, qc.detach())
            w = torch.where(good, torch.ones_like(y), torch.full_like(y, alpha))
        loss_qmix = masked_mean(w * (q_tot - y).pow(2), s.mask)
        loss_central = masked_mean((q_star - y).pow(2), s.mask)
        stats = {
            "loss_qmix": loss_qmix.item(),
            "loss_central": loss_central.item(),
            "q_taken_mean": masked_mean(q_tot.detach(), s.mask).item(),
            "wqmix_weight_mean": masked_mean(w, s.mask).item(),
        }
        return loss_qmix + loss_central, stats


@register("cw_qmix", settings=WQMixSettings)
class CWQMIX(WeightedQMIX):
    """Centrally weighted: w = 1 where u is Q_tot's greedy joint action or
    y > Q*(s, u*) (u* = argmax Q_tot(s, .)); alpha elsewhere."""

    def weight(self, s: Step, q_tot: Tensor, y: Tensor, utilities: Tensor) -> Tensor:
        u_star = s.greedy[:, : s.T]
        is_greedy = (s.actions == u_star).all(-1)
        q_star_greedy = self.mixer.q_star(utilities, u_star, s.state[:, : s.T])
        return is_greedy | (y > q_star_greedy)


@register("ow_qmix", settings=WQMixSettings)
class OWQMIX(WeightedQMIX):
    """Optimistically weighted: w = 1 where Q_tot(s, u) < y (underestimated); alpha else."""

    def weight(self, s: Step, q_tot: Tensor, y: Tensor, utilities: Tensor) -> Tensor:
        return q_tot < y
