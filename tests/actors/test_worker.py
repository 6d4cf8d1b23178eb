"""The actor worker records what the env did, in the wire format the learner validates."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from actors.sync import episode_bytes
from ddfg import config as C
from ddfg.algos import build
from ddfg.envs.registry import env_spec, make_batch_env
from ddfg.rollout import ActorWorker, evaluate_policy, linear_epsilon
from protocol import EpisodeSpec, decode, validate_episode

TINY = ["env.grid_size=5", "env.n_agents=3", "env.n_prey=2", "env.max_steps=15", "algo.n_factors=2"]


def _setup(extra=()):
    cfg = C.load_config(None, TINY + list(extra))
    spec = env_spec(cfg)
    algo = build(cfg, spec)
    return cfg, spec, algo


def test_episodes_are_valid_wire_messages_and_match_the_env():
    cfg, spec, algo = _setup()
    worker = ActorWorker(make_batch_env(cfg.env, 4, 3), algo.make_policy(), epsilon=0.5, seed=1)
    wire = EpisodeSpec.of(spec, algo.n_factors)
    eps = []
    while len(eps) < 10:
        eps += worker.step()
    for ep in eps:
        T = ep.env_steps
        assert ep.obs.shape == (T + 1, 3, spec.obs_dim) and ep.actions.shape == (T, 3)
        assert np.isclose(ep.rewards.sum(), ep.episode_return)
        # the final observation's graph is stored (bootstrapping through truncation)
        assert ep.adjacency[T].any(axis=0).all()
        # every executed action was available when it was chosen
        taken = np.take_along_axis(ep.avail[:T], ep.actions[..., None].astype(np.int64), -1)
        assert taken.all()
        assert ep.terminated == (T < 15)
        msg = decode(episode_bytes(ep, "r", "actor/0"))
        validate_episode(msg, wire, "r")
    # sequence numbers increase per actor
    assert [e.seq for e in eps] == sorted(e.seq for e in eps)
    assert worker.env_steps >= sum(e.env_steps for e in eps)


def test_exploration_is_uniform_over_available_actions():
    cfg, spec, algo = _setup()
    worker = ActorWorker(make_batch_env(cfg.env, 8, 0), algo.make_policy(), epsilon=1.0)
    counts = np.zeros(spec.n_actions)
    for _ in range(40):
        avail = worker.avail.copy()
        worker.step()
        last = worker.prev.numpy()
        done = (last < 0).any(-1)  # envs that just reset: their action is in the episode
        last = last[~done]
        counts += np.bincount(last.ravel(), minlength=spec.n_actions)
        assert np.take_along_axis(avail[~done], last[..., None], -1).all()
    assert (counts > 0).sum() >= 5  # not stuck on one action


def test_linear_epsilon_schedule():
    eps = linear_epsilon(1.0, 0.05, 50_000)
    assert eps(0) == 1.0 and abs(eps(25_000) - 0.525) < 1e-9 and eps(10**6) == 0.05


def test_weights_version_and_evaluation():
    cfg, spec, algo = _setup()
    pol = algo.make_policy()
    worker = ActorWorker(make_batch_env(cfg.env, 2, 0), pol, epsilon=0.0)
    worker.set_weights(algo.weights(), version=7, global_env_steps=1234)
    assert worker.global_env_steps == 1234
    eps = []
    while not eps:
        eps = worker.step()
    assert all(e.weights_version == 7 for e in eps)
    res = evaluate_policy(make_batch_env(cfg.env, 3, 5), pol, 3)
    assert set(res) >= {"test_return_mean", "test_return_std", "test_length_mean"}
    assert 1 <= res["test_length_mean"] <= 15
    torch.testing.assert_close(
        pol.state_dict()["heads.heads.0.weight"], algo.weights()["heads.heads.0.weight"]
    )


def test_staggered_envs_end_their_first_episodes_spread_over_time():
    # penalty 0 and no catching: prey are never all caught, so only time limits end episodes
    cfg, spec, algo = _setup(["env.max_steps=12"])
    worker = ActorWorker(
        make_batch_env(cfg.env, 4, 3), algo.make_policy(), epsilon=1.0, seed=1, stagger=True
    )
    ends: dict[int, list[tuple[int, int, bool]]] = {}  # step -> (env steps, seq, terminated)
    for step in range(1, 37):
        for ep in worker.step():
            ends.setdefault(step, []).append((ep.env_steps, ep.seq, ep.terminated))
    first = sorted(ends.items())[:4]
    # without captures the first episodes end at 3, 6, 9, 12 steps (one env each), truncated
    truncated = [e for _, es in ends.items() for e in es if not e[2]]
    assert len(truncated) >= 4
    lengths = sorted(e[0] for _, es in first for e in es if not e[2])
    assert {3, 6, 9} <= set(lengths) or any(e[2] for _, es in first for e in es)
    # afterwards every truncated episode is a full 12 steps: only the first one is cut
    later = [e for step, es in ends.items() if step > 12 for e in es if not e[2]]
    assert later and all(e[0] == 12 for e in later)
    # and episodes never all end in the same step (unlike the unstaggered worker)
    assert max(len(es) for es in ends.values()) < 4


def test_unstaggered_envs_end_together_at_the_time_limit():
    cfg, spec, algo = _setup(["env.max_steps=12"])
    worker = ActorWorker(make_batch_env(cfg.env, 4, 3), algo.make_policy(), epsilon=1.0, seed=1)
    for _ in range(11):
        assert all(ep.terminated for ep in worker.step())
    assert all(not ep.terminated for ep in worker.step())


def test_graph_stats_count_orders_and_the_distance_inside_factors():
    from ddfg.rollout import GraphStats

    class Grid:  # positions only
        agent_positions = None

    stats = GraphStats(Grid(), n_factors=2)
    adj = np.zeros((2, 3, 2), dtype=bool)
    adj[0, [0, 1, 2], 0] = True  # env 0: factor 0 = {0, 1, 2}, factor 1 = {1}
    adj[0, 1, 1] = True
    adj[1, [0, 1], :] = True  # env 1 does not count
    pos = np.array([[[0, 0], [0, 3], [2, 1]], [[0, 0], [9, 9], [5, 5]]])
    stats.add(adj, pos, np.array([True, False]))
    got = stats.summary()
    assert got["test_factor_order_1"] == 0.5 and got["test_factor_order_3"] == 0.5
    assert got["test_factor_order_2"] == 0.0
    assert got["test_factor_distance"] == pytest.approx((3 + 2 + 2) / 3)  # Chebyshev pairs


def test_evaluation_reports_its_graphs():
    cfg = C.load_config(
        None, ["env.grid_size=5", "env.n_agents=3", "env.n_prey=2", "env.max_steps=10"]
    )
    algo = build(cfg, env_spec(cfg))
    res = evaluate_policy(make_batch_env(cfg.env, 2, 0), algo.make_policy(), 2)
    shares = [res[f"test_factor_order_{d}"] for d in (1, 2, 3)]
    assert sum(shares) == pytest.approx(1.0) and shares[2] > 0
    assert 0 < res["test_factor_distance"] <= 4  # cells on a 5 x 5 grid
