"""The learner's round: the graph update beside the Q steps reads the round-start Q net."""

from __future__ import annotations

import copy

import pytest
import torch

from ddfg import config as C
from ddfg.envs.registry import env_spec, make_batch_env
from ddfg.rollout import ActorWorker
from learner.learner import Learner

TINY = [
    "env.grid_size=5",
    "env.n_agents=3",
    "env.n_prey=2",
    "env.max_steps=15",
    "algo.n_factors=3",
    "replay.q_episodes=32",
    "replay.batch_episodes=4",
    "replay.update_every_episodes=4",
    "replay.updates_per_round=3",
    "algo.lr_graph=1e-2",
    "algo.graph_policy=learned",
]


def _learner(overlap: bool = True, *extra: str, episodes: int = 8) -> Learner:
    """A learner of TINY (+ ``extra``) that holds ``episodes`` random-policy episodes."""
    cfg = C.load_config(None, TINY + [f"algo.overlap_graph_update={str(overlap).lower()}", *extra])
    lr = Learner(cfg, env_spec(cfg))
    worker = ActorWorker(make_batch_env(cfg.env, 8, 0), lr.algo.make_policy(), epsilon=1.0)
    while lr.episodes < episodes:
        for ep in worker.step():
            lr.insert(ep)
    return lr


def _params(module) -> list[torch.Tensor]:
    return [p.detach().clone() for p in module.parameters()]


def test_the_concurrent_graph_update_equals_the_sequential_one_on_the_round_start_net():
    lr = _learner(overlap=True)
    assert lr.algo.concurrent_graph_job
    ref = copy.deepcopy(lr)  # same buffers, RNG states and networks
    start = copy.deepcopy((ref.algo.net.rnn, ref.algo.net.heads, ref.algo.vheads))
    for _ in range(2):
        lr.train_round()
        # the same round done by hand, in order: Q steps, then the graph update on `start`
        rp = ref.cfg.replay
        batch = ref.graph_buffer.latest()
        for _ in range(rp.updates_per_round):
            ref.algo.update(ref.q_replay.sample(rp.batch_episodes))
        ref.algo.graph_update(batch, q_nets=start)
        start = copy.deepcopy((ref.algo.net.rnn, ref.algo.net.heads, ref.algo.vheads))
    for a, b in zip(_params(lr.algo.net), _params(ref.algo.net)):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    # and the graph policy did train
    assert any(
        not torch.equal(a, b)
        for a, b in zip(_params(lr.algo.net.graph), _params(_learner(True).algo.net.graph))
    )


def test_without_overlap_the_graph_update_reads_the_updated_q_net():
    lr = _learner(overlap=False)
    assert not lr.algo.concurrent_graph_job
    ref = copy.deepcopy(lr)
    lr.train_round()
    rp = ref.cfg.replay
    batch = ref.graph_buffer.latest()
    for _ in range(rp.updates_per_round):
        ref.algo.update(ref.q_replay.sample(rp.batch_episodes))
    ref.algo.graph_update(batch)
    for a, b in zip(_params(lr.algo.net), _params(ref.algo.net)):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_no_update_before_the_warmup_episodes_are_in_the_q_replay():
    """The first round comes update_every_episodes (4) after the warm-up episodes, which
    are owed no updates (the paper's code: the first round after episode 36 of 32 + 4)."""
    for warmup, first_ready in ((0, 4), (12, 16)):
        cfg = C.load_config(None, TINY + [f"replay.warmup_episodes={warmup}"])
        lr = Learner(cfg, env_spec(cfg))
        worker = ActorWorker(make_batch_env(cfg.env, 1, 0), lr.algo.make_policy(), epsilon=1.0)
        ready_at = None
        while ready_at is None:
            for ep in worker.step():
                lr.insert(ep)
                if lr.ready():
                    ready_at = lr.episodes
                    break
        assert ready_at == first_ready, (warmup, ready_at)
        rounds = 0
        while lr.ready():
            lr.train_round()
            rounds += 1
        assert rounds == 1  # one round, not one per warm-up episode


def test_the_graph_policy_trains_only_from_graph_train_start():
    moved = {}
    for start in (0, 10**9):
        lr = _learner(True, f"algo.graph_train_start={start}")
        before = _params(lr.algo.net.graph)
        lr.train_round()
        moved[start] = any(
            not torch.equal(a, b) for a, b in zip(before, _params(lr.algo.net.graph))
        )
        assert ("graph_entropy" in lr.last_stats) == (start == 0)
    assert moved == {0: True, 10**9: False}


def test_round_stats_carry_the_share_of_factors_of_each_order():
    """Uniform graph, N = 3, Dmax = 3: a factor's 3 draws hold 1, 2 or 3 distinct agents
    with probability 3/27, 18/27 and 6/27."""
    lr = _learner(True, "algo.graph_policy=random", episodes=32)
    stats = lr.train_round()
    got = [stats[f"factor_order_{d}"] for d in (1, 2, 3)]
    assert sum(got) == pytest.approx(1.0)
    assert got == pytest.approx([3 / 27, 18 / 27, 6 / 27], abs=0.05)


def test_round_stats_carry_the_running_reward_scale_it_trains_with():
    """With the running-scale normalisation a round logs ``reward_scale``: 1 / the std of
    every reward received so far (what Q's units are); raw rewards log none."""
    import numpy as np

    lr = _learner(True, "env.penalty=-1", episodes=32)
    stats = lr.train_round()
    rb = lr.q_replay
    n = int(rb.lengths[: rb.size].sum())
    seen = np.concatenate([rb.data["rewards"][i, : rb.lengths[i]] for i in range(rb.size)])
    assert n == len(seen) and lr.episodes == rb.size  # nothing evicted yet: all seen are stored
    assert stats["reward_scale"] == pytest.approx(1.0 / seen.astype(np.float64).std(ddof=1))
    raw = _learner(True, "env.penalty=-1", "algo.reward_normalisation=false", episodes=8)
    assert "reward_scale" not in raw.train_round()
