"""The two interfaces every algorithm family implements.

``Policy``: inference only (actors): no target nets, no optimisers, loads published weights.
``Algorithm``: the learner's side: networks, targets, optimisers, losses.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from ddfg.algos.batch import Batch


@dataclass
class ActOut:
    actions: Tensor  # Long[B, N], the joint action to execute
    hidden: Tensor  # recurrent state after this step
    adjacency: Tensor  # Bool[B, N, M], the sampled factor graph (M may be 0)
    logp: Tensor  # [B, M], log-probability of each sampled factor's agent set


def epsilon_greedy(
    greedy: Tensor, avail: Tensor, epsilon: float, generator: torch.Generator | None = None
) -> Tensor:
    """With probability epsilon per agent, a uniformly random *available* action."""
    if epsilon <= 0:
        return greedy
    B, N, A = avail.shape
    explore = torch.rand(B, N, generator=generator) < epsilon
    weights = avail.float().reshape(B * N, A)
    random = torch.multinomial(weights, 1, generator=generator).reshape(B, N)
    return torch.where(explore, random, greedy)


def relative_action_bias(utilities: Tensor, avail: Tensor, z: Tensor) -> Tensor:
    """utilities [B, N, A], avail Bool[B, N, A], z [B, A] -> the bias [B, N, A] to add: the
    env's z (shared by its agents), scaled per agent by the spread of its utilities (the std
    over its available actions), so that a bias std means the same whatever the scale of Q
    and whatever else the agent could do (an agent that can catch has a wider spread than
    one that can only move)."""
    a = avail.to(utilities.dtype)
    n = a.sum(-1, keepdim=True).clamp(min=1)
    mean = (utilities * a).sum(-1, keepdim=True) / n
    spread = ((((utilities - mean) ** 2) * a).sum(-1, keepdim=True) / n).sqrt()  # [B, N, 1]
    return spread * z.unsqueeze(1)


class Policy(torch.nn.Module):
    """What an actor runs. Subclasses implement ``act``."""

    n_factors: int = 0

    def adjacency_columns(self, greedy_graph: bool) -> int:
        """M of the adjacency ``act`` returns: ``n_factors`` (DDFG's evaluation may draw
        more: ``eval.factor_fraction``)."""
        return self.n_factors

    def initial_state(self, batch: int) -> Tensor:
        raise NotImplementedError

    @torch.no_grad()
    def act(
        self,
        obs: Tensor,
        state: Tensor,
        avail: Tensor,
        alive: Tensor,
        prev_actions: Tensor,
        hidden: Tensor,
        *,
        epsilon: float = 0.0,
        greedy_graph: bool = False,
        generator: torch.Generator | None = None,
        action_bias: Tensor | None = None,
    ) -> ActOut:
        """obs [B,N,O], state [B,S], avail Bool[B,N,A], alive Bool[B,N], prev_actions Long[B,N]
        (-1 at an episode's first step), hidden from ``initial_state`` or the last call.
        ``action_bias`` [B, A] (``algo.explore_bias_std`` x z): see ``relative_action_bias``;
        only families with ``Algorithm.supports_action_bias`` take it."""
        raise NotImplementedError

    def load_weights(self, tensors: dict[str, np.ndarray | Tensor]) -> None:
        state = {
            k: torch.as_tensor(np.asarray(v)) if isinstance(v, np.ndarray) else v
            for k, v in tensors.items()
        }
        self.load_state_dict(state, strict=True)

    def weights(self) -> dict[str, Tensor]:
        """Copies of the state dict, on the CPU (what actors load, wherever this trains)."""
        return {k: v.detach().to("cpu", copy=True) for k, v in self.state_dict().items()}


class RecurrentPolicy(Policy):
    """A policy over a shared agent RNN (``self.rnn``, an ``AgentRNN``): ``act`` steps the
    RNN and hands its output to ``decide``, which each family implements."""

    @torch.no_grad()
    def act(
        self,
        obs,
        state,
        avail,
        alive,
        prev_actions,
        hidden,
        *,
        epsilon=0.0,
        greedy_graph=False,
        generator=None,
        action_bias=None,
    ) -> ActOut:
        h, hidden = self.rnn.step(torch.as_tensor(obs), torch.as_tensor(prev_actions), hidden)
        avail = torch.as_tensor(avail, dtype=torch.bool)
        # only the families that take a bias see the keyword
        extra = {} if action_bias is None else {"action_bias": action_bias}
        actions, adj, logp = self.decide(
            h,
            torch.as_tensor(state),
            avail,
            torch.as_tensor(alive, dtype=torch.bool),
            epsilon=epsilon,
            greedy_graph=greedy_graph,
            generator=generator,
            **extra,
        )
        B, N = actions.shape
        if adj is None:
            adj = torch.zeros(B, N, 0, dtype=torch.bool)
        if logp is None:
            logp = torch.zeros(B, adj.shape[-1])
        return ActOut(actions=actions, hidden=hidden, adjacency=adj, logp=logp)

    def decide(
        self,
        h: Tensor,
        state: Tensor,
        avail: Tensor,
        alive: Tensor,
        *,
        epsilon: float,
        greedy_graph: bool,
        generator: torch.Generator | None,
    ) -> tuple[Tensor, Tensor | None, Tensor | None]:
        """h [B,N,H] (this step's RNN output), state [B,S], avail Bool[B,N,A], alive Bool[B,N]
        -> (actions Long[B,N], adjacency Bool[B,N,M] or None (no factors), logp [B,M] or
        None (zeros))."""
        raise NotImplementedError


def load_optimizer(opt: torch.optim.Optimizer, state: dict) -> None:
    """Restore an optimiser's moments and step counts from a checkpoint, but keep the
    learning rates it was built with (the config's): a run resumed or branched with a
    new ``algo.lr_*`` trains at that rate, not silently at the checkpoint's."""
    lrs = [group["lr"] for group in opt.param_groups]
    opt.load_state_dict(state)
    for group, lr in zip(opt.param_groups, lrs, strict=True):
        group["lr"] = lr


class Algorithm:
    """The learner's side of an algorithm family."""

    name: str = "?"
    uses_graph_buffer: bool = False
    # the device types its update runs on (``learner.device``); families whose update has
    # only been written for the CPU leave this as it is, and config validation says so
    devices: tuple[str, ...] = ("cpu",)
    device = torch.device("cpu")
    # whether its policy's ``decide`` takes ``action_bias`` (``algo.explore_bias_std``)
    supports_action_bias: bool = False
    # the class of ``acting_net``: what ``acting_policy`` builds (None: it is overridden)
    policy_cls: type[Policy] | None = None

    @classmethod
    def acting_policy(cls, cfg, spec) -> Policy:
        """An inference-only acting network alone, for actors: no optimisers, target
        networks or learner-only modules. Its weights are a fresh init, there to be
        replaced by published ones (``Policy.load_weights``); the same class, names and
        shapes as ``make_policy``'s. Default: ``policy_cls(cfg, spec)``; a family whose
        acting network is built otherwise overrides this."""
        if cls.policy_cls is None:
            raise NotImplementedError(f"{cls.name}: set policy_cls or override acting_policy")
        pol = cls.policy_cls(cfg, spec)
        pol.requires_grad_(False)
        return pol

    def __init__(self, cfg, spec):
        self.cfg, self.spec = cfg, spec

    def to(self, device: torch.device | str) -> Algorithm:
        """Move every network (online and target) to ``device``, in place: parameters keep
        their identity, so optimisers made in ``__init__`` go on stepping them."""
        self.device = torch.device(device)
        for v in vars(self).values():
            if isinstance(v, torch.nn.Module):
                v.to(self.device)
        return self

    @property
    def n_factors(self) -> int:
        """Columns of the adjacency matrices its episodes carry (``acting_net``'s)."""
        return self.acting_net.n_factors

    @property
    def acting_net(self) -> Policy:
        """The trained network that actors run (default ``self.net``)."""
        return self.net

    def make_policy(self) -> Policy:
        """A fresh inference-only copy of ``acting_net`` (for actors and evaluation)."""
        net = self.acting_net
        pol = type(net)(self.cfg, self.spec)
        pol.load_state_dict(net.state_dict())
        pol.requires_grad_(False)
        return pol

    def weights(self) -> dict[str, Tensor]:
        """The tensors actors need (``acting_net``'s state dict)."""
        return self.acting_net.weights()

    def update(
        self, batch: Batch, schedules: Mapping[str, float] | None = None
    ) -> dict[str, float]:
        """One gradient step on a batch of episodes from the Q replay; ``schedules``: the
        values of ``ddfg.schedule.learner_values`` at the learner's env steps (None: at 0)."""
        raise NotImplementedError

    def graph_update(self, batch: Batch) -> dict[str, float]:
        """Train the graph policy on the on-policy graph buffer (if the family has one)."""
        return {}

    # True when ``graph_job`` captures what it reads, so that the learner may run it in a
    # second thread while the round's ``update`` steps run.
    concurrent_graph_job: bool = False

    def graph_active(self, env_steps: int) -> bool:
        """Whether the graph policy trains at this env-step count (with a graph buffer)."""
        return True

    def graph_job(self, batch: Batch) -> Callable[[], dict[str, float]]:
        """The graph-policy update of one round as a job (default: ``graph_update`` on the
        live networks, which the learner then runs after the round's Q steps)."""
        return lambda: self.graph_update(batch)

    def on_episodes(self, total_episodes: int) -> None:
        """Called as episodes arrive (target-network schedule)."""

    last_target_update: int = 0  # episodes at the last hard target copy (checkpointed)

    def target_copy_due(self, total_episodes: int) -> bool:
        """The hard target schedule: True once every ``algo.target_update_episodes``
        episodes (then the schedule moves on)."""
        every = self.cfg.algo.target_update_episodes
        if total_episodes - self.last_target_update < every:
            return False
        self.last_target_update = total_episodes - total_episodes % every
        return True

    def state_dict(self) -> dict:
        raise NotImplementedError

    def load_state_dict(self, state: dict) -> None:
        raise NotImplementedError
