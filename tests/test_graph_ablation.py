"""scripts/graph_ablation.py: one checkpoint's Q under several evaluation-graph rules, on
the same start states, paired against the uniform graph."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from ddfg import config as C
from launch.local import train_local
from tests.algos.helpers import LOCAL_HOPP

spec = importlib.util.spec_from_file_location(
    "graph_ablation", Path(__file__).resolve().parent.parent / "scripts" / "graph_ablation.py"
)
graph_ablation = importlib.util.module_from_spec(spec)
spec.loader.exec_module(graph_ablation)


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
