"""DDFG end to end on small problems: relative overgeneralisation, losses going down."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ddfg import config as C
from ddfg.runner import train_local
from tests.algos.helpers import TINY, greedy_joint_action, matrix_game, tiny_batch

RO_GAME = matrix_game(2000, 1500, "algo.n_factors=2", "eval.graph=mode", "run.seed=0")


@pytest.mark.slow
def test_relative_overgeneralisation_needs_a_third_order_factor(tmp_path):
    """The optimum (all three agents pick 0) needs one factor over all three agents: DDFG
    with Dmax 3 finds it; the same code without sampled factors (VDN) settles for 'safe'."""
    results = {}
    for gp in ("learned", "none"):
        cfg = C.load_config(None, RO_GAME + [f"algo.graph_policy={gp}",
                                            f"run.dir={tmp_path / gp}"])
        results[gp] = train_local(cfg)["test_return_mean"]
    assert results["learned"] == pytest.approx(5.0)
    assert greedy_joint_action(tmp_path / "learned") == (0, 0, 0)
    assert results["none"] < 5.0
    assert greedy_joint_action(tmp_path / "none") != (0, 0, 0)


TINY_HOPP = [*TINY, "algo.n_factors=3"]


def test_update_on_a_fixed_batch_reduces_q_and_v_losses():
    cfg = C.load_config(None, TINY_HOPP)
    torch.manual_seed(0)
    algo, batch = tiny_batch(cfg, store_logp=True)
    first = algo.update(batch)
    for _ in range(60):
        last = algo.update(batch)
    assert last["loss_q"] < 0.5 * first["loss_q"]
    assert last["loss_v"] < 0.8 * first["loss_v"]
    assert np.isfinite(last["grad_norm_q"])


def test_graph_update_improves_the_ppo_objective():
    cfg = C.load_config(None, TINY_HOPP + ["algo.lr_graph=0.001"])
    torch.manual_seed(0)
    algo, batch = tiny_batch(cfg, store_logp=True)
    before = [p.detach().clone() for p in algo.net.graph.parameters()]
    s1 = algo.graph_update(batch)
    s2 = algo.graph_update(batch)
    # after a round of PPO epochs on the same data the clipped surrogate is lower
    assert s2["loss_graph"] < s1["loss_graph"]
    moved = [not torch.equal(a, b) for a, b in zip(before, algo.net.graph.parameters())]
    assert any(moved)


@pytest.mark.parametrize("kind", ["random", "full", "none"])
def test_fixed_graph_policies_have_no_graph_training(kind):
    cfg = C.load_config(None, TINY_HOPP + [f"algo.graph_policy={kind}"])
    algo, batch = tiny_batch(cfg, store_logp=True)
    assert algo.graph_update(batch) == {}
    assert algo.update(batch)["loss_q"] > 0
    if kind == "full":
        assert algo.n_factors == 6  # C(4, 2) pairs
    if kind == "none":
        assert algo.n_factors == 0
