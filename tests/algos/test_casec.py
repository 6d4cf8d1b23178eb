"""CASEC: the configured number of edges, the highest-variance ones, the sparsity loss;
losses go down; tiny end-to-end runs."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ddfg import config as C
from ddfg.algos import build
from ddfg.algos.casec import casec_edges, sparsity_loss
from ddfg.envs.registry import env_spec, make_batch_env
from ddfg.method.networks import signed_root
from tests.algos.helpers import (
    TINY,
    losses_go_down,
    play_matrix_game,
    tiny_batch,
    train_tiny_hopp,
)


def test_edge_count():
    assert casec_edges(9, 0.3) == 11  # round(10.8)
    assert casec_edges(3, 0.3) == 1
    assert casec_edges(4, 0.3) == 2  # round(1.8)
    assert casec_edges(6, 0.3) == 5  # 4.5 rounds up
    assert casec_edges(5, 0.01) == 1  # at least one
    assert casec_edges(4, 1.0) == 6
    assert casec_edges(1, 0.3) == 0  # no pairs
    cfg = C.load_config(None, ["algo.name=casec"])
    assert build(cfg, env_spec(cfg)).n_factors == 11
    cfg = C.load_config(None, ["algo.name=casec", "algo.casec_edge_fraction=0.5"])
    assert build(cfg, env_spec(cfg)).n_factors == 18


def _reference_zeta(heads, h, avail):
    """zeta_ij = max over directions and available u_i of Var over available u_j of the
    symmetric payoff, from the order-2 head itself (numpy)."""
    lin = heads.heads[1]
    G, N, H = h.shape
    A, K = heads.n_actions, heads.rank
    out = {}
    for g in range(G):
        for i in range(N):
            for j in range(i + 1, N):

                def table(a, b, g=g):
                    cp = signed_root(lin(torch.cat([h[g, a], h[g, b]])).reshape(2, K, A), 2)
                    return torch.einsum("ru,rv->uv", cp[0], cp[1])

                s = (0.5 * (table(i, j) + table(j, i).T)).detach().numpy()
                s = s[np.ix_(avail[g, i], avail[g, j])]
                out[g, i, j] = max(s.var(axis=1).max(), s.var(axis=0).max())
    return out


@pytest.mark.parametrize("fraction", [0.3, 0.6])
def test_keeps_the_configured_number_of_highest_variance_edges(fraction):
    N = 5
    cfg = C.load_config(
        None,
        TINY + ["algo.name=casec", f"env.n_agents={N}", f"algo.casec_edge_fraction={fraction}"],
    )
    torch.manual_seed(1)
    pol = build(cfg, env_spec(cfg)).make_policy()
    with torch.no_grad():
        for p in pol.heads.parameters():
            p.normal_(0.0, 0.5)
    env = make_batch_env(cfg.env, 6, 1)
    obs, state, avail = (np.array(x) for x in env.reset())
    prev, h0 = torch.full((6, N), -1), pol.initial_state(6)
    out = pol.act(obs, state, avail, np.array(env.alive()), prev, h0)
    M = casec_edges(N, fraction)
    assert out.adjacency.shape == (6, N, M) and pol.n_factors == M
    assert (out.adjacency.sum(1) == 2).all()  # every column one edge
    h, _ = pol.rnn.step(torch.as_tensor(obs), prev, h0)
    zeta = _reference_zeta(pol.heads, h, avail.astype(bool))
    for g in range(6):
        chosen = {tuple(np.flatnonzero(out.adjacency[g, :, c])) for c in range(M)}
        assert len(chosen) == M  # distinct edges
        ranked = sorted(
            ((i, j) for (gg, i, j) in zeta if gg == g), key=lambda e: -zeta[g, e[0], e[1]]
        )
        assert chosen == set(ranked[:M])
        kept = min(zeta[g, i, j] for i, j in chosen)
        dropped = max(zeta[g, i, j] for i, j in ranked[M:]) if ranked[M:] else -1.0
        assert kept >= dropped


def test_sparsity_loss_is_the_mean_conditional_payoff_variance():
    rng = np.random.default_rng(0)
    G, N, A = 3, 3, 4
    tables = torch.from_numpy(rng.normal(size=(G, 3, A, A)))
    avail = torch.from_numpy(rng.random((G, N, A)) < 0.7)
    avail[:, :, 0] = True
    steps = torch.tensor([1.0, 1.0, 0.0])
    got = sparsity_loss(tables, avail, steps)
    pairs = [(0, 1), (0, 2), (1, 2)]
    per_step = []
    for g in range(2):
        terms = []
        for p, (i, j) in enumerate(pairs):
            s = tables[g, p].numpy()[np.ix_(avail[g, i].numpy(), avail[g, j].numpy())]
            terms += [s.var(axis=1).mean(), s.var(axis=0).mean()]  # (i, j) and (j, i)
        per_step.append(np.mean(terms))
    assert float(got) == pytest.approx(np.mean(per_step))


def test_update_reduces_the_td_loss_and_reports_the_sparsity_loss():
    cfg = C.load_config(None, TINY + ["algo.name=casec"])
    _, _, first, last = losses_go_down(cfg)
    assert "loss_sparse" in first and np.isfinite(last["loss_sparse"])


def test_the_sparsity_loss_shrinks_the_payoff_variance():
    """From the same start, with a large weight the payoff variance ends far below where
    the TD loss alone takes it."""
    ends = {}
    for coef in (0.0, 10.0):
        cfg = C.load_config(None, TINY + ["algo.name=casec", f"algo.casec_sparsity_coef={coef}"])
        torch.manual_seed(0)
        algo, batch = tiny_batch(cfg)
        with torch.no_grad():
            for p in algo.net.heads.parameters():
                p.normal_(0.0, 0.3)
        algo.target.load_state_dict(algo.net.state_dict())
        for _ in range(30):
            stats = algo.update(batch)
        ends[coef] = stats["loss_sparse"]
    assert ends[10.0] < 0.5 * ends[0.0]


def test_trains_on_tiny_hopp_in_local_mode(tmp_path):
    lines = train_tiny_hopp(tmp_path, "casec")
    assert any("loss_sparse" in r for r in lines)


def test_runs_the_relative_overgeneralisation_game(tmp_path):
    play_matrix_game(tmp_path, "casec")
