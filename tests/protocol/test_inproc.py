"""InProcessTransport: pub/sub, queryables and liveliness over one hub, with wildcards."""

from __future__ import annotations

import threading

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import keys
from protocol.transport import (
    InProcessHub,
    InProcessTransport,
    Transport,
    TransportError,
    check_key_expr,
    intersects,
    make_transport,
)

RUN = "r1"


@pytest.fixture
def pair():
    hub = InProcessHub()
    with InProcessTransport(hub) as a, InProcessTransport(hub) as b:
        yield a, b


def test_is_a_transport(pair):
    assert isinstance(pair[0], Transport)


def test_pub_sub_with_wildcards(pair):
    learner, actor = pair
    got, stats = [], []
    learner.subscribe(keys.episodes_all(RUN), lambda k, d: got.append((k, d)))
    learner.subscribe(f"ddfg/{RUN}/**", lambda k, d: stats.append(k))
    actor.put(keys.episodes(RUN, 1), b"e1")
    actor.put(keys.episodes("r2", 1), b"other run")
    actor.put(keys.stats(RUN, 1), bytearray(b"s"))
    assert got == [(keys.episodes(RUN, 1), b"e1")]
    assert stats == [keys.episodes(RUN, 1), keys.stats(RUN, 1)]


def test_unsubscribe_and_failing_callbacks(pair, caplog):
    a, b = pair
    got = []

    def boom(k, d):
        raise RuntimeError("callback bug")

    a.subscribe("x/*", boom)
    h = a.subscribe("x/*", lambda k, d: got.append(d))
    b.put("x/1", b"1")  # the failing callback is logged, the other still runs
    assert got == [b"1"] and "callback bug" in caplog.text
    h.close()
    h.close()  # idempotent
    b.put("x/1", b"2")
    assert got == [b"1"]


def test_separate_hubs_do_not_talk():
    with InProcessTransport(InProcessHub()) as a, InProcessTransport(InProcessHub()) as b:
        got = []
        a.subscribe("k", lambda k, d: got.append(d))
        b.put("k", b"x")
        assert got == []


def test_named_hubs_are_shared():
    name = f"hub-{id(object())}"
    with InProcessTransport(name) as a, make_transport({"kind": "inproc", "hub": name}) as b:
        got = []
        a.subscribe("k", lambda k, d: got.append(d))
        b.put("k", b"x")
        assert got == [b"x"]


def test_queryable_get(pair):
    learner, actor = pair
    latest = {"v": None}
    h = learner.declare_queryable(keys.weights_latest(RUN), lambda: latest["v"])
    assert actor.get(keys.weights_latest(RUN), timeout_s=0.1) is None  # nothing published yet
    latest["v"] = b"weights-v1"
    assert actor.get(keys.weights_latest(RUN), timeout_s=0.1) == b"weights-v1"
    assert actor.get(f"ddfg/{RUN}/weights/*", timeout_s=0.1) == b"weights-v1"
    assert actor.get(keys.weights_latest("r2"), timeout_s=0.1) is None
    h.close()
    assert actor.get(keys.weights_latest(RUN), timeout_s=0.1) is None


def test_liveliness_history_and_changes(pair):
    learner, actor = pair
    early = actor.liveliness_token(keys.alive(RUN, "actor", 0))
    events = []
    learner.watch_liveliness(keys.alive_all(RUN), lambda k, alive: events.append((k, alive)))
    assert events == [(keys.alive(RUN, "actor", 0), True)]  # already alive: reported
    actor.liveliness_token(keys.alive(RUN, "actor", 1))
    early.close()
    actor.liveliness_token(keys.alive("r2", "actor", 9))  # another run: not ours
    assert events[1:] == [(keys.alive(RUN, "actor", 1), True), (keys.alive(RUN, "actor", 0), False)]
    actor.close()  # closing the transport withdraws its tokens
    assert events[-1] == (keys.alive(RUN, "actor", 1), False)


def test_liveliness_is_per_key():
    hub = InProcessHub()
    with InProcessTransport(hub) as w, InProcessTransport(hub) as a:
        events = []
        w.watch_liveliness("p/**", lambda k, alive: events.append(alive))
        t1, t2 = a.liveliness_token("p/x"), a.liveliness_token("p/x")
        t1.close()
        assert events == [True]  # still one token on p/x
        t2.close()
        assert events == [True, False]


def test_closed_transport_refuses(pair):
    a, _ = pair
    a.close()
    with pytest.raises(TransportError):
        a.put("k", b"x")
    with pytest.raises(TransportError):
        a.subscribe("k", lambda k, d: None)


def test_payload_must_be_bytes(pair):
    with pytest.raises(TypeError):
        pair[0].put("k", "text")


def test_concurrent_puts_all_arrive(pair):
    a, b = pair
    got, lock = [], threading.Lock()

    def on(k, d):
        with lock:
            got.append(d)

    a.subscribe("t/*", on)

    def putter(i):
        for j in range(200):
            b.put(f"t/{i}", b"%d-%d" % (i, j))

    threads = [threading.Thread(target=putter, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(got) == 800 and len(set(got)) == 800


def test_callback_may_use_the_transport(pair):
    # a subscriber that answers from inside its callback must not deadlock
    a, b = pair
    got = []
    a.subscribe("ping", lambda k, d: a.put("pong", d))
    b.subscribe("pong", lambda k, d: got.append(d))
    b.put("ping", b"1")
    assert got == [b"1"]


# ---------------------------------------------------------------- key expression matching


@pytest.mark.parametrize(
    "ke,key,want",
    [
        ("a/*/c", "a/b/c", True),
        ("a/*/c", "a/b/d/c", False),
        ("a/**/c", "a/c", True),
        ("a/**/c", "a/b/d/c", True),
        ("a/**", "a", True),
        ("a/*", "a", False),
        ("**", "x/y/z", True),
        ("a/*", "a/@v", False),
        ("@v/**", "@v/b", True),
        ("a/**/b/*", "a/x/b/y", True),
        ("a/b", "a/b/c", False),
    ],
)
def test_intersects_examples(ke, key, want):
    assert intersects(ke, key) is want and intersects(key, ke) is want


@pytest.mark.parametrize(
    "bad", ["", "a//b", "/a", "a/", "a*", "a/**/**", "a/**/*", "a$*b", "a?b", "a#b"]
)
def test_invalid_key_exprs(bad):
    with pytest.raises(ValueError):
        check_key_expr(bad)


_chunk = st.sampled_from(["a", "b", "c", "@v", "*", "**"])


def _canonical(chunks: list[str]) -> str | None:
    ke = "/".join(chunks)
    try:
        check_key_expr(ke)
    except ValueError:
        return None
    return ke


@settings(max_examples=400, deadline=None)
@given(st.lists(_chunk, min_size=1, max_size=5), st.lists(_chunk, min_size=1, max_size=5))
def test_intersects_agrees_with_zenoh(x, y):
    zenoh = pytest.importorskip("zenoh")
    a, b = _canonical(x), _canonical(y)
    if a is None or b is None:
        return
    assert intersects(a, b) == zenoh.KeyExpr(a).intersects(zenoh.KeyExpr(b)), (a, b)
