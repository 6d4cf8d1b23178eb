"""Session-wide guards of the whole suite."""

from __future__ import annotations

import socket

import pytest

from ddfg import config as C


@pytest.fixture(scope="session", autouse=True)
def default_metrics_port_held():
    """Hold the default ``metrics.port`` for the session: a test run that forgets
    ``metrics.port=0`` (or its own port) then fails every time, naming the port, not only
    when a parallel pytest-xdist worker's run holds it. Where the port is taken already (the
    other worker, or a service of the machine) that holder does the same."""
    port = C.load_config(None, []).metrics.port
    s = socket.socket()
    try:
        s.bind(("0.0.0.0", port))
        s.listen()
    except OSError:
        s.close()
        s = None
    yield
    if s is not None:
        s.close()
