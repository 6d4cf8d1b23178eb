"""Episodic replay buffers (learner.replay.EpisodeReplay)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ddfg.spec import EnvSpec
from learner.replay import EpisodeReplay
from protocol.testing import random_episode
from protocol.validate import EpisodeSpec

N, A, O, S, L, M = 3, 5, 4, 6, 10, 5


def specs(n_agents=N, n_factors=M, obs_dtype="uint8", state_dtype="float32", limit=L):
    env = EnvSpec(
        n_agents=n_agents,
        n_actions=A,
        obs_dim=O,
        state_dim=S,
        episode_limit=limit,
        obs_dtype=obs_dtype,
        state_dtype=state_dtype,
    )
    ep = EpisodeSpec(
        n_agents=n_agents,
        n_actions=A,
        obs_dim=O,
        state_dim=S,
        n_factors=n_factors,
        obs_dtype=obs_dtype,
        state_dtype=state_dtype,
        max_steps=limit,
    )
    return env, ep


def episodes(ep_spec, count, seed=0, max_order=3):
    rng = np.random.default_rng(seed)
    out = []
    for k in range(count):
        T = int(rng.integers(1, ep_spec.max_steps + 1))
        out.append(
            random_episode(
                ep_spec, T, rng=seed * 1000 + k, seq=k, weights_version=k, max_order=max_order
            )
        )
    return out


def assert_matches(batch, b, ep, *, scale=1.0, logp=True):
    """Row b of a padded batch holds episode ep (over its real steps)."""
    T = ep.actions.shape[0]
    assert int(batch.lengths[b]) == T
    np.testing.assert_array_equal(batch.obs[b, : T + 1].numpy(), ep.obs)
    np.testing.assert_array_equal(batch.state[b, : T + 1].numpy(), ep.state)
    np.testing.assert_array_equal(batch.avail[b, : T + 1].numpy(), ep.avail.astype(bool))
    np.testing.assert_array_equal(batch.alive[b, : T + 1].numpy(), ep.alive.astype(bool))
    np.testing.assert_array_equal(batch.actions[b, :T].numpy(), ep.actions.astype(np.int64))
    np.testing.assert_allclose(batch.rewards[b, :T].numpy(), ep.rewards * scale, rtol=1e-6)
    np.testing.assert_array_equal(batch.adjacency[b, : T + 1].numpy(), ep.adjacency)
    if logp:
        np.testing.assert_array_equal(batch.graph_logp[b, : T + 1].numpy(), ep.graph_logp)
    assert bool(batch.terminated[b, T - 1]) == ep.terminated


def test_insert_and_batch_round_trip_dtypes_and_shapes():
    env, eps = specs()
    rb = EpisodeReplay(8, env, M, store_logp=True)
    eps_ = episodes(eps, 5)
    slots = [rb.insert(e) for e in eps_]
    assert slots == [0, 1, 2, 3, 4] and len(rb) == 5
    batch = rb.batch(np.array(slots))
    Tm = max(e.actions.shape[0] for e in eps_)
    assert batch.obs.shape == (5, Tm + 1, N, O) and batch.obs.dtype == torch.uint8
    assert batch.state.shape == (5, Tm + 1, S) and batch.state.dtype == torch.float32
    assert batch.avail.dtype == torch.bool and batch.alive.dtype == torch.bool
    assert batch.actions.dtype == torch.int64 and batch.actions.shape == (5, Tm, N)
    assert batch.adjacency.shape == (5, Tm + 1, N, M)
    assert batch.adjacency.dtype == torch.bool
    assert batch.graph_logp.shape == (5, Tm + 1, M)
    assert batch.mask.shape == batch.terminated.shape == batch.rewards.shape == (5, Tm)
    for b, e in enumerate(eps_):
        assert_matches(batch, b, e)


def test_sample_returns_stored_episodes():
    env, eps = specs(obs_dtype="float32")
    rb = EpisodeReplay(16, env, M, seed=3)
    eps_ = episodes(eps, 6, seed=1)
    for e in eps_:
        rb.insert(e)
    batch = rb.sample(4)
    assert batch.lengths.shape == (4,)
    assert batch.graph_logp is None  # store_logp=False
    by_rewards = {e.rewards.tobytes(): e for e in eps_}
    seen = set()
    for b in range(4):
        T = int(batch.lengths[b])
        key = batch.rewards[b, :T].numpy().tobytes()
        assert key in by_rewards
        assert_matches(batch, b, by_rewards[key], logp=False)
        seen.add(key)
    assert len(seen) == 4  # without replacement when enough are stored
    # fewer stored than asked: with replacement, still n episodes
    assert rb.sample(20).lengths.shape == (20,)


def test_sample_is_reproducible_by_seed():
    env, eps = specs()
    a, b = EpisodeReplay(16, env, M, seed=7), EpisodeReplay(16, env, M, seed=7)
    for e in episodes(eps, 10, seed=2):
        a.insert(e)
        b.insert(e)
    for _ in range(3):
        x, y = a.sample(5), b.sample(5)
        x, y = x.tensors(), y.tensors()
        assert all(torch.equal(x[k], y[k]) for k in x)


@pytest.mark.parametrize("n_agents,n_factors", [(2, 1), (3, 5), (4, 8), (9, 25), (5, 3), (3, 0)])
def test_adjacency_bitpacking_round_trip(n_agents, n_factors):
    env, eps = specs(n_agents=n_agents, n_factors=n_factors, limit=6)
    rb = EpisodeReplay(4, env, n_factors, store_logp=True)
    assert rb.adj_bytes == (n_agents * n_factors + 7) // 8
    ep = random_episode(eps, 6, rng=n_agents, max_order=3)
    # include all-True and all-False steps
    ep.adjacency[0] = True
    ep.adjacency[1] = False
    rb.insert(ep)
    got = rb.batch(np.array([0])).adjacency[0].numpy()
    np.testing.assert_array_equal(got, ep.adjacency)


def test_ring_overwrite_keeps_newest_capacity_episodes():
    env, eps = specs()
    rb = EpisodeReplay(4, env, M)
    eps_ = episodes(eps, 11, seed=5)
    for e in eps_:
        rb.insert(e)
    assert len(rb) == 4 and rb.inserted == 11
    batch = rb.latest()
    for b, e in enumerate(eps_[-4:]):
        assert_matches(batch, b, e, logp=False)
    # a sample only ever sees the newest 4
    newest = {e.rewards.tobytes() for e in eps_[-4:]}
    s = rb.sample(4)
    got = {s.rewards[b, : int(s.lengths[b])].numpy().tobytes() for b in range(4)}
    assert got == newest


def test_latest_n_is_most_recent_oldest_first():
    env, eps = specs()
    rb = EpisodeReplay(5, env, M, store_logp=True)
    eps_ = episodes(eps, 7, seed=6)
    for k, e in enumerate(eps_):
        rb.insert(e)
        if k == 1:
            batch = rb.latest(3)  # fewer stored than asked
            assert batch.lengths.shape == (2,)
            assert_matches(batch, 0, eps_[0])
            assert_matches(batch, 1, eps_[1])
    batch = rb.latest(3)
    assert batch.lengths.shape == (3,)
    for b, e in enumerate(eps_[4:]):
        assert_matches(batch, b, e)
    assert rb.latest().lengths.tolist() == [e.actions.shape[0] for e in eps_[2:]]


def test_padding_of_mask_terminated_and_avail():
    env, eps = specs()
    rb = EpisodeReplay(4, env, M)
    short = random_episode(eps, 3, rng=1)
    long = random_episode(eps, 7, rng=2)
    short.terminated, long.terminated = True, False
    short.avail[:] = 0
    short.avail[..., 1] = 1  # only action 1 available over the real steps
    rb.insert(short)
    rb.insert(long)
    batch = rb.batch(np.array([0, 1]))
    assert batch.mask.tolist() == [[True] * 3 + [False] * 4, [True] * 7]
    assert batch.terminated.tolist() == [[False, False, True] + [False] * 4, [False] * 7]
    av = batch.avail[0].numpy()  # [T+1=8, N, A]
    want = np.zeros((4, N, A), dtype=bool)
    want[..., 1] = True
    np.testing.assert_array_equal(av[:4], want)  # steps 0..3: real (3 is the final obs)
    assert av[4:].all()  # padding steps: every action available
    np.testing.assert_array_equal(batch.avail[1].numpy(), long.avail.astype(bool))


def test_episode_too_long_is_rejected_and_buffer_unchanged():
    env, eps = specs(limit=5)
    _, eps_long = specs(limit=8)
    rb = EpisodeReplay(4, env, M)
    with pytest.raises(ValueError, match="episode length 8"):
        rb.insert(random_episode(eps_long, 8, rng=0))
    assert len(rb) == 0 and rb.inserted == 0


def test_reward_normalisation_scale_is_inverse_std_of_all_inserted():
    env, eps = specs()
    rb = EpisodeReplay(3, env, M, reward_normalisation=True)
    plain = EpisodeReplay(3, env, M, reward_normalisation=False)
    eps_ = episodes(eps, 8, seed=9)
    for e in eps_:
        e.rewards[:] = e.rewards * 4.0 + 1.5
        rb.insert(e)
        plain.insert(e)
    all_r = np.concatenate([e.rewards for e in eps_]).astype(np.float64)
    assert rb.reward_scale() == pytest.approx(1.0 / all_r.std(ddof=1), rel=1e-9)
    assert plain.reward_scale() == 1.0
    batch, raw = rb.latest(), plain.latest()
    np.testing.assert_allclose(
        batch.rewards.numpy(), raw.rewards.numpy() * rb.reward_scale(), rtol=1e-6
    )


def test_reward_normalisation_constant_rewards_keep_scale_one():
    env, eps = specs()
    rb = EpisodeReplay(3, env, M, reward_normalisation=True)
    for e in episodes(eps, 3):
        e.rewards[:] = -1.0
        rb.insert(e)
    assert rb.reward_scale() == 1.0


def _save_load(obj, tmp_path):
    path = tmp_path / "replay.pt"
    torch.save(obj, path)
    return torch.load(path, weights_only=True)


def _assert_same(x, y):
    x, y = x.tensors(), y.tensors()
    assert x.keys() == y.keys()
    for k in x:
        assert torch.equal(x[k], y[k]), k


@pytest.mark.parametrize("store_logp", [True, False])
def test_state_dict_round_trip_wrapped_ring(tmp_path, store_logp):
    env, eps = specs(obs_dtype="float32")
    kw = dict(store_logp=store_logp, reward_normalisation=True)
    rb = EpisodeReplay(5, env, M, **kw)
    eps_ = episodes(eps, 8, seed=11)
    for e in eps_:
        rb.insert(e)
    fresh = EpisodeReplay(5, env, M, **kw)
    fresh.load_state_dict(_save_load(rb.state_dict(), tmp_path))
    assert len(fresh) == 5 and fresh.inserted == 8
    assert fresh.reward_scale() == rb.reward_scale()
    _assert_same(rb.latest(), fresh.latest())
    # the next insert overwrites the oldest episode in both
    more = episodes(eps, 2, seed=12)
    for e in more:
        rb.insert(e)
        fresh.insert(e)
    _assert_same(rb.latest(), fresh.latest())
    assert fresh.reward_scale() == pytest.approx(rb.reward_scale(), rel=1e-12)


def test_state_dict_round_trip_identical_samples(tmp_path):
    env, eps = specs()
    rb = EpisodeReplay(10, env, M, store_logp=True, seed=4)
    for e in episodes(eps, 6, seed=13):
        rb.insert(e)
    fresh = EpisodeReplay(10, env, M, store_logp=True, seed=4)
    fresh.load_state_dict(_save_load(rb.state_dict(), tmp_path))
    for _ in range(3):
        _assert_same(rb.sample(4), fresh.sample(4))


def test_load_into_smaller_buffer_keeps_newest(tmp_path):
    env, eps = specs()
    rb = EpisodeReplay(6, env, M)
    eps_ = episodes(eps, 6, seed=14)
    for e in eps_:
        rb.insert(e)
    small = EpisodeReplay(3, env, M)
    small.load_state_dict(_save_load(rb.state_dict(), tmp_path))
    assert len(small) == 3
    batch = small.latest()
    for b, e in enumerate(eps_[-3:]):
        assert_matches(batch, b, e, logp=False)
    small.insert(eps_[0])  # overwrites the oldest kept (eps_[3])
    batch = small.latest()
    for b, e in enumerate([eps_[4], eps_[5], eps_[0]]):
        assert_matches(batch, b, e, logp=False)


def test_standardise_uses_the_moments_of_the_steps_stored_now(tmp_path):
    """``"standardise"`` (the paper's code): (r - mean) / std over the valid steps of the
    episodes in the buffer now: evicted episodes no longer count, padding never does."""
    env, eps = specs()
    rb = EpisodeReplay(3, env, M, reward_normalisation="standardise")
    eps_ = episodes(eps, 7, seed=4)
    for e in eps_:
        e.rewards[:] = e.rewards * 3.0 - 2.0
        rb.insert(e)
    kept = np.concatenate([e.rewards for e in eps_[-3:]]).astype(np.float64)
    mean, std = rb.stored_moments()
    assert mean == pytest.approx(kept.mean(), rel=1e-9)
    assert std == pytest.approx(kept.std(), rel=1e-9)
    batch = rb.latest()
    for b, e in enumerate(eps_[-3:]):
        T = e.actions.shape[0]
        np.testing.assert_allclose(
            batch.rewards[b, :T].numpy(),
            (e.rewards - kept.mean()) / kept.std(),
            rtol=1e-5,
            atol=1e-6,
        )
    # a checkpoint keeps them (and one from before the per-slot sums recomputes them)
    state = rb.state_dict()
    again = EpisodeReplay(3, env, M, reward_normalisation="standardise")
    again.load_state_dict(state)
    assert again.stored_moments() == pytest.approx((mean, std))
    old = {k: v for k, v in state.items() if k not in ("r_sum", "r_sq")}
    older = EpisodeReplay(3, env, M, reward_normalisation="standardise")
    older.load_state_dict(old)
    assert older.stored_moments() == pytest.approx((mean, std))


def test_time_limit_terminal_marks_full_length_episodes_only():
    env, eps = specs()
    flags = {}
    for on in (False, True):
        rb = EpisodeReplay(4, env, M, time_limit_terminal=on)
        for T in (L, 3):  # cut by the step limit; cut short (a staggered first episode)
            e = random_episode(eps, T, rng=T, seq=0, weights_version=0)
            e.terminated = False
            rb.insert(e)
        batch = rb.latest()
        lens = batch.lengths
        flags[on] = [bool(batch.terminated[b, int(lens[b]) - 1]) for b in range(2)]
    assert flags == {False: [False, False], True: [True, False]}
