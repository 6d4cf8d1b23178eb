"""ZenohTransport on loopback: a listening peer (the learner's role) and connecting clients.

Every session listens/connects on tcp/127.0.0.1 only, multicast scouting is off, every
transport is closed by ``with``, and every wait is bounded.
"""

from __future__ import annotations

import gc
import json
import logging
import pickle
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from protocol import keys
from protocol.codec import decode, encode
from protocol.messages import make_weights
from protocol.transport import Transport, TransportError, ZenohTransport, make_transport
from tests.protocol.helpers import free_port, wait_until

pytest.importorskip("zenoh")
pytestmark = pytest.mark.timeout(60)

RUN = "zt"
MiB = 1 << 20


@pytest.fixture
def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


class Inbox:
    """Collects (key, data) from a callback; ``wait(n)`` blocks until n arrived."""

    def __init__(self):
        self.items: list[tuple[str, bytes]] = []
        self.cond = threading.Condition()

    def __call__(self, key: str, data: bytes) -> None:
        with self.cond:
            self.items.append((key, data))
            self.cond.notify_all()

    def wait(self, n: int, timeout_s: float = 10.0) -> bool:
        with self.cond:
            return self.cond.wait_for(lambda: len(self.items) >= n, timeout_s)


def connect_probe(sender: ZenohTransport, key: str, inbox: Inbox, timeout_s: float = 5.0):
    """Put small probes until one arrives: declarations propagate asynchronously."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        sender.put(key, b"probe")
        if inbox.wait(1, 0.1):
            return
    raise AssertionError(f"nothing arrived on {key} within {timeout_s}s")


def test_config_is_loopback_only(endpoint):
    t = ZenohTransport("client", connect=endpoint)
    cfg = t.zenoh_config()
    assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False
    assert json.loads(cfg.get_json("listen/endpoints")) == []
    assert json.loads(cfg.get_json("connect/endpoints")) == [endpoint]
    assert isinstance(t, Transport)
    t.close()


def test_pubsub_1mib_block_queryable_and_liveliness(endpoint):
    with (
        ZenohTransport("peer", listen=[endpoint]) as learner,
        ZenohTransport("client", connect=[endpoint]) as actor,
    ):
        inbox = Inbox()
        learner.subscribe(keys.episodes_all(RUN), inbox)
        connect_probe(actor, keys.episodes(RUN, 0), inbox)
        # eight 1 MiB payloads back to back: BLOCK waits for room instead of dropping
        rng = np.random.default_rng(0)
        payloads = [rng.bytes(MiB) for _ in range(8)]
        for p in payloads:
            actor.put(keys.episodes(RUN, 0), p, block=True)
        assert inbox.wait(1 + len(payloads)), f"only {len(inbox.items) - 1} arrived"
        assert [d for _, d in inbox.items[1:]] == payloads
        assert all(k == keys.episodes(RUN, 0) for k, _ in inbox.items)

        # the learner's queryable answers the actor's start-up get
        w = make_weights(
            run=RUN,
            sender="learner",
            version=4,
            learner_step=1,
            env_steps=2,
            tensors={"w": np.arange(6, dtype=np.float32).reshape(2, 3)},
        )
        learner.declare_queryable(keys.weights_latest(RUN), lambda: encode(w))
        got = None
        for _ in range(20):  # the queryable's declaration reaches the client asynchronously
            got = actor.get(keys.weights_latest(RUN), timeout_s=1.0)
            if got is not None:
                break
            time.sleep(0.05)
        assert got is not None and decode(got) == w

        # liveliness: already-alive tokens are reported, closing the session withdraws them
        events = []
        tok_key = keys.alive(RUN, "actor", 0)
        actor.liveliness_token(tok_key)  # handle dropped on purpose: the token must live on
        gc.collect()
        learner.watch_liveliness(keys.alive_all(RUN), lambda k, a: events.append((k, a)))
        assert wait_until(lambda: (tok_key, True) in events)
        actor.close()
        assert wait_until(lambda: (tok_key, False) in events), events


def test_queryable_with_no_answer_and_no_queryable(endpoint):
    with (
        ZenohTransport("peer", listen=[endpoint]) as learner,
        ZenohTransport("client", connect=[endpoint]) as actor,
    ):
        calls = []

        def handler():
            calls.append(1)
            return None  # nothing published yet

        learner.declare_queryable(keys.weights_latest(RUN), handler)
        assert wait_until(
            lambda: actor.get(keys.weights_latest(RUN), 0.5) is None and len(calls) > 0, 5.0
        )
        t0 = time.monotonic()
        assert actor.get(keys.weights_latest(RUN), 5.0) is None
        assert time.monotonic() - t0 < 2.0  # a handler that declines finalises at once
        t0 = time.monotonic()
        assert actor.get(keys.weights_latest("nobody"), 5.0) is None
        assert time.monotonic() - t0 < 2.0


@pytest.fixture
def dictionary(tmp_path: Path) -> Path:
    path = tmp_path / "users.txt"
    path.write_text("actor:s3cret\n")
    return path


def test_usrpwd_auth(endpoint, dictionary):
    with ZenohTransport("peer", listen=[endpoint], dictionary_file=dictionary) as learner:
        inbox = Inbox()
        learner.subscribe(keys.stats_all(RUN), inbox)
        for user, password in [("actor", "wrong"), ("intruder", "s3cret"), (None, None)]:
            bad = ZenohTransport(
                "client",
                connect=[endpoint],
                user=user,
                password=password,
                connect_deadline_s=0.6,
                retry_initial_s=0.2,
            )
            try:
                with pytest.raises(TransportError, match=endpoint):
                    bad.put(keys.stats(RUN, 66), b"let me in")
            finally:
                bad.close()
        with ZenohTransport("client", connect=[endpoint], user="actor", password="s3cret") as good:
            connect_probe(good, keys.stats(RUN, 1), inbox)
        assert all(d == b"probe" for _, d in inbox.items)  # nothing from the rejected ones


def test_unreachable_endpoint_retries_then_names_it(endpoint, caplog):
    t = ZenohTransport(
        "client", connect=[endpoint], connect_deadline_s=1.0, retry_initial_s=0.2, retry_max_s=0.4
    )
    t0 = time.monotonic()
    with caplog.at_level(logging.WARNING, logger="protocol.transport"):
        with pytest.raises(TransportError, match=endpoint) as e:
            t.open()
    elapsed = time.monotonic() - t0
    t.close()
    assert 0.9 < elapsed < 5.0
    assert "cannot reach" in str(e.value)
    retries = [r.getMessage() for r in caplog.records if "retrying in" in r.getMessage()]
    assert len(retries) >= 2 and retries[0] == f"cannot reach {endpoint}, retrying in 0.2s"


def test_client_waits_for_a_late_listener(endpoint):
    # the actor starts first: it retries until the learner listens
    listener: list[ZenohTransport] = []

    def start_late():
        time.sleep(0.8)
        listener.append(ZenohTransport("peer", listen=[endpoint]).open())

    th = threading.Thread(target=start_late)
    th.start()
    try:
        with ZenohTransport(
            "client",
            connect=[endpoint],
            connect_deadline_s=10,
            retry_initial_s=0.2,
            retry_max_s=0.5,
        ) as actor:
            actor.open()
            th.join()
            assert wait_until(lambda: len(actor.peers()) == 1)
    finally:
        th.join()
        for t in listener:
            t.close()


def test_peer_to_peer_connect(endpoint):
    with (
        ZenohTransport("peer", listen=[endpoint]) as a,
        ZenohTransport("peer", connect=[endpoint]) as b,
    ):
        inbox = Inbox()
        a.subscribe(keys.control(RUN), inbox)
        connect_probe(b, keys.control(RUN), inbox)
        b.put(keys.control(RUN), b"stop", express=True)
        assert inbox.wait(2) and inbox.items[-1] == (keys.control(RUN), b"stop")


def test_lazy_open_pickling_and_fork_guard(endpoint):
    t = ZenohTransport("peer", listen=[endpoint])
    clone = pickle.loads(pickle.dumps(t))  # unopened: config only
    assert (clone.mode, clone.listen) == ("peer", [endpoint])
    with t:
        t.open()
        with pytest.raises(TypeError):
            pickle.dumps(t)
        real_pid = t._pid
        t._pid = -1  # as if this were a forked child
        with pytest.raises(TransportError, match="fork"):
            t.put("k", b"x")
        t._pid = real_pid
    with pytest.raises(TransportError, match="closed"):
        t.put("k", b"x")


def test_make_transport():
    t = make_transport(
        {
            "kind": "zenoh",
            "mode": "client",
            "connect": "tcp/127.0.0.1:1,tcp/127.0.0.1:2",
            "listen": None,
            "user": "u",
            "password": "p",
            "tls": {"root_ca_certificate": "ca.pem"},
        }
    )
    assert isinstance(t, ZenohTransport)
    assert t.connect == ["tcp/127.0.0.1:1", "tcp/127.0.0.1:2"] and t.listen == []
    cfg = t.zenoh_config()
    assert json.loads(cfg.get_json("transport/auth/usrpwd/user")) == "u"
    assert json.loads(cfg.get_json("transport/link/tls/root_ca_certificate")) == "ca.pem"
    over = "transport/link/tx/queue/congestion_control/block/wait_before_close"
    t = make_transport({"kind": "zenoh", "mode": "peer", "config_overrides": {over: 7}})
    assert json.loads(t.zenoh_config().get_json(over)) == 7
    with pytest.raises(ValueError):
        t.subscribe("bad//key", lambda k, d: None)  # checked before any session opens
    assert t._session is None
    with pytest.raises(ValueError, match="colour"):
        make_transport({"kind": "zenoh", "colour": "blue"})
    with pytest.raises(ValueError, match="tls"):
        make_transport({"kind": "zenoh", "mode": "peer", "tls": {"nonsense": 1}}).zenoh_config()
    with pytest.raises(ValueError):
        make_transport({"kind": "carrier-pigeon"})
    with pytest.raises(ValueError):
        ZenohTransport("client")  # nowhere to connect
    with pytest.raises(ValueError):
        ZenohTransport("peer", user="u")  # password missing


def test_process_with_open_callbacks_still_exits():
    # zenoh-python's callback thread is non-daemon: without our exit hook this never exits
    script = textwrap.dedent("""
        from protocol.transport import ZenohTransport
        t = ZenohTransport("peer", listen=[])
        t.subscribe("a/**", lambda k, d: None)
        t.declare_queryable("a/b", lambda: b"x")
        print("done", flush=True)
    """)
    root = Path(__file__).resolve().parents[2]
    proc = subprocess.run(
        [sys.executable, "-c", script], cwd=root, capture_output=True, text=True, timeout=30
    )
    assert proc.returncode == 0 and "done" in proc.stdout, proc.stderr
