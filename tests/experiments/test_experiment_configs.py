"""Every experiment config under deploy/configs/experiments/ is a valid `--config`: a
renamed or mistyped key there is named before a user's run starts, not after."""

from __future__ import annotations

from pathlib import Path

import pytest

from ddfg import config as C

EXPERIMENTS = sorted((Path(__file__).parents[1] / "deploy/configs/experiments").glob("*.yaml"))


def test_the_experiments_folder_is_found():
    assert {p.name for p in EXPERIMENTS} >= {"paper-code.yaml", "codes-rules.yaml"}


@pytest.mark.parametrize("path", EXPERIMENTS, ids=lambda p: p.name)
def test_an_experiment_config_loads_and_sets_what_it_says(path):
    cfg = C.load_config(str(path), [])
    if path.name == "codes-rules-switch.yaml":  # codes-rules.yaml, its late phase tied
        rules = C.load_config(str(path.with_name("codes-rules.yaml")), [])
        assert (cfg.algo.late_switch_return, cfg.algo.late_switch_evals) == (20.0, 10)
        same = {"late_switch_return": None, "late_switch_evals": 10}
        assert {**cfg.to_dict()["algo"], **same} == rules.to_dict()["algo"]
        assert cfg.to_dict()["env"] == rules.to_dict()["env"]
    if path.name == "codes-rules.yaml":
        assert (cfg.env.catch_neighbourhood, cfg.env.mask_occupied) == (4, False)
        assert cfg.algo.explore_bias_std == 3.0
        assert cfg.algo.td_over_anneal_start + cfg.algo.td_over_anneal_steps == 500_000
        assert cfg.algo.explore_bias_anneal_start == 700_000
        # pessimistic from when the bias stops: it keeps the late policy from reckless catching
        assert (cfg.algo.td_over_late_weight, cfg.algo.td_over_late_start) == (3.0, 700_000)
