"""The fixed messages whose schema-2 bytes are stored in ``golden/*.bin``.

Built from arange-style arrays only (no RNG), so the messages never drift. Changing one of
these, or the encoding, changes the bytes: regenerate with ``make_golden.py`` only together
with a ``SCHEMA_VERSION`` bump.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from protocol.messages import Control, Episode, Hello, Message, Stats, Status, make_weights

GOLDEN_DIR = Path(__file__).parent / "golden"
RUN = "golden-run"

# T=3 steps, N=2 agents, A=3 actions, O=4 obs dim, S=5 state dim, M=2 factors
T, N, A, O, S, M = 3, 2, 3, 4, 5, 2


def _episode() -> Episode:
    avail = np.ones((T + 1, N, A), dtype=np.uint8)
    avail[:, 1, 2] = 0
    adjacency = np.zeros((T + 1, N, M), dtype=bool)
    adjacency[:, 0, 0] = True
    adjacency[:, :, 1] = True
    return Episode(
        run=RUN,
        sender="actor/3",
        actor_id=3,
        incarnation=1,
        seq=7,
        weights_version=12,
        seed=12345,
        env_steps=T,
        obs=(np.arange((T + 1) * N * O) % 2).astype(np.uint8).reshape(T + 1, N, O),
        state=(np.arange((T + 1) * S) % 3 == 0).astype(np.uint8).reshape(T + 1, S),
        avail=avail,
        alive=np.array([[1, 1], [1, 1], [1, 0], [1, 0]], dtype=np.uint8),
        actions=np.array([[0, 1], [2, 0], [1, 1]], dtype=np.int16),
        rewards=np.array([-1.0, 0.0, 10.5], dtype=np.float32),
        adjacency=adjacency,
        graph_logp=np.array(
            [[0.0, -0.5], [-1.25, -2.0], [-0.75, -3.5], [0.0, -0.125]], dtype=np.float32
        ),
        terminated=True,
        episode_return=9.5,
    )


def golden_messages() -> dict[str, Message]:
    """kind -> the fixed message of that kind."""
    weights = make_weights(
        run=RUN,
        sender="learner",
        version=5,
        learner_step=1000,
        env_steps=250_000,
        tensors={
            "fc1.weight": (np.arange(6, dtype=np.float32) / 4 - 0.5).reshape(2, 3),
            "fc1.bias": np.array([0.25, -0.75], dtype=np.float32),
            "steps": np.array([3], dtype=np.int64),
            "mask": np.array([True, False, True], dtype=bool),
        },
        schedule_state={"b_start": 240_000.0, "a_rate": -0.5},
    )
    return {
        "episode": _episode(),
        "weights": weights,
        "hello": Hello(
            run=RUN, sender="actor/3", role="actor", id=3, incarnation=1, pid=4242, host="node-a"
        ),
        "status": Status(run=RUN, sender="learner", env_steps=250_000, version=5, state="running"),
        "stats": Stats(
            run=RUN,
            sender="actor/3",
            env_steps_per_s=1234.5,
            episodes=42,
            mean_return=-3.25,
            weights_version=5,
            queue_len=2,
        ),
        "control": Control(run=RUN, sender="learner", command="stop"),
    }
