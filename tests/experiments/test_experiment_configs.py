"""Every exploratory arm under experiments/configs/ is a valid `--config`: a renamed or
mistyped key there is named before a run starts, not after."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from ddfg import config as C

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ROOT / "experiments" / "configs"
EXPERIMENTS = sorted(CONFIGS.glob("*.yaml"))
# the shipped recipes/codes-rules.yaml as it was at CP rank 1 (its header says so)
RANK1 = [
    "algo.cp_rank=1",
    "algo.td_over_weight=0.1",
    "algo.td_over_weight_finish=1",
    "algo.td_over_anneal_start=300000",
    "algo.td_over_anneal_steps=200000",
]


def test_the_experiments_folder_is_found():
    assert {p.name for p in EXPERIMENTS} >= {"codes-rules-switch.yaml", "teams.yaml"}


@pytest.mark.parametrize("path", EXPERIMENTS, ids=lambda p: p.name)
def test_an_experiment_config_loads_and_sets_what_it_says(path):
    cfg = C.load_config(str(path), [])
    if path.name == "codes-rules-switch.yaml":  # the rank-1 recipe, its late phase tied
        recipe = C.CONFIG_DIR / "recipes" / "codes-rules.yaml"
        header = " ".join(x.lstrip("# ") for x in recipe.read_text().splitlines() if x[:1] == "#")
        assert all(k in header.split() for k in RANK1)  # the recipe names its rank-1 version
        rules = C.load_config(str(recipe), RANK1)
        assert (cfg.algo.late_switch_return, cfg.algo.late_switch_evals) == (20.0, 10)
        same = {"late_switch_return": None, "late_switch_evals": 10}
        assert {**cfg.to_dict()["algo"], **same} == rules.to_dict()["algo"]
        assert cfg.to_dict()["env"] == rules.to_dict()["env"]
    if path.name == "teams.yaml":
        assert cfg.env.name == "matrix" and len(cfg.env.kwargs["teams"]) == 3
    if path.name == "rank2-stated-u8.yaml":  # log §13, §14: the default's training since
        # 2026-12-24; its runs evaluated on training's 25 factors (the default since 12-25: 84)
        assert cfg.to_dict() == C.load_config(None, ["eval.factor_fraction=null"]).to_dict()
        assert C.load_config().eval.factor_fraction == 1.0
    if path.name == "rank1-optimistic.yaml":  # the default until 2026-12-24, its runs' keys
        a, r = cfg.algo, cfg.replay
        assert (a.cp_rank, a.td_over_weight, a.td_over_weight_finish) == (1, 0.1, 1.0)
        assert (a.td_over_anneal_start, a.td_over_anneal_steps) == (300_000, 700_000)
        assert a.explore_bias_std == 0.0 and (r.q_episodes, r.updates_per_round) == (5000, 4)
    if path.name == "rank2-stated.yaml":  # the arms st-r2r500-sK of log §12, stated rules
        assert (cfg.algo.cp_rank, cfg.algo.td_over_weight, cfg.replay.q_episodes) == (2, 1.0, 500)
        assert cfg.algo.td_over_weight_finish is None
        assert (cfg.env.catch_neighbourhood, cfg.env.mask_occupied) == (8, True)


@pytest.mark.parametrize("path", EXPERIMENTS, ids=lambda p: p.name)
def test_the_header_command_names_this_file_from_the_repo_root(path):
    """The usage line in each header is `ddfg train --config experiments/configs/NAME`."""
    assert f"--config experiments/configs/{path.name}" in path.read_text()


def test_train_takes_an_experiment_config_by_its_path_from_the_root(tmp_path):
    """`ddfg train --config experiments/configs/teams.yaml` from the repo root (the path as
    the headers and the log give it), a few hundred one-step episodes."""
    args = [
        "train", "--config", "experiments/configs/teams.yaml", "run.total_env_steps=64",
        "run.progress=false", "metrics.port=0", "eval.every_env_steps=32",
        f"run.dir={tmp_path / 'run'}",
    ]  # fmt: skip
    p = subprocess.run(
        [sys.executable, "-m", "launch.cli", *args],
        capture_output=True, text=True, timeout=300, cwd=ROOT,
    )  # fmt: skip
    assert p.returncode == 0, p.stderr[-2000:]
    assert (tmp_path / "run" / "metrics.jsonl").exists()
