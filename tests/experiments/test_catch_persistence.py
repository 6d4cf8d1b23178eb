"""experiments.probes.catch_persistence: the untrained-catcher counts experiments/log.md
§4.7 quotes."""

from __future__ import annotations

from ddfg import config as C
from experiments.probes import catch_persistence


def _env(*extra):
    return C.load_config(None, ["env.penalty=-1", "env.time_penalty=0", *extra]).env


def test_the_counts_add_up_to_the_return():
    """With no time penalty the return is 10 per capture minus 1 per failed catch."""
    s = catch_persistence.play(_env(), 1.0, 50)
    assert abs(s["return"] - (10 * s["captures"] - s["failed"])) < 1e-6
    assert s["captures"] > 1  # agents that always catch capture on our rules


def test_never_catching_never_pays_or_costs():
    s = catch_persistence.play(_env(), 0.0, 50)
    assert s == {"captures": 0.0, "failed": 0.0, "return": 0.0}


def test_the_code_rules_need_persistent_catchers():
    code = ("env.catch_neighbourhood=4", "env.mask_occupied=false")
    sometimes = catch_persistence.play(_env(*code), 1 / 6, 50)
    always = catch_persistence.play(_env(*code), 1.0, 50)
    assert always["captures"] > 0.5 > 0.1 > sometimes["captures"]
