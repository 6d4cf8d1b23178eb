"""A one-step cooperative matrix game with relative overgeneralisation.

N agents, A actions. If every agent in ``team`` (default: all) picks action 0 the team gets
``optimum``; if k of them do (0 < k < |team|), ``-cost * k`` (a partial attempt is
punished); otherwise ``safe``. Under exploration action 0 looks bad to any single agent, so
a per-agent (VDN) decomposition settles on the safe action. The payoff is exactly per-agent
terms plus one rank-1 term over the whole team (the indicator that all of it picks 0), so
one CP-rank-1 factor over the team represents it and nothing smaller does.

``teams`` (instead of ``team``): several such teams at once, the reward the sum of theirs.
Which agents form a team is structure a coordination graph has to find: e.g. 9 agents in
3 teams of 3 (``experiments/configs/teams.yaml``), where a factor over a team's
exact 3 agents is what pays, and 25 random triples of 9 agents hold a given team's about
a quarter of the time.
Same batch interface as ``BatchHOPredatorPrey``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


class BatchMatrixGame:
    obs_dtype = state_dtype = np.float32

    def __init__(
        self,
        n_envs: int,
        seeds: None | int | Sequence = None,
        *,
        n_agents: int = 3,
        n_actions: int = 3,
        optimum: float = 5.0,
        cost: float = 5.0,
        safe: float = 0.0,
        team: Sequence[int] | None = None,
        teams: Sequence[Sequence[int]] | None = None,
        max_steps: int = 1,
    ):
        if n_actions < 2:
            raise ValueError(f"n_actions={n_actions}: the game needs at least 2 actions")
        if max_steps != 1:
            raise ValueError(f"max_steps={max_steps}: the matrix game is one step long")
        self.n_envs, self.n_agents, self.n_actions = n_envs, n_agents, n_actions
        if cost < 0:
            raise ValueError(f"cost={cost}: the partial-attempt cost must be >= 0")
        self.optimum, self.cost, self.safe = float(optimum), float(cost), float(safe)
        if team is not None and teams is not None:
            raise ValueError("give team (one team) or teams (several), not both")
        groups = [team] if teams is None else list(teams)
        if groups == [None]:
            groups = [range(n_agents)]
        self.teams = []
        for g in groups:
            g = np.asarray(list(g), dtype=np.int64)
            if g.size == 0 or len(set(g.tolist())) != g.size or g.min() < 0 or g.max() >= n_agents:
                raise ValueError(
                    f"team {g.tolist()}: needs distinct agents in 0..{n_agents - 1}, at least one"
                )
            self.teams.append(g)
        self.obs_dim, self.state_dim, self.episode_limit = 1, 1, 1
        self._obs = np.ones((n_envs, n_agents, 1), dtype=np.float32)
        self._state = np.ones((n_envs, 1), dtype=np.float32)
        self._avail = np.ones((n_envs, n_agents, n_actions), dtype=np.uint8)
        self._done = np.zeros(n_envs, dtype=bool)

    def alive(self) -> np.ndarray:
        return np.ones((self.n_envs, self.n_agents), dtype=bool)

    def reset(self, mask=None):
        if mask is None:
            self._done[:] = False
        else:
            self._done[np.asarray(mask, dtype=bool)] = False
        return self._obs, self._state, self._avail

    def payoff(self, actions: np.ndarray) -> np.ndarray:
        """actions int[B, N] -> reward float32[B], summed over the teams."""
        actions = np.asarray(actions)
        total = np.zeros(actions.shape[0], dtype=np.float64)
        for team in self.teams:
            hits = (actions[:, team] == 0).sum(axis=1)
            partial = np.where(hits > 0, -self.cost * hits, self.safe)
            total += np.where(hits == len(team), self.optimum, partial)
        return total.astype(np.float32)

    def step(self, actions):
        if self._done.any():
            raise RuntimeError("step on a finished episode: call reset(mask) first")
        actions = np.asarray(actions)
        if actions.shape != (self.n_envs, self.n_agents):
            raise ValueError(
                f"actions shape {actions.shape}, expected {(self.n_envs, self.n_agents)}"
            )
        reward = self.payoff(actions)
        self._done[:] = True
        term = np.ones(self.n_envs, dtype=bool)
        return self._obs, self._state, self._avail, reward, term, np.zeros_like(term)
