"""DDFG's losses as pure functions (ddfg.algos.ddfg: q_loss, v_loss, factor_advantages,
graph_loss), each against a computation of its own: Q_tot by ``maxplus.evaluate`` on the
dense tables, the PPO objective at ratio 1 and past the clip, GAE standardised."""

from __future__ import annotations

import pytest
import torch

from ddfg import config as C
from ddfg.algos.ddfg import factor_advantages, graph_loss, q_loss, v_loss
from ddfg.algos.ops import masked_mean
from ddfg.method.maxplus import evaluate
from tests.algos.helpers import HOPP3, tiny_batch

LEARNED = [*HOPP3, "algo.graph_policy=learned", "algo.n_factors=3"]


@pytest.fixture(scope="module")
def setup():
    torch.manual_seed(0)
    algo, batch = tiny_batch(C.load_config(None, LEARNED), n=3, store_logp=True)
    with torch.no_grad():  # payoffs large enough that the factors matter
        for p in algo.net.heads.parameters():
            p.normal_(0.0, 0.5)
    return algo, batch


def _brute_q(f, batch, actions):
    """Q_tot [B, T+1] of joint actions [G, N] by evaluating the dense factor graph."""
    B, T1, N = batch.obs.shape[:3]
    avail = batch.avail.reshape(B * T1, N, -1)
    return evaluate(f.graph(avail), actions).reshape(B, T1)


@pytest.mark.parametrize("w", [1.0, 0.1])
def test_q_loss_is_the_weighted_td_error_of_the_evaluated_joint_values(setup, w):
    algo, batch = setup
    B, T1, N = batch.obs.shape[:3]
    T = T1 - 1
    h, groups, f = algo._factors(algo.net.rnn, algo.net.heads, batch)
    with torch.no_grad():
        _, _, f_t = algo._factors(algo.target.rnn, algo.target.heads, batch, groups)
    g = torch.Generator().manual_seed(1)
    avail = batch.avail.reshape(B * T1, N, -1)
    u_next = torch.multinomial(avail.float().reshape(-1, avail.shape[-1]), 1, generator=g)
    u_next = u_next.reshape(B * T1, N)
    loss, q = q_loss(f, f_t, batch, u_next, gamma=0.9, over_weight=w)
    taken = torch.cat([batch.actions, batch.actions.new_zeros(B, 1, N)], 1).reshape(-1, N)
    q_brute = _brute_q(f, batch, taken)[:, :T]
    torch.testing.assert_close(q, q_brute, rtol=1e-5, atol=1e-5)
    y = batch.rewards + 0.9 * (~batch.terminated).float() * _brute_q(f_t, batch, u_next)[:, 1:]
    err = q_brute - y
    weight = torch.where(err > 0, w, 1.0)
    want = (weight * err**2)[batch.mask].mean()
    torch.testing.assert_close(loss, want, rtol=1e-5, atol=1e-6)
    # gradients reach the online net only
    loss.backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in algo.net.heads.parameters())
    assert all(p.grad is None for p in algo.target.parameters())
    algo.net.zero_grad(set_to_none=True)


def test_v_loss_trains_the_v_heads_and_reaches_the_rnn_only_through_h(setup):
    algo, batch = setup
    h, groups, f = algo._factors(algo.net.rnn, algo.net.heads, batch)
    with torch.no_grad():
        h_t, _, _ = algo._factors(algo.target.rnn, algo.target.heads, batch, groups)
    loss = v_loss(algo.vheads, algo.target_v, h.detach(), h_t, f, groups, batch, gamma=0.9)
    assert loss.item() > 0
    loss.backward()
    assert all(p.grad is None for p in algo.net.rnn.parameters())  # detached h
    assert any(p.grad is not None for p in algo.vheads.parameters())
    algo.vheads.zero_grad(set_to_none=True)
    shared = v_loss(algo.vheads, algo.target_v, h, h_t, f, groups, batch, gamma=0.9)
    torch.testing.assert_close(shared, loss)  # the same value either way
    shared.backward()
    assert any(p.grad is not None for p in algo.net.rnn.parameters())
    algo.net.zero_grad(set_to_none=True)
    algo.vheads.zero_grad(set_to_none=True)


def test_factor_advantages_are_standardised_gae():
    g = torch.Generator().manual_seed(0)
    q, v = torch.randn(2, 5, 3, generator=g), torch.randn(2, 5, 3, generator=g)
    mask = torch.ones(2, 5)
    mask[1, 3:] = 0
    adv = factor_advantages(q, v, mask, 0.9)
    valid = mask.bool().unsqueeze(-1).expand_as(adv)
    assert adv[valid].mean().abs() < 1e-6
    assert adv[valid].std(unbiased=False) == pytest.approx(1.0, abs=1e-5)
    # the last valid step of each episode: GAE is its own delta (before standardising)
    raw = factor_advantages(q, v, mask, 0.0)  # lambda * gamma = 0: the deltas themselves
    d = (q - v)[valid]
    torch.testing.assert_close(raw[valid], (d - d.mean()) / (d.std(unbiased=False) + 1e-8))


def test_graph_loss_at_ratio_one_and_past_the_clip(setup):
    algo, batch = setup
    B, T1, N = batch.obs.shape[:3]
    T, M = T1 - 1, batch.adjacency.shape[-1]
    h, _, _ = algo._factors(algo.net.rnn, algo.net.heads, batch)
    probs = algo.net.graph_probs(
        h.detach(), batch.state.reshape(B * T1, -1), batch.alive.reshape(B * T1, N)
    ).reshape(B, T1, N, M)
    from ddfg.method.graph_policy import factor_entropy, set_log_prob

    logp = set_log_prob(
        probs.reshape(-1, N, M), batch.adjacency.reshape(-1, N, M), algo.net.max_order
    ).reshape(B, T1, M)[:, :T]
    adv = torch.randn(B, T, M, generator=torch.Generator().manual_seed(2))
    mask = batch.mask.float()
    valid = batch.mask.unsqueeze(-1).expand_as(adv)
    kw = dict(max_order=algo.net.max_order, clip=0.2, entropy_coef=0.01)
    sel = batch.mask.bool()  # graph_loss takes the valid steps as rows
    rows = (probs[:, :T][sel], batch.adjacency[:, :T][sel])
    loss, parts = graph_loss(*rows, logp.detach()[sel], adv[sel], **kw)
    ent = masked_mean(factor_entropy(probs.reshape(-1, N, M)).reshape(B, T1)[:, :T], mask)
    torch.testing.assert_close(parts["pg"], -adv[valid].mean())  # ratio 1: -mean(adv)
    torch.testing.assert_close(loss, -adv[valid].mean() - 0.01 * ent)
    assert parts["ratio_dev"].item() == pytest.approx(0.0, abs=1e-6)
    # old log-probs far below the new ones: ratio > 1 + clip; with positive advantages
    # the clipped term is the minimum, so the policy-gradient part has no gradient
    kw["entropy_coef"] = 0.0
    loss, _ = graph_loss(*rows, logp.detach()[sel] - 5.0, adv.abs()[sel], **kw)
    loss.backward()
    assert all(p.grad is None or p.grad.abs().max() == 0 for p in algo.net.graph.parameters())
    algo.net.zero_grad(set_to_none=True)
