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
        assert cfg.algo.td_over_anneal_start + cfg.algo.td_over_anneal_steps == 500_000
        assert cfg.algo.explore_bias_anneal_start == 700_000
        # pessimistic from when the bias stops: it keeps the late policy from reckless catching
        assert (cfg.algo.td_over_late_weight, cfg.algo.td_over_late_start) == (3.0, 700_000)
