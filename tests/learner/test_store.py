"""The on-disk Q replay (learner.store.ReplayStore): episodes round-trip in order, the ring
on disk keeps the newest, a torn tail is cut, a damaged segment is skipped and counted."""

from __future__ import annotations

import time

import numpy as np
import pytest

from learner.replay import EpisodeReplay
from learner.store import CORRUPT, TORN, ReplayStore
from tests.learner.test_replay import episodes, specs


class Damage(list):
    def __call__(self, what, detail):
        self.append((what, detail))


def replay(capacity=12, **kw):
    env, _ = specs()
    return EpisodeReplay(capacity, env, 5, reward_normalisation="scale", **kw)


def filled(tmp_path, n, capacity=12, segment_episodes=4):
    """A replay of ``capacity`` that took ``n`` episodes, written to a store in tmp_path."""
    _, ep_spec = specs()
    rp = replay(capacity)
    store = ReplayStore(tmp_path, rp, segment_episodes=segment_episodes)
    store.load()
    store.attach()
    for ep in episodes(ep_spec, n):
        rp.insert(ep)
    store.close()
    assert store.error is None and store.written == n
    return rp, store


def reloaded(tmp_path, capacity=12, segment_episodes=4):
    damage = Damage()
    rp = replay(capacity)
    store = ReplayStore(tmp_path, rp, segment_episodes=segment_episodes, on_damage=damage)
    n = store.load()
    return rp, n, damage


def assert_same_replay(a: EpisodeReplay, b: EpisodeReplay) -> None:
    assert len(a) == len(b) and a.id_range() == b.id_range()
    assert a.inserted == b.inserted
    assert (a.r_count, a.r_mean, a.r_m2) == (b.r_count, b.r_mean, b.r_m2)
    assert a.stored_moments() == b.stored_moments()
    order = (a.pos - len(a) + np.arange(len(a))) % a.capacity
    order_b = (b.pos - len(b) + np.arange(len(b))) % b.capacity
    for i, j in zip(order, order_b):  # each episode, oldest first, over its real steps
        assert (a.ids[i], a.lengths[i], a.terminated[i], a.weights_version[i]) == (
            b.ids[j],
            b.lengths[j],
            b.terminated[j],
            b.weights_version[j],
        )
        for x, y in zip(a.slot_arrays(i), b.slot_arrays(j)):
            np.testing.assert_array_equal(x, y)
    ba, bb = a.latest(), b.latest()  # the batches the learner samples: the same values
    for k in ("mask", "terminated", "lengths"):
        np.testing.assert_array_equal(getattr(ba, k).numpy(), getattr(bb, k).numpy(), err_msg=k)
    np.testing.assert_array_equal((ba.rewards * ba.mask).numpy(), (bb.rewards * bb.mask).numpy())


def test_round_trip_in_order_with_ids_and_moments(tmp_path):
    rp, _ = filled(tmp_path, 10)
    assert rp.id_range() == (0, 9)
    back, n, damage = reloaded(tmp_path)
    assert n == 10 and damage == []
    assert_same_replay(rp, back)
    # the reloaded replay goes on with the next id
    _, ep_spec = specs()
    back.insert(episodes(ep_spec, 1, seed=5)[0])
    assert back.id_range() == (0, 10)


def test_episodes_without_a_graph_round_trip(tmp_path):
    """The mixer baselines (VDN, QMIX, OW-QMIX, ...) sample no factors: their adjacency is
    a zero-size array, which the store writes and reloads as such (ow_qmix's learner once
    died on its first episode here)."""
    env, ep_spec = specs(n_factors=0)
    rp = EpisodeReplay(12, env, 0, reward_normalisation="scale")
    store = ReplayStore(tmp_path, rp, segment_episodes=4)
    store.load()
    store.attach()
    for ep in episodes(ep_spec, 6):
        rp.insert(ep)
    store.close()
    assert store.error is None and store.written == 6
    back = EpisodeReplay(12, env, 0, reward_normalisation="scale")
    assert ReplayStore(tmp_path, back, segment_episodes=4).load() == 6
    assert_same_replay(rp, back)


def test_the_ring_on_disk_keeps_the_newest_capacity_episodes(tmp_path):
    rp, store = filled(tmp_path, 50, capacity=12, segment_episodes=4)
    segs = sorted(p.name for p in tmp_path.glob("seg-*.rpl"))
    # old segments were dropped: what is left still holds the newest 12 (and at most 2
    # segments more than that)
    assert 12 <= store.episodes_on_disk() <= 12 + 2 * 4
    assert segs[0] != "seg-000000000000.rpl" and len(segs) <= 12 // 4 + 2
    assert rp.id_range() == (38, 49)
    back, n, damage = reloaded(tmp_path)
    assert damage == [] and n == store.episodes_on_disk()
    assert_same_replay(rp, back)


def test_a_torn_last_segment_is_cut_to_its_last_whole_episode(tmp_path):
    filled(tmp_path, 10)
    last = sorted(tmp_path.glob("seg-*.rpl"))[-1]
    size = last.stat().st_size
    with open(last, "r+b") as f:
        f.truncate(size - 7)  # killed mid-write: the last record is torn
    back, n, damage = reloaded(tmp_path)
    assert n == 9 and [w for w, _ in damage] == [TORN]
    assert str(last) in damage[0][1]
    assert back.id_range() == (0, 8)
    # cut on disk: a second load is clean and holds the same
    again, n2, damage2 = reloaded(tmp_path)
    assert n2 == 9 and damage2 == []
    assert_same_replay(back, again)


def test_a_segment_with_a_flipped_byte_is_skipped_and_counted(tmp_path):
    rp, _ = filled(tmp_path, 10)  # segments of 4: ids 0-3, 4-7, 8-9
    middle = sorted(tmp_path.glob("seg-*.rpl"))[1]
    assert middle.name == "seg-000000000004.rpl"
    data = bytearray(middle.read_bytes())
    data[len(data) // 2] ^= 0x10
    middle.write_bytes(data)
    back, n, damage = reloaded(tmp_path)
    assert [w for w, _ in damage] == [CORRUPT] and "checksum" in damage[0][1]
    assert n == 6
    ids = back.ids[(back.pos - len(back) + np.arange(len(back))) % back.capacity]
    assert ids.tolist() == [0, 1, 2, 3, 8, 9]  # in order, without the damaged segment's
    assert not middle.exists() and middle.with_name(middle.name + ".damaged").exists()
    assert reloaded(tmp_path)[2] == []  # set aside: counted once


def test_a_damaged_header_is_skipped(tmp_path):
    filled(tmp_path, 10)
    first = sorted(tmp_path.glob("seg-*.rpl"))[0]
    data = bytearray(first.read_bytes())
    data[12] ^= 0xFF  # inside the layout's crc
    first.write_bytes(data)
    back, n, damage = reloaded(tmp_path)
    assert [w for w, _ in damage] == [CORRUPT] and n == 6
    assert back.id_range() == (4, 9)


def test_a_full_queue_blocks_briefly_then_drops_and_counts(tmp_path):
    _, ep_spec = specs()
    rp = replay()
    store = ReplayStore(tmp_path, rp, queue_episodes=2, block_s=0.05)
    store.load()
    rp.on_insert = store._on_insert  # no writer thread: the queue only fills
    eps = episodes(ep_spec, 4)
    t = time.perf_counter()
    for ep in eps:
        rp.insert(ep)
    assert store.dropped == 2 and store.queued() == 2
    assert time.perf_counter() - t >= 0.1  # each drop waited block_s first


@pytest.mark.parametrize("capacity", [1, 12, 5000])
def test_segment_size_default(capacity):
    from learner.store import default_segment_episodes

    k = default_segment_episodes(capacity)
    assert 1 <= k <= 256 and k <= max(1, capacity)
