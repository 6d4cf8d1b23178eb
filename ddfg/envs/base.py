"""The batch-env contract: what actors, evaluation and the learner's spec read from an env.

Every env behind ``env.name`` (HO-PP, the PettingZoo adapter, SMAX, the matrix game)
implements ``BatchEnv``. ``B = n_envs``, ``N = n_agents``, ``A = n_actions``. There is no
auto-reset: an env whose episode ended is reset with ``reset(mask)`` before its next step.
Returned arrays may be views of internal buffers that the next call overwrites (copy what
you keep).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class BatchEnv(Protocol):
    n_envs: int
    n_agents: int
    n_actions: int
    obs_dim: int
    state_dim: int
    episode_limit: int  # the step limit (truncation) of an episode
    obs_dtype: type | np.dtype
    state_dtype: type | np.dtype

    def reset(self, mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Reset the envs where ``mask`` (bool [B]) is True, all if None -> (obs [B, N,
        obs_dim], state [B, state_dim], avail [B, N, A] (nonzero: available)) for ALL envs."""
        ...

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """actions int [B, N] -> (obs, state, avail, reward float [B] (the team reward),
        terminated bool [B], truncated bool [B])."""
        ...

    def alive(self) -> np.ndarray:
        """bool [B, N]: which agents are alive now (dead agents get no action choice)."""
        ...


# Optional: ``episode_metrics -> dict[str, ndarray [B]]`` (e.g. SMAX's battle_won), values
# for the episodes that just ended, averaged into the evaluation's metrics line.
