"""Valid random messages, for tests of this and other packages (no network, no globals)."""

from __future__ import annotations

import numpy as np

from protocol.messages import Episode
from protocol.validate import EpisodeSpec


def random_episode(
    spec: EpisodeSpec,
    T: int,
    *,
    rng: np.random.Generator | int = 0,
    run: str = "test",
    actor_id: int = 0,
    incarnation: int = 0,
    seq: int = 0,
    weights_version: int = 0,
    max_order: int = 2,
) -> Episode:
    """A T-step episode that passes ``validate_episode(ep, spec, run)``.

    Every agent has action 0 available at every step (plus random others) and takes an
    available action; every factor column holds 1..max_order agents.
    """
    rng = np.random.default_rng(rng)
    N, A, M = spec.n_agents, spec.n_actions, spec.n_factors

    def arr(shape: tuple[int, ...], dtype: str) -> np.ndarray:
        if dtype == "uint8":
            return rng.integers(0, 2, size=shape, dtype=np.uint8)
        return rng.standard_normal(shape).astype(np.float32)

    avail = rng.integers(0, 2, size=(T + 1, N, A), dtype=np.uint8)
    avail[..., 0] = 1
    # pick uniformly among the available actions: argmax of random keys on the mask
    keys = rng.random((T, N, A)) * avail[:T]
    actions = keys.argmax(axis=-1).astype(np.int16)
    adjacency = np.zeros((T + 1, N, M), dtype=bool)
    for t in range(T + 1):
        for j in range(M):
            k = int(rng.integers(1, min(max_order, N) + 1))
            adjacency[t, rng.choice(N, size=k, replace=False), j] = True
    rewards = rng.standard_normal(T).astype(np.float32)
    return Episode(
        run=run,
        sender=f"actor/{actor_id}",
        actor_id=actor_id,
        incarnation=incarnation,
        seq=seq,
        weights_version=weights_version,
        seed=int(rng.integers(0, 2**31)),
        env_steps=T,
        obs=arr((T + 1, N, spec.obs_dim), spec.obs_dtype),
        state=arr((T + 1, spec.state_dim), spec.state_dtype),
        avail=avail,
        alive=np.ones((T + 1, N), dtype=np.uint8),
        actions=actions,
        rewards=rewards,
        adjacency=adjacency,
        graph_logp=-rng.random((T + 1, M)).astype(np.float32) * 3.0,
        terminated=bool(rng.integers(0, 2)),
        episode_return=float(rewards.sum()),
    )
