"""DCG: equal to DDFG on the full pairwise graph with DCG's scaling and symmetric payoffs;
losses going down; tiny end-to-end runs (HO-PP and the relative-overgeneralisation game)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ddfg import config as C
from ddfg.algos import build
from ddfg.algos.ops import prev_actions
from ddfg.envs.registry import env_spec, make_batch_env
from tests.algos.helpers import (
    TINY,
    losses_go_down,
    play_matrix_game,
    tiny_batch,
    train_tiny_hopp,
)


def test_yaml_sets_dcg_defaults():
    cfg = C.load_config(None, ["algo.name=dcg"])
    assert cfg.algo.maxplus_iterations == 8 and cfg.replay.q_episodes == 500
    assert build(cfg, env_spec(cfg)).n_factors == 36  # C(9, 2)


def _pair(symmetric=True):
    """dcg and ddfg(full, mean scaling, 8 rounds, DCG's rank 1, the plain MSE Q loss of both
    defaults, DCG's symmetric payoffs through ``algo.symmetric_pairs``) holding the same
    weights."""
    torch.manual_seed(0)
    dcg, batch = tiny_batch(C.load_config(None, TINY + ["algo.name=dcg"]))
    cfg = C.load_config(
        None,
        TINY
        + ["algo.graph_policy=full", "algo.maxplus_iterations=8", "algo.cp_rank=1"]
        + [f"algo.symmetric_pairs={str(symmetric).lower()}"],
    )
    assert cfg.algo.qtot_scaling == "mean"
    ddfg = build(cfg, env_spec(cfg))
    # larger weights than the 0.01-gain init, so that the payoffs matter in max-plus
    with torch.no_grad():
        for p in dcg.net.heads.parameters():
            p.normal_(0.0, 0.5)
    ddfg.net.load_state_dict(dcg.net.state_dict(), strict=True)
    ddfg.target.load_state_dict(dcg.target.state_dict(), strict=True)
    return dcg, ddfg, batch


def _q_and_greedy(algo, batch):
    obs, actions = batch.obs, batch.actions
    B, T1, N = obs.shape[:3]
    h = algo.net.rnn(obs, prev_actions(actions)).reshape(B * T1, N, -1)
    adj = batch.adjacency.reshape(B * T1, N, -1)
    f = algo.net.factors(h, adj)
    taken = torch.cat([actions, torch.zeros(B, 1, N, dtype=torch.long)], 1).reshape(B * T1, N)
    avail = batch.avail.reshape(B * T1, N, -1)
    return f.value_at(taken).detach(), algo.net.greedy(f, avail)


def test_dcg_equals_ddfg_on_the_full_graph_with_dcg_scaling():
    dcg, ddfg, batch = _pair()
    q1, u1 = _q_and_greedy(dcg, batch)
    q2, u2 = _q_and_greedy(ddfg, batch)
    torch.testing.assert_close(q1, q2, rtol=0, atol=0)
    assert torch.equal(u1, u2)
    # the policies act alike on fresh observations (same graph, same joint actions)
    env = make_batch_env(dcg.cfg.env, 8, 3)
    obs, state, avail = (np.array(x) for x in env.reset())
    outs = []
    for algo in (dcg, ddfg):
        pol = algo.make_policy()
        outs.append(
            pol.act(
                obs,
                state,
                avail,
                np.array(env.alive()),
                torch.full((8, 4), -1),
                pol.initial_state(8),
            )
        )
    assert torch.equal(outs[0].actions, outs[1].actions)
    assert torch.equal(outs[0].adjacency, outs[1].adjacency)
    # and train alike: the same TD loss, step after step
    for _ in range(3):
        a, b = dcg.update(batch), ddfg.update(batch)
        assert a["loss_q"] == pytest.approx(b["loss_q"], rel=1e-6, abs=1e-9)
        assert a["grad_norm_q"] == pytest.approx(b["grad_norm_q"], rel=1e-5)


def test_without_symmetric_payoffs_ddfg_differs_from_dcg():
    dcg, ddfg, batch = _pair(symmetric=False)
    q1, _ = _q_and_greedy(dcg, batch)
    q2, _ = _q_and_greedy(ddfg, batch)
    assert not torch.allclose(q1, q2)


def test_symmetric_payoffs_do_not_depend_on_the_agent_order():
    dcg, _, _ = _pair()
    h = torch.randn(2, 4, dcg.cfg.algo.hidden_dim)
    pairs = torch.tensor([[[0, 3], [1, 2]]]).expand(2, -1, -1)
    fwd = dcg.net.heads.dense(dcg.net.heads.cp_of(h, pairs))
    rev = dcg.net.heads.dense(dcg.net.heads.cp_of(h, pairs.flip(-1)))
    torch.testing.assert_close(fwd, rev.transpose(-1, -2))


def test_update_on_a_fixed_batch_reduces_the_td_loss():
    losses_go_down(C.load_config(None, TINY + ["algo.name=dcg"]))


def test_low_rank_payoffs():
    cfg = C.load_config(None, TINY + ["algo.name=dcg", "algo.cp_rank=2"])
    algo, batch = tiny_batch(cfg)
    assert algo.update(batch)["loss_q"] > 0


def test_trains_on_tiny_hopp_in_local_mode(tmp_path):
    train_tiny_hopp(tmp_path, "dcg")


def test_runs_the_relative_overgeneralisation_game(tmp_path):
    play_matrix_game(tmp_path, "dcg")
