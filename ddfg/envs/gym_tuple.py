"""Gymnasium multi-agent envs with tuple spaces (lbforaging, rware) as PettingZoo envs.

Such an env has ``observation_space = Tuple(per agent)``, ``action_space = Tuple(Discrete,
...)``, takes a tuple/list of actions and returns per-agent lists of observations and rewards
with one ``terminated`` flag (or a list of them). ``TupleParallelEnv`` presents it as a
PettingZoo ``ParallelEnv`` (agents ``agent_0``, ``agent_1``, ...), so ``BatchParallelEnv``
batches it like any other (``batch_gym_tuple`` does both).

Two things differ from PettingZoo and are translated here:

- Time limits. lbforaging and rware end an episode at their own step limit with
  ``terminated=True`` (and ``truncated=False``). Give that limit as ``time_limit``: a
  ``terminated`` at or after it becomes a truncation, so the learner bootstraps through it.
- Action masks. ``info["action_mask"]`` ([N][A] or one mask per agent) is passed on when the
  env reports it; ``action_masks(env) -> [N][A]`` computes them otherwise (``lbf_action_masks``
  reads lbforaging's valid moves).

The global state is the concatenated observations (these envs have no ``state()``).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence

import numpy as np
from gymnasium import spaces

from ddfg.envs.pettingzoo_adapter import BatchParallelEnv, EnvAdapterError

# rware numbers its agents and shelves with class-level counters that reset() zeroes and
# then counts up: two resets at once in one process (the training envs and the background
# evaluation's, in local mode) interleave the counts and hand out ids past the agent count.
_RESET_LOCK = threading.Lock()


def is_tuple_env(env) -> bool:
    """A Gymnasium env whose observation and action spaces are per-agent tuples?"""
    return isinstance(getattr(env, "observation_space", None), spaces.Tuple) and isinstance(
        getattr(env, "action_space", None), spaces.Tuple
    )


class TupleParallelEnv:
    """A Gymnasium tuple-space multi-agent env as a PettingZoo ParallelEnv.

    env: the Gymnasium env; time_limit: its own step limit (a ``terminated`` reported there
    is a truncation), None if it has none; action_masks: optional ``env -> [N][A]``.
    """

    metadata: dict = {}

    def __init__(
        self,
        env,
        *,
        time_limit: int | None = None,
        action_masks: Callable | None = None,
        name: str = "env",
    ):
        if not is_tuple_env(env):
            raise EnvAdapterError(
                f"{name}: {type(env).__name__} does not have Tuple observation and action "
                f"spaces (got {getattr(env, 'observation_space', None)} and "
                f"{getattr(env, 'action_space', None)})"
            )
        obs_sp, act_sp = env.observation_space.spaces, env.action_space.spaces
        if len(obs_sp) != len(act_sp):
            raise EnvAdapterError(
                f"{name}: {len(obs_sp)} observation spaces, {len(act_sp)} action spaces"
            )
        self.env = env
        self.time_limit = None if time_limit is None else int(time_limit)
        self.action_masks = action_masks
        self.possible_agents = [f"agent_{i}" for i in range(len(obs_sp))]
        self.agents: list[str] = []
        self._obs_spaces = dict(zip(self.possible_agents, obs_sp))
        self._act_spaces = dict(zip(self.possible_agents, act_sp))
        self._t = 0

    def observation_space(self, agent: str):
        return self._obs_spaces[agent]

    def action_space(self, agent: str):
        return self._act_spaces[agent]

    def _infos(self, info: dict) -> dict:
        masks = info.get("action_mask") if isinstance(info, dict) else None
        if masks is None and self.action_masks is not None:
            masks = self.action_masks(self.env)
        out = {}
        for i, a in enumerate(self.possible_agents):
            d = dict(info) if isinstance(info, dict) else {}
            d.pop("action_mask", None)
            if masks is not None:
                d["action_mask"] = np.asarray(masks[i], dtype=np.int8)
            out[a] = d
        return out

    def reset(self, seed: int | None = None, options: dict | None = None):
        with _RESET_LOCK:  # one reset at a time per process (see _RESET_LOCK)
            obs, info = self.env.reset(seed=seed, options=options)
        self._t = 0
        self.agents = list(self.possible_agents)
        return dict(zip(self.agents, obs)), self._infos(info)

    def step(self, actions: dict):
        acting = list(self.agents)
        joint = [int(actions.get(a, 0)) for a in self.possible_agents]
        obs, rew, term, trunc, info = self.env.step(joint)
        self._t += 1
        n = len(self.possible_agents)
        rew = list(rew) if isinstance(rew, (list, tuple, np.ndarray)) else [float(rew)] * n
        terms = _per_agent(term, n)
        truncs = _per_agent(trunc, n)
        if self.time_limit is not None and self._t >= self.time_limit:
            truncs = [t or d for t, d in zip(truncs, terms)]
            terms = [False] * n
        ob = dict(zip(self.possible_agents, obs))
        rewards = {a: float(rew[i]) for i, a in enumerate(self.possible_agents) if a in acting}
        terminations = {a: terms[i] for i, a in enumerate(self.possible_agents) if a in acting}
        truncations = {a: truncs[i] for i, a in enumerate(self.possible_agents) if a in acting}
        infos = self._infos(info)
        self.agents = [a for a in acting if not (terminations[a] or truncations[a])]
        return ob, rewards, terminations, truncations, infos

    def state(self):
        raise NotImplementedError  # the adapter concatenates the observations

    def close(self) -> None:
        self.env.close()


def _per_agent(flag, n: int) -> list[bool]:
    if isinstance(flag, (list, tuple, np.ndarray)):
        if len(flag) != n:
            raise EnvAdapterError(f"done flags for {len(flag)} agents, expected {n}")
        return [bool(x) for x in flag]
    return [bool(flag)] * n


def lbf_action_masks(env) -> list[np.ndarray]:
    """lbforaging's valid moves (NONE, NORTH, SOUTH, WEST, EAST, LOAD) as [N][6] masks."""
    u = env.unwrapped
    valid = getattr(u, "_valid_actions", None)
    n_act = int(u.action_space.spaces[0].n)
    if not valid:
        return [np.ones(n_act, np.int8) for _ in u.players]
    out = []
    for p in u.players:
        m = np.zeros(n_act, np.int8)
        for a in valid[p]:
            m[int(a.value)] = 1
        out.append(m)
    return out


def batch_gym_tuple(
    make_env: Callable[[], object],
    n_envs: int,
    seeds: None | int | Sequence = None,
    *,
    episode_limit: int,
    time_limit: int | None = None,
    action_masks: Callable | None = None,
    team_reward: str = "sum",
    episode_metrics: Sequence[str] = (),
    name: str = "env",
) -> BatchParallelEnv:
    """``n_envs`` Gymnasium tuple-space envs as one batch env (``BatchParallelEnv``).

    team_reward defaults to "sum": these envs hand out individual shares of a team's gain.
    time_limit defaults to episode_limit (build the env with its own limit set to it).
    """
    limit = episode_limit if time_limit is None else time_limit
    return BatchParallelEnv(
        lambda: TupleParallelEnv(
            make_env(), time_limit=limit, action_masks=action_masks, name=name
        ),
        n_envs,
        seeds,
        episode_limit=episode_limit,
        team_reward=team_reward,
        episode_metrics=episode_metrics,
        name=name,
    )
