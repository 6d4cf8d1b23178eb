"""bench's shared setup builds a config for every registered algorithm (bench_baselines
measures each one; it once added DDFG's graph-policy key to all of them and failed)."""

from __future__ import annotations

import pytest

from bench.common import default_setup
from ddfg.algos import known


@pytest.mark.parametrize("name", known())
def test_the_bench_setup_builds_each_algorithms_config(name):
    cfg, spec = default_setup([f"algo.name={name}"])
    assert cfg.algo.name == name and spec.n_agents == 9
    assert (getattr(cfg.algo, "graph_policy", None) == "learned") == (name == "ddfg")
