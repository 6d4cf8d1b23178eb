"""``ddfg train run.mode=local env.name=smax`` on each map of the paper that SMAX can build.

Through the real CLI, a few thousand env steps per map: the run finishes, every evaluation
line of ``metrics.jsonl`` has the win rate, and the compiled SMAX functions land in the
persistent compilation cache (a fresh one for this module, so the compiles are cold).
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys

import pytest

from ddfg.envs.smax import SMAX_MAPS
from ddfg.records import read_jsonl

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        not all(importlib.util.find_spec(m) for m in ("jax", "jaxmarl")),
        reason="jax/jaxmarl are not installed (pip install 'ddfg[smax]')",
    ),
]

PAPER_MAPS = [name for name, built in SMAX_MAPS.items() if built is not None]
STEPS = 2000


def test_every_paper_map_smax_builds_is_trained():
    assert PAPER_MAPS == ["3s5z", "5m_vs_6m", "8m_vs_9m"]


@pytest.fixture(scope="module")
def jax_cache(tmp_path_factory):
    return tmp_path_factory.mktemp("jax-cache")


@pytest.mark.parametrize("map_name", PAPER_MAPS)
def test_local_run_on_a_paper_map_reports_the_win_rate(map_name, tmp_path, jax_cache):
    run = tmp_path / "run"
    args = [
        "train",
        "run.mode=local",
        "run.progress=false",
        "metrics.port=0",
        "logging.tensorboard=false",
        "env.name=smax",
        f"env.kwargs={{map_name: {map_name}}}",
        f"run.total_env_steps={STEPS}",
        "run.envs_per_actor=8",
        f"eval.every_env_steps={STEPS}",
        "eval.episodes=8",
        "replay.updates_per_round=1",  # the test is the service on SMAX, not the update ratio
        f"run.dir={run}",
    ]
    env = {**os.environ, "DDFG_JAX_CACHE": str(jax_cache)}
    p = subprocess.run(
        [sys.executable, "-m", "launch.cli", *args],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert p.returncode == 0, f"ddfg train on {map_name} failed:\n{p.stdout}\n{p.stderr}"
    lines = read_jsonl(run / "metrics.jsonl")
    evals = [r for r in lines if "test_return_mean" in r]
    assert len(evals) >= 2  # at 0 and at the end
    for r in evals:
        assert 0.0 <= r["test_battle_won_mean"] <= 1.0, r
    end = lines[-1]
    assert end.get("final") and end["env_steps"] >= STEPS and end["updates"] > 0
    assert (run / "checkpoints" / "latest.pt").is_file()
    assert list(jax_cache.glob("jit_step_one-*")), "SMAX's step did not reach the jax cache"
