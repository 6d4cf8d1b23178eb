"""experiments.probes.teams_structure and experiments.tools.teams_tables on a tiny real
teams-game run: what experiments/log.md §4.5 reads the learned graphs and factor tables
with."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from experiments.probes import teams_structure
from experiments.tools import teams_tables

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def teams_run(tmp_path_factory) -> Path:
    run = tmp_path_factory.mktemp("teams") / "run"
    args = [
        "--config", str(ROOT / "experiments/configs/teams.yaml"),
        "algo.graph_policy=random", "run.total_env_steps=600", "run.progress=false",
        "metrics.port=0", "eval.every_env_steps=300", f"run.dir={run}",
    ]  # fmt: skip
    p = subprocess.run(
        [sys.executable, "-m", "launch.cli", "train", *args],
        capture_output=True, text=True, timeout=300, cwd=ROOT,
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    return run


def test_a_uniform_graph_holds_teams_as_often_as_chance(teams_run):
    s = teams_structure.structure(teams_run, n_envs=512, greedy_graph=False)
    # 25 distinct triples of 9 agents: a factor is one of the 3 teams w.p. 3/84 = 3.6%, a
    # team is held by a graph w.p. 1 - (83/84)^25 = 26%
    assert 0.025 < s["factor_is_a_team"] < 0.047
    assert 0.20 < s["team_held"] < 0.32
    assert s["factors"] == 25


def test_the_table_probe_finds_team_triples_and_scores_both_kinds(teams_run):
    t = teams_tables.tables(teams_run, n_episodes=128)
    assert 128 * 25 * 0.02 < t["team_factors"] < 128 * 25 * 0.06
    for key in ("interaction_team", "interaction_other"):
        assert t[key] >= 0.0  # an RMS
    assert all(k in t for k in ("score_team", "score_other"))


def test_a_dir_without_a_checkpoint_is_named(tmp_path):
    from learner.checkpoint import CheckpointError

    with pytest.raises(CheckpointError, match="no checkpoint at .*latest.pt"):
        teams_tables.tables(tmp_path, n_episodes=8)
