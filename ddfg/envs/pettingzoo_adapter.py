"""Any PettingZoo ``ParallelEnv`` with discrete actions as a batch env (B copies in a loop).

``env.name=pettingzoo env.factory="package.module:function" env.kwargs={...}`` builds
``BatchParallelEnv(lambda: function(**kwargs), B, seed)``: the interface of
``BatchHOPredatorPrey`` (``reset(mask)``, ``step(actions)``, ``alive()``, the attributes
``EnvSpec.of`` reads), so actors, the learner and evaluation use it unchanged.

How a ParallelEnv maps onto fixed arrays (N = ``len(possible_agents)``, in that order):

- obs float32 [B, N, O]: each agent's observation flattened (``Box`` reshaped; ``Dict``,
  ``Tuple``, ``Discrete`` (one-hot) ... through ``gymnasium.spaces.flatten``, the
  ``action_mask`` entry of a ``Dict`` left out) and zero-padded to the largest agent's O.
- avail uint8 [B, N, A], A the largest agent's action count: ``infos[agent]["action_mask"]``,
  else the observation dict's ``"action_mask"``, else all of the agent's actions; the actions
  beyond an agent's own count (padding) are never available.
- state float32 [B, S]: ``state()`` flattened when the env implements it, else the
  concatenated padded observations (S = N * O).
- alive bool [B, N]: an agent is alive while it is in ``env.agents``. One that terminates or
  truncates before the episode's end (or has not appeared yet) is dead: zero observation,
  only action 0 (a no-op for the policy; it is never sent to the env) available.
- reward float32 [B]: the team reward, by default the **mean** over the agents that acted
  this step (``team_reward="mean"``). Cooperative PettingZoo envs give every agent the team
  reward (pursuit's shared reward, MPE's global term, HO-PP), so the mean is that reward,
  whatever N and however many agents are still alive; a sum would scale it with the live
  agent count. Envs that split a team's gain into individual shares (lbforaging, rware) use
  ``team_reward="sum"``, which adds the shares back up.
- terminated / truncated bool [B]: the episode ends when no agent is left. It is terminated
  unless one of the agents that ended in the last step was truncated; reaching
  ``episode_limit`` steps first truncates it. On the final step every agent that acted keeps
  its final observation and counts as alive, so a truncation can be bootstrapped.

Seeding: env i's first reset is ``reset(seed=seeds[i])`` (``seeds=s``: ``s + i``); later
resets pass ``seed=None`` and so continue the env's own generator, as PettingZoo specifies.

``episode_metrics`` names numeric ``infos`` entries read at each episode's end (from any
agent's info in the final step); ``episode_metrics`` (property) holds, per env, the value
of its last finished episode, kept across reset (e.g. SMAC's ``battle_won``).

There is no auto-reset; stepping a finished env raises. Outputs are read-only views of
internal buffers, overwritten by the next ``step``/``reset``: copy what you keep.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable, Sequence

import numpy as np
from gymnasium import spaces

from ddfg.envs.base import StepBuffers, checked_actions, read_only


class EnvAdapterError(ValueError):
    """The env (or its factory) cannot be presented as a batch env; the message says why."""


# --- the factory ---------------------------------------------------------------------------


def load_factory(path: str) -> Callable:
    """``"package.module:function"`` (the attribute may be dotted) -> the callable."""
    if not isinstance(path, str) or path.count(":") != 1:
        raise EnvAdapterError(f"env.factory={path!r} must be 'package.module:function' (one ':')")
    module_name, attr = path.split(":")
    if not module_name or not attr:
        raise EnvAdapterError(f"env.factory={path!r} must be 'package.module:function'")
    try:
        obj = importlib.import_module(module_name)
    except ImportError as e:
        missing = getattr(e, "name", None)
        why = f"module {missing!r} is not installed" if missing else str(e)
        raise EnvAdapterError(
            f"env.factory={path!r}: cannot import module {module_name!r} ({why})"
        ) from e
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise EnvAdapterError(
                f"env.factory={path!r}: module {module_name!r} has no attribute {attr!r}"
            )
        obj = getattr(obj, part)
    if not callable(obj):
        raise EnvAdapterError(f"env.factory={path!r}: {attr!r} is not callable")
    return obj


# --- one agent's observation and action layout -----------------------------------------------


class _AgentLayout:
    """How one agent's observation is flattened and how many actions it has."""

    def __init__(self, agent: str, obs_space, act_space, where: str):
        if not isinstance(act_space, spaces.Discrete):
            kind = "continuous" if isinstance(act_space, spaces.Box) else "non-discrete"
            raise EnvAdapterError(
                f"{where}: agent {agent!r} has a {kind} action space {act_space}; the adapter "
                "needs Discrete actions (e.g. continuous_actions=False)"
            )
        self.agent = agent
        self.n_actions = int(act_space.n)
        self.start = int(act_space.start)
        self.mask_key = None
        self.box = None
        space = obs_space
        if isinstance(space, spaces.Dict) and "action_mask" in space.spaces:
            self.mask_key = "action_mask"
            rest = {k: v for k, v in space.spaces.items() if k != "action_mask"}
            if not rest:
                raise EnvAdapterError(f"{where}: agent {agent!r} observes only an action_mask")
            space = spaces.Dict(rest)
            if len(rest) == 1:  # the usual {"observation": Box, "action_mask": ...}
                ((key, sub),) = rest.items()
                if isinstance(sub, spaces.Box):
                    self.box, space = key, sub
        self.space = space
        try:
            self.obs_dim = int(spaces.flatdim(space))
        except (NotImplementedError, ValueError, TypeError) as e:
            raise EnvAdapterError(
                f"{where}: agent {agent!r} has an observation space {obs_space} that cannot "
                f"be flattened to a vector ({e})"
            ) from None
        self._plain_box = isinstance(space, spaces.Box)

    def flatten(self, obs) -> np.ndarray:
        if self.mask_key is not None:
            if self.box is not None:
                obs = obs[self.box]
            else:
                obs = {k: v for k, v in obs.items() if k != self.mask_key}
        if self._plain_box or self.box is not None:
            return np.asarray(obs, dtype=np.float32).reshape(-1)
        return np.asarray(spaces.flatten(self.space, obs), dtype=np.float32).reshape(-1)


def _check_parallel(env, where: str) -> None:
    if hasattr(env, "agent_iter") and hasattr(env, "last"):
        raise EnvAdapterError(
            f"{where} returned an AEC env ({type(env).__name__}); pass a ParallelEnv factory "
            "(e.g. module:parallel_env, or wrap it with pettingzoo.utils.aec_to_parallel)"
        )
    for name in ("possible_agents", "observation_space", "action_space", "reset", "step"):
        if not hasattr(env, name):
            raise EnvAdapterError(
                f"{where} returned {type(env).__name__}, not a PettingZoo ParallelEnv (no {name!r})"
            )


class BatchParallelEnv:
    """``n_envs`` copies of a PettingZoo ParallelEnv, stepped in a loop (see the module doc).

    make_env: a no-argument callable returning a new ParallelEnv (one per copy).
    seeds: None, an int s (env i seeded s + i) or a sequence (one per env).
    episode_limit: the longest episode (env.max_steps); the adapter truncates there.
    team_reward: "mean" (default) or "sum" over the agents that acted.
    episode_metrics: names of numeric infos entries to keep per finished episode.
    name: how errors name the env (the factory path).
    state_dim: the size of ``state()`` when the env knows it without a reset; then the
        constructor resets nothing (SMAC: no game is started just to read the spec).
    """

    obs_dtype = np.float32
    state_dtype = np.float32

    def __init__(
        self,
        make_env: Callable[[], object],
        n_envs: int,
        seeds: None | int | Sequence = None,
        *,
        episode_limit: int,
        team_reward: str = "mean",
        episode_metrics: Sequence[str] = (),
        name: str = "env",
        state_dim: int | None = None,
    ):
        if isinstance(n_envs, bool) or not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
            raise ValueError(f"n_envs must be an integer >= 1, got {n_envs!r}")
        if team_reward not in ("mean", "sum"):
            raise EnvAdapterError(f"{name}: team_reward={team_reward!r} is not 'mean' or 'sum'")
        if int(episode_limit) < 1:
            raise EnvAdapterError(f"{name}: episode_limit={episode_limit} must be >= 1")
        self.name = name
        b = self.n_envs = int(n_envs)
        self.episode_limit = int(episode_limit)
        self.team_reward = team_reward
        if seeds is None or isinstance(seeds, (int, np.integer)):
            self._seeds = [None if seeds is None else int(seeds) + i for i in range(b)]
        else:
            self._seeds = [None if s is None else int(s) for s in seeds]
            if len(self._seeds) != b:
                raise ValueError(f"seeds has {len(self._seeds)} entries, expected n_envs = {b}")

        self.envs = []
        for _ in range(b):
            env = make_env()
            _check_parallel(env, name)
            self.envs.append(env)
        probe = self.envs[0]
        self.agents = list(probe.possible_agents)
        if not self.agents:
            raise EnvAdapterError(f"{name}: the env has no agents (possible_agents is empty)")
        self.layouts = [
            _AgentLayout(a, probe.observation_space(a), probe.action_space(a), name)
            for a in self.agents
        ]
        n = self.n_agents = len(self.agents)
        self.n_actions = max(lay.n_actions for lay in self.layouts)
        self.obs_dim = max(lay.obs_dim for lay in self.layouts)
        self._index = {a: k for k, a in enumerate(self.agents)}

        self._first: dict = {}
        if state_dim is not None:
            self._has_state, self.state_dim = True, int(state_dim)
        else:
            self._probe_state(probe)
        self.metric_names = tuple(episode_metrics)

        out = StepBuffers(b, n, self.n_actions, self.obs_dim, self.state_dim, np.float32)
        self._obs, self._state, self._avail, self._alive = out.obs, out.state, out.avail, out.alive
        self._reward, self._terminated, self._truncated = out.reward, out.terminated, out.truncated
        self._t = np.zeros(b, np.int64)
        self._done = np.ones(b, np.bool_)
        self._started = np.zeros(b, np.bool_)
        self._resets = [0] * b
        self._metrics = {m: np.full(b, np.nan, np.float32) for m in self.metric_names}
        self._views = out.views
        self._alive_view = read_only(self._alive)

    def _probe_state(self, probe) -> None:
        """Reset env 0 once: do agents appear, and does the env have a global state? It is
        env 0's first reset (kept for reset()): some envs' resets depend on the previous
        episode (lbforaging spawns around the old positions), so a second would differ."""
        obs, infos = probe.reset(seed=self._seeds[0])
        self._first[0] = (obs, infos)
        if not probe.agents or not obs:
            raise EnvAdapterError(
                f"{self.name}: no agents after reset() (possible_agents: {self.agents}); the "
                "env never puts an agent in play"
            )
        self._has_state = False
        state = None
        try:
            state = probe.state()
            self._has_state = state is not None
        except (NotImplementedError, AttributeError):
            pass
        self.state_dim = (
            int(np.asarray(state).size) if self._has_state else self.n_agents * self.obs_dim
        )

    # --- the batch interface ---------------------------------------------------------------

    def alive(self) -> np.ndarray:
        """bool [B, N]: agents in play (see the module doc for the final step)."""
        return self._alive_view

    @property
    def episode_metrics(self) -> dict[str, np.ndarray]:
        """name -> float32 [B]: each env's value at its last finished episode (NaN: none)."""
        return {k: v.copy() for k, v in self._metrics.items()}

    def reset(self, mask=None):
        """Reset the envs where mask (bool [B]) is True, all if None. Returns (obs, state,
        avail) for ALL envs."""
        if mask is None:
            idx = range(self.n_envs)
        else:
            mask = np.asarray(mask, dtype=np.bool_)
            if mask.shape != (self.n_envs,):
                raise ValueError(f"mask must have shape ({self.n_envs},), got {mask.shape}")
            idx = np.flatnonzero(mask).tolist()
        for i in idx:
            self._reset_one(i)
        return self._views[:3]

    def _reset_one(self, i: int) -> None:
        env = self.envs[i]
        if i in self._first:
            obs, infos = self._first.pop(i)
        else:
            obs, infos = env.reset(seed=self._seeds[i] if self._resets[i] == 0 else None)
        self._resets[i] += 1
        if not env.agents or not obs:
            raise EnvAdapterError(
                f"{self.name}: no agents after reset() (possible_agents: {self.agents})"
            )
        self._t[i] = 0
        self._done[i] = False
        self._started[i] = True
        live = [a in obs and a in env.agents for a in self.agents]
        self._write(i, obs, infos, live, final=False)

    def step(self, actions):
        """actions int [B, N] -> (obs, state, avail, reward, terminated, truncated).

        Actions of dead agents are ignored (0 is their only available action); an action
        that is not available raises ValueError. Stepping a finished env raises RuntimeError.
        """
        acts = checked_actions(actions, self._done, self._started, self.n_agents)
        b = self.n_envs
        bad = (acts < 0) | (acts >= self.n_actions)
        if not bad.any():
            taken = np.take_along_axis(self._avail, acts[..., None].astype(np.intp), axis=2)
            bad = taken[..., 0] == 0
        if bad.any():
            i, k = (int(x) for x in np.argwhere(bad)[0])
            raise ValueError(
                f"env {i}, agent {self.agents[k]!r}: action {int(acts[i, k])} is not available"
            )
        for i in range(b):
            self._step_one(i, acts[i])
        return self._views

    def _step_one(self, i: int, acts: np.ndarray) -> None:
        env = self.envs[i]
        acting = [k for k in range(self.n_agents) if self._alive[i, k]]
        joint = {self.agents[k]: int(acts[k]) + self.layouts[k].start for k in acting}
        obs, rewards, terms, truncs, infos = env.step(joint)
        names = [self.agents[k] for k in acting]
        vals = [float(rewards[a]) for a in names if a in rewards]
        r = sum(vals)
        if self.team_reward == "mean" and vals:
            r /= len(vals)
        self._reward[i] = r
        self._t[i] += 1
        remaining = set(env.agents)
        live = [False] * self.n_agents
        for k, a in zip(acting, names):
            live[k] = a in remaining and not terms.get(a, False) and not truncs.get(a, False)
        # agents that enter during the episode
        for a in remaining:
            k = self._index.get(a)
            if k is not None and not self._alive[i, k] and a in obs:
                live[k] = True
        ended = not any(live)
        terminated = truncated = False
        if ended:
            truncated = any(truncs.get(a, False) for a in names)
            terminated = not truncated
        elif self._t[i] >= self.episode_limit:
            truncated = True
        self._terminated[i], self._truncated[i] = terminated, truncated
        if terminated or truncated:
            self._done[i] = True
            for m in self.metric_names:
                self._metrics[m][i] = _find_metric(infos, m)
            # the final observation of everyone who acted, for a truncation's bootstrap
            final = [k in acting and self.agents[k] in obs for k in range(self.n_agents)]
            self._write(i, obs, infos, final, final=True)
        else:
            self._write(i, obs, infos, live, final=False)

    # --- filling the output rows ------------------------------------------------------------

    def _write(self, i: int, obs: dict, infos: dict, live: list[bool], *, final: bool) -> None:
        self._obs[i] = 0.0
        self._avail[i] = 0
        for k, a in enumerate(self.agents):
            if not live[k]:
                self._avail[i, k, 0] = 1
                self._alive[i, k] = False
                continue
            lay = self.layouts[k]
            o = obs[a]
            self._obs[i, k, : lay.obs_dim] = lay.flatten(o)
            mask = None
            info = infos.get(a) if infos else None
            if isinstance(info, dict) and info.get("action_mask") is not None:
                mask = info["action_mask"]
            elif lay.mask_key is not None:
                mask = o[lay.mask_key]
            if mask is None:
                self._avail[i, k, : lay.n_actions] = 1
            else:
                m = np.asarray(mask).reshape(-1)
                if m.size != lay.n_actions:
                    raise EnvAdapterError(
                        f"{self.name}: agent {a!r}: action_mask has {m.size} entries, its "
                        f"action space has {lay.n_actions}"
                    )
                self._avail[i, k, : lay.n_actions] = m != 0
                if not m.any():
                    if not final:
                        raise EnvAdapterError(
                            f"{self.name}: agent {a!r} is in play with no available action "
                            "(action_mask all 0)"
                        )
                    self._avail[i, k, 0] = 1
            self._alive[i, k] = True
        if self._has_state:
            s = np.asarray(self.envs[i].state(), dtype=np.float32).reshape(-1)
            if s.size != self.state_dim:
                raise EnvAdapterError(
                    f"{self.name}: state() has {s.size} entries, it had {self.state_dim}"
                )
            self._state[i] = s
        else:
            self._state[i] = self._obs[i].reshape(-1)

    def close(self) -> None:
        for env in self.envs:
            close = getattr(env, "close", None)
            if close is not None:
                close()


def _find_metric(infos: dict, key: str) -> float:
    """The first agent info's numeric ``key`` (NaN when no agent reports it)."""
    for info in (infos or {}).values():
        if isinstance(info, dict) and key in info:
            try:
                v = float(info[key])
            except (TypeError, ValueError):
                continue
            if math.isfinite(v):
                return v
    return float("nan")
