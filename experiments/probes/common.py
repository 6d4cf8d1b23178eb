"""What the checkpoint probes share: a checkpoint (or a run dir) loaded with its config and
its algorithm, envs seeded as the evaluation seeds them, greedy episodes stepped one joint
action at a time with each step's factors in view, training episodes collected from a
worker, and a hook on a policy's graph draws. Plus HO-PP's reward arithmetic (a team reward
split into captures and failed catches)."""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import torch

from ddfg import config as C
from ddfg.envs.hopp import CAPTURE_REWARD, CATCH, STAY
from ddfg.envs.registry import make_batch_env
from launch.local import EVAL_SEED_OFFSET
from learner import checkpoint as ckpt

__all__ = [
    "CAPTURE_REWARD",
    "CATCH",
    "STAY",
    "GreedyEpisodes",
    "GreedyStep",
    "acting_net",
    "checkpoint_path",
    "collect",
    "eval_env",
    "greedy_step",
    "hook_graph",
    "keep_going",
    "load_algo",
    "load_state",
    "probe_parser",
    "split_reward",
]


# --- checkpoints -------------------------------------------------------------------------


def checkpoint_path(path: str | Path) -> Path:
    """A checkpoint file as it is; a run dir -> its ``checkpoints/latest.pt``."""
    p = Path(path)
    return p / "checkpoints" / "latest.pt" if p.is_dir() else p


def load_state(path: str | Path) -> tuple[dict, C.Config]:
    """A checkpoint (or run dir) -> (its state, its config with the keys it predates filled
    as the run ran them). ``CheckpointError`` names a missing one."""
    state = ckpt.load(checkpoint_path(path))
    return state, C.from_dict(C.with_defaults(state["config"]))


def load_algo(path: str | Path, overrides: dict | None = None, *, seed: int | None = None):
    """A checkpoint (or run dir) -> (state, cfg, algo with its trained weights), ``overrides``
    merged into its config. ``seed``: torch's global seed, set before the networks are built
    (a probe's ``--seed`` picks the sampled graphs' draws as well as the envs)."""
    if seed is not None:
        torch.manual_seed(seed)
    return ckpt.load_algo(checkpoint_path(path), overrides)


def acting_net(algo, policy):
    """The network a DDFG policy acts with (its factors, graph, max-plus)."""
    return policy.net if hasattr(policy, "net") else algo.net


def eval_env(cfg, n_envs: int, seed: int):
    """A batch env seeded as the evaluation seeds it (same seed: same start states)."""
    return make_batch_env(cfg.env, n_envs, seed + EVAL_SEED_OFFSET)


def probe_parser(doc: str, *, episodes: int, seed: int | None = None) -> argparse.ArgumentParser:
    """A probe's command line: a checkpoint (or run dir), ``--episodes`` and, where the probe
    takes one, ``--seed``; its description the module docstring's first paragraph."""
    ap = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    ap.add_argument("checkpoint", help="a checkpoint file, or a run dir (its latest.pt)")
    ap.add_argument("--episodes", type=int, default=episodes)
    if seed is not None:
        ap.add_argument("--seed", type=int, default=seed)
    return ap


# --- episodes ----------------------------------------------------------------------------


def collect(worker, n_episodes: int) -> list:
    """Step an ``ActorWorker`` until at least ``n_episodes`` episodes have ended."""
    episodes: list = []
    while len(episodes) < n_episodes:
        episodes += worker.step()
    return episodes


def keep_going(env, live, term, trunc, obs, st, avail):
    """After a batch step: ``live`` (bool [E], in place) drops the episodes that ended; a
    finished env is reset (and ignored from then on) to keep the batch going. Returns
    owned copies of (obs, state, avail), or None once every episode has ended."""
    live &= ~(np.asarray(term) | np.asarray(trunc))
    if not live.any():
        return None
    if (~live).any():
        obs, st, avail = env.reset(mask=~live)
    return obs.copy(), st.copy(), avail.copy()


def greedy_step(net, env, obs, st, avail, prev, hidden):
    """One greedy step of a DDFG net on a batch env (evaluation graph, epsilon 0) ->
    (adjacency, factors, greedy joint actions Long[E, N], next hidden), without grad."""
    with torch.no_grad():
        h, hidden_new = net.rnn.step(torch.as_tensor(obs), prev, hidden)
        alive = torch.as_tensor(np.array(env.alive()))
        adj, _ = net.sample_graph(h, torch.as_tensor(st), alive, greedy=True)
        f = net.factors(h, adj)
        greedy = net.greedy(f, torch.as_tensor(avail, dtype=torch.bool))
    return adj, f, greedy, hidden_new


@dataclasses.dataclass
class GreedyStep:
    """One step of ``GreedyEpisodes``, before the env takes it (the env's positions are the
    ones this step sees)."""

    t: int
    obs: np.ndarray
    state: np.ndarray
    avail: np.ndarray
    live: np.ndarray  # bool [E]: the episodes still running
    actions: torch.Tensor  # Long [E, N]: the greedy joint actions
    factors: object | None  # the step's ``Factors`` (None when acting through the policy)
    adjacency: torch.Tensor | None  # Bool [E, N, M]


class GreedyEpisodes:
    """One greedy episode per env of a batch env of ``n_episodes`` envs (``seed``), a
    finished env reset and ignored from then on. Iterating yields a ``GreedyStep`` per step;
    afterwards ``rewards`` [E, T] holds the team reward of each step (0 once the episode has
    ended) and ``ran`` [E, T] the steps each episode ran (T = ``env.max_steps``).

    ``factors=True``: act with the DDFG net's own greedy step (``greedy_step``: the step's
    factors in view); ``False``: through ``policy.act(greedy_graph=True)`` (any family)."""

    def __init__(self, algo, cfg, n_episodes: int, seed: int, *, factors: bool = True):
        self.env = make_batch_env(cfg.env, n_episodes, seed)
        self.policy = algo.make_policy()
        self.net = acting_net(algo, self.policy) if factors else None
        T = cfg.env.max_steps
        self.rewards = np.zeros((n_episodes, T))
        self.ran = np.zeros((n_episodes, T), dtype=bool)

    def __iter__(self) -> Iterator[GreedyStep]:
        env, pol = self.env, self.policy
        E = env.n_envs
        obs, st, avail = (np.array(x) for x in env.reset())  # owned, writable copies
        hidden, prev = pol.initial_state(E), torch.full((E, env.n_agents), -1)
        live = np.ones(E, dtype=bool)
        for t in range(self.rewards.shape[1]):
            if self.net is not None:
                adj, f, actions, hidden_new = greedy_step(
                    self.net, env, obs, st, avail, prev, hidden
                )
            else:
                alive = np.array(env.alive())  # owned: the env's own array is read-only
                out = pol.act(obs, st, avail, alive, prev, hidden, greedy_graph=True)
                adj, f, actions, hidden_new = None, None, out.actions, out.hidden
            self.ran[:, t] = live
            yield GreedyStep(t, obs, st, avail, live.copy(), actions, f, adj)
            obs, st, avail, r, term, trunc = env.step(actions.numpy())
            self.rewards[:, t] = np.asarray(r, dtype=np.float64).reshape(E, -1)[:, 0] * live
            nxt = keep_going(env, live, term, trunc, obs, st, avail)
            if nxt is None:
                return
            obs, st, avail = nxt
            hidden, prev = hidden_new, actions.clone()


# --- graphs ------------------------------------------------------------------------------


def hook_graph(policy, env, hook: Callable):
    """Route the policy's graph draws for ``env``'s batch through ``hook(own, h, state,
    alive, greedy=, generator=)`` -> (adjacency, log-probs), ``own`` the policy's own
    sampler (call it to keep its draws). The worker's one-row probe for the graph's shape
    goes straight to ``own``. Returns the policy, hooked."""
    own = policy.sample_graph

    def sample_graph(h, state, alive, *, greedy, generator=None):
        if h.shape[0] != env.n_envs:
            return own(h, state, alive, greedy=greedy, generator=generator)
        return hook(own, h, state, alive, greedy=greedy, generator=generator)

    policy.sample_graph = sample_graph
    return policy


# --- HO-PP rewards -----------------------------------------------------------------------


def split_reward(r: np.ndarray, penalty: float) -> tuple[np.ndarray, np.ndarray]:
    """Team rewards of HO-PP steps (any shape) -> (captures, failed catches), with no time
    penalty: r = 10 * captures + penalty * fails, and fails <= n_prey < 10."""
    caps = np.where(r > 0, np.ceil(r / CAPTURE_REWARD - 1e-9), 0.0)
    if penalty == 0:
        return caps, np.zeros_like(caps)
    return caps, np.round((r - CAPTURE_REWARD * caps) / penalty)
