"""SMAC (oxwhirl's StarCraft Multi-Agent Challenge) as a batch env, for users with StarCraft II.

Needs oxwhirl's ``smac`` package (``pip install git+https://github.com/oxwhirl/smac.git``;
note that PyPI's ``smac`` is SMAC3, an unrelated hyperparameter optimiser) and the game
(``SC2PATH``, default ``~/StarCraftII``, with the SMAC maps). Nothing here fakes the game.

The oxwhirl env API is mapped onto ``BatchParallelEnv`` through ``OxwhirlParallelEnv``:

- obs ``get_obs()``, state ``get_state()``, avail ``get_avail_actions()`` (SMAC's own unit
  availability: a dead unit can only take action 0, the no-op), all float32 / uint8;
- ``step(actions) -> reward, terminated, info``: the team reward (SMAC gives one scalar;
  every agent gets it, so the adapter's mean is that reward); ``terminated`` with
  ``info["episode_limit"]`` is the time limit, i.e. a truncation; otherwise a termination;
- a unit that dies leaves play (``death_tracker_ally``) and is dead for the batch interface;
- ``info["battle_won"]`` at each episode's end is kept per env in
  ``episode_metrics["battle_won"]`` (the win rate is its mean over evaluation episodes);
- ``episode_limit`` is the map's (``get_env_info()["episode_limit"]``); env i is built with
  ``seed=seed + i``.
"""

from __future__ import annotations

import importlib.util
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from gymnasium import spaces

from ddfg.envs.pettingzoo_adapter import BatchParallelEnv


def smac_unavailable() -> str | None:
    """Why SMAC cannot run here (None when it can): the package or the game is missing."""
    try:
        spec = importlib.util.find_spec("smac")
    except (ImportError, ValueError):
        spec = None
    if spec is None:
        return (
            "oxwhirl's smac is not installed (pip install git+https://github.com/oxwhirl/smac.git)"
        )
    try:
        env_spec = importlib.util.find_spec("smac.env")
    except (ImportError, ValueError):
        env_spec = None
    if env_spec is None:
        return (
            "the installed 'smac' has no smac.env: it is SMAC3 (PyPI's hyperparameter "
            "optimiser), not oxwhirl's StarCraft Multi-Agent Challenge"
        )
    root = Path(os.environ.get("SC2PATH", Path.home() / "StarCraftII"))
    if not root.is_dir():
        return f"StarCraft II is not installed (no {root}; set SC2PATH)"
    return None


class OxwhirlParallelEnv:
    """An oxwhirl-style env (get_obs, get_state, get_avail_actions, step -> reward,
    terminated, info) as a PettingZoo ParallelEnv with agents agent_0 .. agent_{n-1}."""

    metadata: dict = {}

    def __init__(self, env):
        self.env = env
        info = env.get_env_info()
        self.n = int(info["n_agents"])
        self.episode_limit = int(info["episode_limit"])
        self.possible_agents = [f"agent_{i}" for i in range(self.n)]
        self.agents: list[str] = []
        self._obs_space = spaces.Box(-np.inf, np.inf, (int(info["obs_shape"]),), np.float32)
        self._act_space = spaces.Discrete(int(info["n_actions"]))
        self.state_dim = int(info["state_shape"])

    def observation_space(self, agent):
        return self._obs_space

    def action_space(self, agent):
        return self._act_space

    def _alive(self) -> list[bool]:
        dead = getattr(self.env, "death_tracker_ally", None)
        if dead is None:  # fall back on availability: a dead unit has only the no-op
            avail = self.env.get_avail_actions()
            return [not (a[0] == 1 and not any(a[1:])) for a in avail]
        return [not bool(d) for d in dead]

    def _out(self, info: dict):
        obs = self.env.get_obs()
        avail = self.env.get_avail_actions()
        o = {a: np.asarray(obs[i], np.float32) for i, a in enumerate(self.possible_agents)}
        infos = {
            a: {**info, "action_mask": np.asarray(avail[i], np.int8)}
            for i, a in enumerate(self.possible_agents)
        }
        return o, infos

    def reset(self, seed=None, options=None):
        self.env.reset()  # SMAC seeds at construction (seed=...), not per reset
        self.agents = list(self.possible_agents)
        return self._out({})

    def step(self, actions: dict):
        acting = list(self.agents)
        joint = [int(actions.get(a, 0)) for a in self.possible_agents]
        reward, terminated, info = self.env.step(joint)
        info = dict(info or {})
        limit = bool(info.get("episode_limit", False))
        alive = self._alive()
        rewards = {a: float(reward) for a in acting}
        if terminated:
            terms = {a: not limit for a in acting}
            truncs = {a: limit for a in acting}
            self.agents = []
        else:
            terms = {a: not alive[self.possible_agents.index(a)] for a in acting}
            truncs = {a: False for a in acting}
            self.agents = [a for a in acting if not terms[a]]
        obs, infos = self._out(info)
        return obs, rewards, terms, truncs, infos

    def state(self):
        return np.asarray(self.env.get_state(), np.float32)

    def close(self) -> None:
        self.env.close()


def batch_smac(
    n_envs: int, seeds: None | int | Sequence = None, *, map_name: str = "3s5z", **smac_kwargs
) -> BatchParallelEnv:
    """``n_envs`` StarCraft2Env(map_name, seed=seeds[i], **smac_kwargs) as one batch env."""
    why = smac_unavailable()
    if why is not None:
        raise ImportError(f"env.name=smac cannot run: {why}")
    from smac.env import StarCraft2Env

    if seeds is None or isinstance(seeds, (int, np.integer)):
        seed_list = [None if seeds is None else int(seeds) + i for i in range(n_envs)]
    else:
        seed_list = list(seeds)
    envs = [
        OxwhirlParallelEnv(StarCraft2Env(map_name=map_name, seed=s, **smac_kwargs))
        for s in seed_list
    ]
    made = iter(envs)
    # state_dim from get_env_info: no game starts before the first reset
    return BatchParallelEnv(
        lambda: next(made),
        n_envs,
        None,
        episode_limit=envs[0].episode_limit,
        team_reward="mean",
        episode_metrics=("battle_won",),
        name=f"smac:{map_name}",
        state_dim=envs[0].state_dim,
    )
