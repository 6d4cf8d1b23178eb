"""experiments.probes.graph_ablation: one checkpoint's Q under several evaluation-graph
rules, on the same start states, paired against the uniform graph."""

from __future__ import annotations

import numpy as np
import pytest

from ddfg import config as C
from experiments.probes import graph_ablation
from launch.local import train_local
from tests.algos.helpers import LOCAL_HOPP


def test_paired_difference_and_its_standard_error():
    a, b = np.array([3.0, 5.0, 10.0, 0.0]), np.array([1.0, 5.0, 4.0, 1.0])
    d = a - b
    mean, se = graph_ablation.paired(a, b)
    assert mean == pytest.approx(d.mean())
    assert se == pytest.approx(d.std(ddof=1) / 2.0)


def test_an_untrained_learned_graph_is_uniform_and_the_arms_are_paired(tmp_path):
    """An untrained learned graph is exactly uniform (zero logits), so under the same seeds
    ``sample`` and ``uniform`` play the very same episodes: a difference of exactly 0 says
    the arms share their start states and graph draws (unpaired envs would differ)."""
    run = tmp_path / "run"
    keys = [*LOCAL_HOPP, f"run.dir={run}", "run.total_env_steps=200", "env.penalty=-1"]
    keys += ["algo.graph_policy=learned", "algo.n_factors=2", "algo.graph_train_start=100000"]
    train_local(C.load_config(None, keys))
    rows = graph_ablation.ablate(
        str(run / "checkpoints" / "latest.pt"), 6, [0, 3], ["sample", "uniform"]
    )
    by = {r["rule"]: r for r in rows}
    assert by["sample"]["episodes"] == by["uniform"]["episodes"] == 12
    assert by["sample"]["return_mean"] == by["uniform"]["return_mean"]
    assert by["sample"]["minus_uniform"] == 0.0 and "minus_uniform" not in by["uniform"]
    assert "factor_distance" in by["sample"]  # HO-PP reports where its factors' agents are


def test_a_rule_with_a_factor_fraction_evaluates_on_the_denser_graph(tmp_path, monkeypatch):
    """``uniform:F``: the same draws at eval.factor_fraction=F, floor(C(3, 3) x F) factors;
    ``uniform:2`` is training's M (2) and plays the very same episodes as ``uniform``."""
    run = tmp_path / "run"
    keys = [*LOCAL_HOPP, f"run.dir={run}", "run.total_env_steps=200", "algo.n_factors=2"]
    keys.append("eval.factor_fraction=null")  # the run's own evaluation: training's M
    train_local(C.load_config(None, keys))
    seen = []
    real = graph_ablation.evaluate_policy

    def spy(env, policy, *a, **k):
        seen.append(policy.adjacency_columns(True))
        return real(env, policy, *a, **k)

    monkeypatch.setattr(graph_ablation, "evaluate_policy", spy)
    rows = graph_ablation.ablate(
        str(run / "checkpoints" / "latest.pt"), 4, [0], ["uniform:2", "uniform:12", "uniform"]
    )
    assert seen == [2, 12, 2]
    assert rows[0]["minus_uniform"] == 0.0 and rows[0]["return_mean"] == rows[2]["return_mean"]


def test_the_oracle_graphs_group_agents_that_stand_near_each_other():
    """``near``: a factor is its anchor and the Dmax - 1 agents nearest it (no closer agent
    left out); ``prey``: a living prey's factor holds its Dmax nearest agents (brute force
    over random scenes)."""
    rng = np.random.default_rng(0)
    for _ in range(40):
        B, N, P, M, k = 3, 9, 4, 6, 3
        apos = rng.integers(0, 10, size=(B, N, 2))
        ppos = rng.integers(0, 10, size=(B, P, 2))
        palive = rng.random((B, P)) < 0.6
        cheb = np.abs(apos[:, :, None] - apos[:, None]).max(-1)
        near = graph_ablation.proximity_graph("near", apos, M, k, rng)
        assert (near.sum(1) == k).all()
        for b in range(B):
            for j in range(M):
                members = set(np.flatnonzero(near[b, :, j]))
                # some member is the anchor: the others are its nearest, none nearer left out
                ok = [
                    a
                    for a in members
                    if max(cheb[b, a, m] for m in members - {a})
                    <= min(cheb[b, a, o] for o in set(range(N)) - members)
                ]
                assert ok, (b, j, members)
        prey = graph_ablation.proximity_graph("prey", apos, M, k, rng, ppos, palive)
        for b in range(B):
            for j, p in enumerate(np.flatnonzero(palive[b])):
                d = np.abs(apos[b] - ppos[b, p]).max(-1)
                members = np.flatnonzero(prey[b, :, j])
                others = np.setdiff1d(np.arange(N), members)
                assert len(members) == k and d[members].max() <= d[others].min()
    with pytest.raises(ValueError, match="unknown oracle rule 'far'"):
        graph_ablation.proximity_graph("far", apos, M, k, rng)
