"""DDFG trained in local mode on each map of the paper that SMAX can build.

A few thousand env steps per map: the run finishes, every evaluation line of
``metrics.jsonl`` has the win rate. 3s5z goes through the real CLI (``ddfg train
run.mode=local env.name=smax ...``, the command of the long runs) with a fresh persistent
compilation cache, which the run must fill; the other maps run ``train_local`` (what the CLI
calls) in this process, so they share its imports (start-up is most of a short run).
"""

from __future__ import annotations

import importlib.util
import os
import shlex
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


def overrides(map_name: str, run_dir) -> list[str]:
    return [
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
        f"run.dir={run_dir}",
    ]


def assert_finished_with_win_rates(run) -> None:
    lines = read_jsonl(run / "metrics.jsonl")
    evals = [r for r in lines if "test_return_mean" in r]
    assert len(evals) >= 2  # at 0 and at the end
    for r in evals:
        assert 0.0 <= r["test_battle_won_mean"] <= 1.0, r
    end = lines[-1]
    assert end.get("final") and end["env_steps"] >= STEPS and end["updates"] > 0
    assert (run / "checkpoints" / "latest.pt").is_file()


def test_the_paper_maps_smax_builds():
    assert PAPER_MAPS == ["3s5z", "5m_vs_6m", "8m_vs_9m"]


def test_cli_local_run_on_3s5z_reports_the_win_rate(tmp_path):
    run, cache = tmp_path / "run", tmp_path / "jax-cache"
    p = subprocess.run(
        [sys.executable, "-m", "launch.cli", "train", *overrides("3s5z", run)],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "DDFG_JAX_CACHE": str(cache)},
    )
    assert p.returncode == 0, f"ddfg train on 3s5z failed:\n{p.stdout}\n{p.stderr}"
    assert_finished_with_win_rates(run)
    # the next run of this map loads SMAX's compiled step instead of compiling it
    assert list(cache.glob("jit_step_one-*")), "SMAX's step did not reach the jax cache"


@pytest.mark.parametrize("map_name", [m for m in PAPER_MAPS if m != "3s5z"])
def test_local_run_on_a_paper_map_reports_the_win_rate(map_name, tmp_path):
    from ddfg.config import load_config
    from launch.local import train_local

    run = tmp_path / "run"
    res = train_local(load_config(None, overrides(map_name, run)))
    assert 0.0 <= res["test_battle_won_mean"] <= 1.0
    assert_finished_with_win_rates(run)
    if map_name == "5m_vs_6m":  # its model card: the win rate and the command with the map
        from launch.models import card, export

        out = export(run / "checkpoints" / "latest.pt", tmp_path / "m" / "smax.pt", episodes=8)
        c = card(out.with_suffix(".md"))
        assert c["env"] == "smax" and c["map"] == "5m_vs_6m"
        assert {"env.name=smax", 'env.kwargs={"map_name": "5m_vs_6m"}'} <= set(
            shlex.split(c["command"])  # a shell command: the dict quoted
        ), c["command"]
        for e in c["evaluation"].values():
            assert e["win_rate_ci95"][0] <= e["win_rate"] <= e["win_rate_ci95"][1]
        assert "DDFG on SMAX 5m_vs_6m" in out.with_suffix(".md").read_text()
