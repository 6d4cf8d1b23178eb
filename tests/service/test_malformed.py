"""1,000 malformed messages on ``ddfg/{run}/episodes/{x}`` while two real actors train the
learner: none reaches a buffer, each is counted under its reason, training goes on."""

from __future__ import annotations

import collections
import os
import signal
import threading
import time

import msgpack
import numpy as np
import pytest

from ddfg import config as C
from ddfg.envs.registry import env_spec
from launch.local import prepare_run
from launch.processes import ProcessLauncher
from learner.ingest import episode_max_bytes
from protocol import EpisodeSpec, ProtocolError, Stats, decode, encode, keys, validate_episode
from protocol.errors import (
    BAD_DTYPE,
    BAD_SHAPE,
    KIND,
    MISSING_FIELD,
    NON_FINITE,
    NOT_MSGPACK,
    RUN_ID,
    SCHEMA,
    SEQUENCE,
    SPEC,
    TOO_LARGE,
)
from protocol.messages import SCHEMA_VERSION
from protocol.testing import random_episode
from protocol.transport import ZenohTransport
from tests.service.helpers import (
    TINY,
    Scraper,
    Supervisor,
    alive,
    endpoint,
    free_port,
    kill_child,
    scrape,
    wait_until,
)

pytestmark = [pytest.mark.slow]

RUN = "svc-fuzz"
UPDATES = "ddfg_learner_updates_total"


def rejected(m: dict | None, reason: str) -> float:
    return 0.0 if m is None else m.get(f"ddfg_messages_rejected_total{{reason={reason}}}", 0.0)


def hostile(spec: EpisodeSpec, cap: int, replays: list[bytes], rng) -> list[tuple[bytes, str]]:
    """(payload, the reason the learner must count it under): 1,000 in all."""

    def ep(**kw):
        T = int(rng.integers(1, spec.max_steps + 1))
        return random_episode(
            spec,
            T,
            rng=rng,
            run=kw.pop("run", RUN),
            actor_id=7,
            seq=int(rng.integers(1, 10**6)),
            **kw,
        )

    def raw(msg) -> dict:
        return msgpack.unpackb(encode(msg), raw=False)

    def wrong_shape():
        e = ep()
        e.obs = e.obs[:, :, :-1]
        return encode(e)

    def wrong_dtype():
        e = ep()
        e.rewards = e.rewards.astype(np.float64)
        return encode(e)

    def nan_rewards():
        e = ep()
        e.rewards[int(rng.integers(0, e.T))] = np.nan
        return encode(e)

    def wrong_schema():
        obj = raw(ep())
        obj["schema"] = SCHEMA_VERSION + 1
        return msgpack.packb(obj, use_bin_type=True)

    def missing_field():
        obj = raw(ep())
        del obj["rewards"]
        return msgpack.packb(obj, use_bin_type=True)

    def bad_actions():
        e = ep()
        e.actions[0, 0] = spec.n_actions
        return encode(e)

    stats = encode(
        Stats(
            run=RUN,
            sender="actor/7",
            env_steps_per_s=1.0,
            episodes=1,
            mean_return=0.0,
            weights_version=0,
            queue_len=0,
        )
    )
    makers = [
        (100, NOT_MSGPACK, lambda: b"\xc1" + rng.bytes(int(rng.integers(0, 200)))),
        (100, NOT_MSGPACK, lambda: (lambda d: d[: int(rng.integers(0, len(d)))])(encode(ep()))),
        (100, SCHEMA, wrong_schema),
        (50, KIND, lambda: stats),
        (50, MISSING_FIELD, missing_field),
        (100, BAD_SHAPE, wrong_shape),
        (100, BAD_DTYPE, wrong_dtype),
        (100, NON_FINITE, nan_rewards),
        (20, TOO_LARGE, lambda: b"\x00" * (cap + 1)),
        (100, RUN_ID, lambda: encode(ep(run="another-run"))),
        (80, SEQUENCE, lambda: replays[int(rng.integers(0, len(replays)))]),
        (100, SPEC, bad_actions),
    ]
    out = [(make(), reason) for n, reason, make in makers for _ in range(n)]
    assert len(out) == 1000
    rng.shuffle(out)
    return out


def check_offline(items, spec: EpisodeSpec, cap: int) -> None:
    """The table above is right: the ingest path rejects each for its reason (no network)."""
    for data, reason in items:
        if reason in (SEQUENCE, TOO_LARGE):
            continue
        try:
            validate_episode(decode(data, max_bytes=cap, run=RUN), spec, RUN)
        except ProtocolError as e:
            assert e.reason == reason, (reason, e)
        else:
            raise AssertionError(f"a {reason} case passed validation")


def settled(mport: int, rested=lambda m: True, timeout_s: float = 30.0) -> dict | None:
    """The learner's metrics once two scrapes half a second apart agree and ``rested``
    holds of them (two equal scrapes alone can fall inside a long update round, with an
    episode counted as received but not yet in the replay)."""
    deadline = time.monotonic() + timeout_s
    prev = scrape(mport)
    while time.monotonic() < deadline:
        time.sleep(0.5)
        cur = scrape(mport)
        if cur is not None and cur == prev and rested(cur):
            return cur
        prev = cur
    return None


@pytest.mark.timeout(180)
def test_1000_malformed_messages_never_reach_a_buffer(tmp_path):
    port, mport = free_port(), free_port()
    cfg = prepare_run(
        C.load_config(
            None,
            [
                *TINY,
                "run.mode=processes",
                f"run.dir={tmp_path / 'run'}",
                f"run.id={RUN}",
                "run.total_env_steps=1000000",
                "run.num_actors=2",
                f"transport.listen={endpoint(port)}",
                f"metrics.port={mport}",
            ],
        ),
        resume=False,
    )
    spec = EpisodeSpec.of(env_spec(cfg), cfg.algo.n_factors)
    cap = episode_max_bytes(spec)
    rng = np.random.default_rng(7)
    launcher = ProcessLauncher(cfg, resume=False)
    supervisor = None
    scraper = client = None
    pids: list[int] = []
    real: dict[str, set] = collections.defaultdict(set)  # actor -> {(incarnation, seq)}
    captured: list[tuple[float, bytes]] = []
    lock = threading.Lock()

    def on_episode(key: str, data: bytes) -> None:
        actor = keys.parse_actor(key)
        if actor in ("0", "1"):  # our own hostile puts come back on .../episodes/evil
            e = decode(data, run=RUN)
            with lock:
                real[actor].add((e.incarnation, e.seq))
                captured.append((time.monotonic(), data))

    try:
        launcher.start()
        supervisor = Supervisor(launcher)
        pids = [launcher.learner.pid, *(p.pid for p in launcher.actors.values())]
        scraper = Scraper(mport, every_s=0.1)
        client = ZenohTransport(
            "client",
            connect=[endpoint(port)],
            connect_deadline_s=60,
            retry_initial_s=0.2,
            retry_max_s=1.0,
        )
        client.subscribe(keys.episodes_all(RUN), on_episode)
        assert scraper.wait_for(lambda m: m.get(UPDATES, 0) > 0, 60), scraper.last
        # replays: real episodes the learner took a while ago
        assert wait_until(lambda: sum(1 for t, _ in captured if t < time.monotonic() - 1) >= 5, 30)
        with lock:
            replays = [d for t, d in captured if t < time.monotonic() - 1]
        items = hostile(spec, cap, replays, rng)
        check_offline(items, spec, cap)
        want = collections.Counter(reason for _, reason in items)
        updates_before = scraper.value(UPDATES)

        def total_rejected(m) -> float:
            return sum(rejected(m, r) for r in want)

        base = total_rejected(scraper.last)
        key = keys.episodes(RUN, "evil")
        for i in range(0, len(items), 50):
            # stay well below the learner's 256-slot ingest queue
            assert wait_until(lambda i=i: total_rejected(scraper.last) - base >= i - 100, 30)
            for data, _ in items[i : i + 50]:
                client.put(key, data, block=True)
        assert wait_until(lambda: total_rejected(scraper.last) - base >= len(items), 30), {
            r: rejected(scraper.last, r) for r in want
        }

        # freeze the actors so the learner's counts come to rest, then read them
        for p in launcher.actors.values():
            os.kill(p.pid, signal.SIGSTOP)
        q_cap = cfg.replay.q_episodes
        try:
            m = settled(
                mport,
                lambda m: (
                    m.get("ddfg_replay_episodes{buffer=q}")
                    == min(m.get("ddfg_episodes_received_total", -1), q_cap)
                ),
            )
        finally:
            for p in launcher.actors.values():
                os.kill(p.pid, signal.SIGCONT)
        # the replay gauge is set after each update loop: resting means it caught up
        assert m is not None, (
            "the counts never came to rest with every accepted episode in the Q replay",
            scrape(mport),
        )
        got = {r: rejected(m, r) for r in want}
        assert rejected(m, "queue_full") == 0, got
        assert got == dict(want), (got, dict(want))
        # only the real actors' episodes were accepted, and each at most once
        per_actor = {
            k.split("=")[1].rstrip("}"): v
            for k, v in m.items()
            if k.startswith("ddfg_actor_episodes_total{")
        }
        assert set(per_actor) == {"0", "1"}, per_actor
        assert sum(per_actor.values()) == m["ddfg_episodes_received_total"]
        with lock:  # seqs count 1, 2, ... per incarnation: the highest is how many were sent
            for a in ("0", "1"):
                last: dict[int, int] = {}
                for inc, seq in real[a]:
                    last[inc] = max(seq, last.get(inc, 0))
                sent = sum(last.values())
                assert 0 < per_actor[a] <= sent, (a, per_actor[a], sent)
        assert m["ddfg_replay_episodes{buffer=q}"] == min(
            m["ddfg_episodes_received_total"], cfg.replay.q_episodes
        )
        # training went on
        assert m[UPDATES] > updates_before
    finally:
        if client is not None:
            client.close()
        if scraper is not None:
            scraper.close()
        if supervisor is not None:
            supervisor.close()
        launcher.stop()
        for pid in pids:
            kill_child(pid)
    assert not any(alive(p) for p in pids)
