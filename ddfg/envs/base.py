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


def read_only(a: np.ndarray) -> np.ndarray:
    """A read-only view of ``a`` (what a batch env hands out of its own buffers)."""
    view = a.view()
    view.flags.writeable = False
    return view


class StepBuffers:
    """A batch env's outputs, preallocated once and overwritten every step: obs [B, N, O],
    state [B, S], avail uint8 [B, N, A], alive bool [B, N], reward float32 [B],
    terminated / truncated bool [B]. ``views``: read-only views of (obs, state, avail,
    reward, terminated, truncated), what ``step`` returns (``reset``: the first three)."""

    def __init__(self, b: int, n: int, n_actions: int, obs_dim: int, state_dim: int, dtype):
        self.obs = np.zeros((b, n, obs_dim), dtype)
        self.state = np.zeros((b, state_dim), dtype)
        self.avail = np.zeros((b, n, n_actions), np.uint8)
        self.alive = np.zeros((b, n), np.bool_)
        self.reward = np.zeros(b, np.float32)
        self.terminated = np.zeros(b, np.bool_)
        self.truncated = np.zeros(b, np.bool_)
        outputs = (self.obs, self.state, self.avail, self.reward, self.terminated, self.truncated)
        self.views = tuple(read_only(x) for x in outputs)


def checked_actions(actions, done: np.ndarray, started: np.ndarray, n_agents: int) -> np.ndarray:
    """``actions`` as an array, after the checks a step makes before anything moves: shape
    (B, N) and integers (ValueError), every env reset since its episode ended (done[b] and
    started[b] bool [B]: RuntimeError naming the first env that is not)."""
    acts = np.asarray(actions)
    b = len(done)
    if acts.shape != (b, n_agents):
        raise ValueError(f"actions must have shape ({b}, {n_agents}), got {acts.shape}")
    if not np.issubdtype(acts.dtype, np.integer):
        raise ValueError(f"actions must be integers, got dtype {acts.dtype}")
    if done.any():
        i = int(np.flatnonzero(done)[0])
        why = "was never reset" if not started[i] else "has finished"
        raise RuntimeError(f"env {i} {why}; reset it before stepping")
    return acts
