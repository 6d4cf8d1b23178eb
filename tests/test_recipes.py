"""The shipped recipes (ddfg/configs/recipes/) are valid `--config` files that set what
their headers say (the exploratory arms are in experiments/configs/, tested there)."""

from __future__ import annotations

import pytest

from ddfg import config as C

RECIPES = sorted((C.CONFIG_DIR / "recipes").glob("*.yaml"))


def test_the_recipes_folder_is_found():
    assert {p.name for p in RECIPES} >= {"paper-code.yaml", "codes-rules.yaml"}


@pytest.mark.parametrize("path", RECIPES, ids=lambda p: p.name)
def test_a_recipe_loads_and_sets_what_it_says(path):
    cfg = C.load_config(str(path), [])
    if path.name == "codes-rules.yaml":
        assert (cfg.env.catch_neighbourhood, cfg.env.mask_occupied) == (4, False)
        assert cfg.algo.explore_bias_std == 3.0
        # rank 2 and the plain MSE until the late phase (the rank-1 recipe: optimistic early)
        assert cfg.algo.cp_rank == 2
        assert (cfg.algo.td_over_weight, cfg.algo.td_over_weight_finish) == (1.0, None)
        assert cfg.algo.explore_bias_anneal_start == 700_000
        # pessimistic from when the bias stops: it keeps the late policy from reckless catching
        assert (cfg.algo.td_over_late_weight, cfg.algo.td_over_late_start) == (3.0, 700_000)
    if path.name == "smac.yaml":  # the paper's SMAC column of the released runs
        assert (cfg.env.name, cfg.env.kwargs["map_name"]) == ("smax", "3s5z")
        a = cfg.algo
        assert (a.max_order, a.lr_q, a.gamma, a.gae_lambda, a.lr_graph) == (
            2,
            5e-4,
            0.97,
            0.95,
            1e-6,
        )
        assert a.td_over_weight == 1.0 and a.td_over_weight_finish is None  # the plain MSE
        assert not a.reward_normalisation and (cfg.eval.every_env_steps, cfg.eval.episodes) == (
            20_000,
            32,
        )


def test_the_smac_recipes_common_part_serves_the_baselines():
    """Its header's command line for QMIX and DCG: the same settings where they share them."""
    common = (C.CONFIG_DIR / "recipes" / "smac.yaml").read_text().split("Other algorithms")[1]
    keys = [w for w in common.split() if "=" in w and not w.startswith("ddfg")]
    assert "algo.lr_q=0.0005" in keys and "env.name=smax" in keys
    for algo in ("qmix", "dcg"):
        cfg = C.load_config(None, [f"algo.name={algo}", *keys])
        assert (cfg.algo.lr_q, cfg.algo.gamma, cfg.eval.episodes) == (5e-4, 0.97, 32)


@pytest.mark.parametrize("name", ["smac.yaml", "learned-graph.yaml", "paper-code.yaml"])
def test_a_recipe_keeps_the_settings_its_runs_had_when_the_default_moved(name):
    """Their documented runs predate 2026-12-24's default (CP rank 2, the early action bias,
    replay 500, 8 updates a round): each names rank 1, no bias, replay 5000, 4 updates."""
    cfg = C.load_config(str(C.CONFIG_DIR / "recipes" / name), [])
    assert C.load_config().algo.cp_rank == 2  # the default did move
    assert (cfg.algo.cp_rank, cfg.algo.explore_bias_std) == (1, 0.0)
    assert (cfg.replay.q_episodes, cfg.replay.updates_per_round) == (5000, 4)
    if name == "learned-graph.yaml":  # the previous default's optimistic loss, annealed
        assert (cfg.algo.td_over_weight, cfg.algo.td_over_weight_finish) == (0.1, 1.0)
    codes = C.load_config(str(C.CONFIG_DIR / "recipes" / "codes-rules.yaml"), [])
    assert (codes.replay.q_episodes, codes.replay.updates_per_round) == (5000, 4)
