"""Where Ray actors connect (``launch.ray_cluster.actor_endpoint``): no Ray needed."""

from __future__ import annotations

import pytest

from ddfg import config as C
from launch.ray_cluster import _is_loopback, actor_endpoint


def _cfg(listen, connect=None) -> C.Config:
    cfg = C.Config()
    cfg.transport.listen, cfg.transport.connect = listen, connect
    return cfg


@pytest.mark.parametrize(
    "listen, ip, want",
    [
        ("tcp/127.0.0.1:7447", "198.51.100.7", "tcp/127.0.0.1:7447"),  # single machine: as is
        # cluster: the learner node's IP
        ("tcp/0.0.0.0:7447", "198.51.100.7", "tcp/198.51.100.7:7447"),
        ("tcp/[::]:7447", "2001:db8::5", "tcp/[2001:db8::5]:7447"),
        (
            "tcp/0.0.0.0:7447,tcp/127.0.0.1:7448",
            "198.51.100.7",
            "tcp/198.51.100.7:7447,tcp/127.0.0.1:7448",
        ),
        ("tcp/learner.example:7447", "198.51.100.7", "tcp/learner.example:7447"),
    ],
)
def test_actor_endpoint_from_listen(listen, ip, want):
    assert actor_endpoint(_cfg(listen), ip) == want


def test_transport_connect_wins_and_bad_endpoints_are_named():
    assert (
        actor_endpoint(_cfg("tcp/0.0.0.0:7447", "tcp/nat.example:9000"), "198.51.100.7")
        == "tcp/nat.example:9000"
    )
    with pytest.raises(C.ConfigError, match="transport.listen"):
        actor_endpoint(_cfg(None), "198.51.100.7")
    with pytest.raises(C.ConfigError, match="tcp/0.0.0.0:7447"):
        actor_endpoint(_cfg("0.0.0.0:7447"), "198.51.100.7")


def test_loopback_detection():
    assert _is_loopback("tcp/127.0.0.1:7447")
    assert _is_loopback("tcp/localhost:7447,tcp/[::1]:7448")
    assert not _is_loopback("tcp/198.51.100.7:7447")
    assert not _is_loopback("tcp/127.0.0.1:7447,tcp/198.51.100.7:7447")
