"""Small test helpers: loopback ports, bounded waiting, a default episode spec."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable

from protocol.validate import EpisodeSpec

SPEC = EpisodeSpec(
    n_agents=4,
    n_actions=5,
    obs_dim=6,
    state_dim=7,
    n_factors=3,
    obs_dtype="uint8",
    state_dtype="float32",
    max_steps=20,
)


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_until(pred: Callable[[], bool], timeout_s: float = 5.0, every_s: float = 0.02) -> bool:
    """Poll ``pred`` until true or the timeout; returns its last value."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(every_s)
    return pred()
