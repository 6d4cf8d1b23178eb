"""Tests of the quasi-multinomial graph policy (ddfg.method.graph_policy)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import chisquare

from ddfg.method.graph_policy import (
    GraphPolicy,
    adjacency_from_groups,
    distinct_set_log_prob,
    draw_factor_graph,
    draws_log_prob,
    factor_agents,
    factor_entropy,
    factor_orders,
    group_factors,
    most_probable_sets,
    sample_distinct_factor_graph,
    sample_factor_graph,
    set_log_prob,
    top_agents,
)

# ----------------------------------------------------------------------------- references


def all_sets(n: int, dmax: int) -> list[tuple[int, ...]]:
    """Subsets of size 1..min(dmax, n), size ascending then lexicographic."""
    return [c for d in range(1, min(dmax, n) + 1) for c in itertools.combinations(range(n), d)]


def brute_force_set_probs(p: list[float], dmax: int, coefficients: bool = True) -> dict:
    """P(support == G) by summing the multinomial pmf over every count vector (float)."""
    n = len(p)
    out: dict[tuple[int, ...], float] = {}
    for counts in itertools.product(range(dmax + 1), repeat=n):
        if sum(counts) != dmax:
            continue
        coef = math.factorial(dmax)
        for c in counts:
            coef //= math.factorial(c)
        term = (coef if coefficients else 1) * math.prod(pi**c for pi, c in zip(p, counts))
        support = tuple(i for i, c in enumerate(counts) if c > 0)
        out[support] = out.get(support, 0.0) + term
    return out


def sets_to_adjacency(sets: list[tuple[int, ...]], n: int) -> torch.Tensor:
    """One factor per set: BoolTensor[1, n, len(sets)]."""
    adj = torch.zeros(1, n, len(sets), dtype=torch.bool)
    for j, s in enumerate(sets):
        adj[0, list(s), j] = True
    return adj


def column_probs(p: list[float], m: int, dtype=torch.float64) -> torch.Tensor:
    """The same distribution for m factors: Tensor[1, n, m]."""
    return torch.tensor(p, dtype=dtype)[None, :, None].expand(1, len(p), m).contiguous()


def set_codes(adj: torch.Tensor) -> np.ndarray:
    """Bitmask code of each column's set: adj[B, N, M] -> int64[B*M]."""
    weights = 2 ** torch.arange(adj.shape[1])
    return (adj.long() * weights[None, :, None]).sum(1).flatten().numpy()


def full_set_counts(adj: torch.Tensor, n: int, dmax: int):
    """How often each set of exactly dmax of n agents was drawn: (sets, counts [S])
    (KeyError = a set of another size, which these draws must never give)."""
    sets = [s for s in all_sets(n, dmax) if len(s) == dmax]
    code_of = {sum(1 << i for i in s): k for k, s in enumerate(sets)}
    counts = np.zeros(len(sets))
    codes, freq = np.unique(set_codes(adj), return_counts=True)
    for c, f in zip(codes, freq):
        counts[code_of[int(c)]] += f
    return sets, counts


def pooled_chisquare(observed: np.ndarray, expected: np.ndarray, min_expected: float = 5.0):
    """Chi-square with bins of tiny expectation pooled into one bin."""
    small = expected < min_expected
    obs = np.append(observed[~small], observed[small].sum())
    exp = np.append(expected[~small], expected[small].sum())
    if exp[-1] == 0:
        obs, exp = obs[:-1], exp[:-1]
    return chisquare(obs, exp)


def set_log_prob_inclusion_exclusion(probs, adjacency, max_order: int) -> torch.Tensor:
    """Cross-check of ``set_log_prob`` by inclusion-exclusion, in float64.

    P(support = G) = sum_{S subset G} (-1)^{|G|-|S|} (sum_{i in S} p_i)^Dmax.
    probs: Tensor[B, N, M]; adjacency: BoolTensor[B, N, M] -> float64 Tensor[B, M]
    (log; -inf for empty sets, sets larger than ``max_order`` and zero results). Subject to
    cancellation error for small probabilities; compare in probability space.
    """
    p = probs.double().transpose(1, 2)  # [B, M, N]
    b, n, m = probs.shape
    k = min(max_order, n)
    orders = factor_orders(adjacency)
    members_p = p.gather(2, factor_agents(adjacency, k))  # [B, M, k]
    out = torch.zeros(b, m, dtype=torch.float64, device=probs.device)
    for d in range(1, k + 1):
        masks = torch.tensor(
            list(itertools.product((0.0, 1.0), repeat=d)), dtype=torch.float64, device=p.device
        )  # [2^d, d]
        signs = (-1.0) ** (d - masks.sum(1))
        val = ((members_p[..., :d] @ masks.T) ** max_order * signs).sum(-1)
        out = torch.where(orders == d, val, out)
    return out.clamp_min(0.0).log()


# ----------------------------------------------------------------------------- sampling


PROBS_5 = [0.4, 0.25, 0.15, 0.12, 0.08]


def _sample_counts(p: list[float], dmax: int, n_samples: int, seed: int):
    gen = torch.Generator().manual_seed(seed)
    adj = sample_factor_graph(column_probs(p, n_samples, torch.float32), dmax, generator=gen)
    sets = all_sets(len(p), dmax)
    code_of = {sum(1 << i for i in s): k for k, s in enumerate(sets)}
    counts = np.zeros(len(sets))
    codes, freq = np.unique(set_codes(adj), return_counts=True)
    for c, f in zip(codes, freq):
        counts[code_of[int(c)]] += f  # KeyError = a set that should be impossible
    return sets, counts, adj


@pytest.mark.parametrize("dmax, seed", [(2, 0), (3, 1), (4, 2)])
def test_sampled_sets_match_set_log_prob(dmax, seed):
    n_samples = 60_000
    sets, counts, adj = _sample_counts(PROBS_5, dmax, n_samples, seed)
    assert adj.dtype == torch.bool and adj.shape == (1, 5, n_samples)
    orders = factor_orders(adj)
    assert int(orders.min()) >= 1 and int(orders.max()) <= dmax
    logp = set_log_prob(column_probs(PROBS_5, len(sets)), sets_to_adjacency(sets, 5), dmax)[
        0
    ].numpy()
    expected = np.exp(logp) * n_samples
    assert expected.sum() == pytest.approx(n_samples, rel=1e-9)
    assert pooled_chisquare(counts, expected).pvalue > 1e-3


@pytest.mark.parametrize("dmax, seed", [(2, 3), (3, 4), (4, 5)])
def test_chisquare_rejects_probabilities_without_coefficients(dmax, seed):
    n_samples = 60_000
    sets, counts, _ = _sample_counts(PROBS_5, dmax, n_samples, seed)
    wrong = brute_force_set_probs(PROBS_5, dmax, coefficients=False)
    wrong_p = np.array([wrong[s] for s in sets])
    expected = wrong_p / wrong_p.sum() * n_samples
    assert pooled_chisquare(counts, expected).pvalue < 1e-6


def test_sampling_never_draws_zero_probability_agents_and_is_seeded():
    probs = torch.tensor([0.5, 0.0, 0.3, 0.0, 0.2])[None, :, None].expand(2, 5, 500)
    a = sample_factor_graph(probs, 3, generator=torch.Generator().manual_seed(7))
    b = sample_factor_graph(probs, 3, generator=torch.Generator().manual_seed(7))
    assert torch.equal(a, b)
    assert not a[:, 1].any() and not a[:, 3].any()


# ----------------------------------------------------------------------------- set_log_prob


@st.composite
def probs_and_order(draw):
    n = draw(st.integers(2, 6))
    dmax = draw(st.integers(1, 4))
    raw = draw(st.lists(st.floats(0.05, 1.0), min_size=n, max_size=n))
    zeros = draw(st.lists(st.booleans(), min_size=n, max_size=n))
    raw = [0.0 if z else r for r, z in zip(raw, zeros)]
    if sum(raw) == 0:
        raw[0] = 1.0
    total = sum(raw)
    return [r / total for r in raw], dmax


@settings(max_examples=60, deadline=None)
@given(probs_and_order())
def test_set_log_prob_matches_brute_force_and_inclusion_exclusion(case):
    p, dmax = case
    n = len(p)
    sets = all_sets(n, dmax)
    probs = column_probs(p, len(sets))
    adj = sets_to_adjacency(sets, n)
    got = set_log_prob(probs, adj, dmax)[0]
    ie = set_log_prob_inclusion_exclusion(probs, adj, dmax)[0].exp()
    ref = brute_force_set_probs(p, dmax)
    want = torch.tensor([ref.get(s, 0.0) for s in sets], dtype=torch.float64)
    torch.testing.assert_close(got.exp(), want, rtol=1e-10, atol=1e-14)
    torch.testing.assert_close(ie, want, rtol=1e-8, atol=1e-12)
    assert got.exp().sum().item() == pytest.approx(1.0, abs=1e-12)
    # Exactly the sets that contain a zero-probability agent are -inf.
    has_zero = torch.tensor([any(p[i] == 0 for i in s) for s in sets])
    assert torch.equal(torch.isinf(got), has_zero)
    assert not torch.isnan(got).any()


def test_set_log_prob_invalid_sets_are_minus_inf():
    probs = column_probs([0.1, 0.2, 0.3, 0.4], 3)
    adj = torch.zeros(1, 4, 3, dtype=torch.bool)
    adj[0, :3, 1] = True  # order 3 > Dmax 2
    adj[0, 1, 2] = True  # valid singleton
    out = set_log_prob(probs, adj, 2)
    assert torch.isneginf(out[0, 0]) and torch.isneginf(out[0, 1])
    assert out[0, 2].item() == pytest.approx(math.log(0.2**2))


def test_set_log_prob_matches_float32_and_is_batched():
    gen = torch.Generator().manual_seed(0)
    probs = torch.softmax(torch.randn(7, 9, 25, generator=gen), dim=1)
    adj = sample_factor_graph(probs, 3, generator=gen)
    out32 = set_log_prob(probs, adj, 3)
    out64 = set_log_prob(probs.double(), adj, 3)
    assert out32.dtype == torch.float32 and out32.shape == (7, 25)
    torch.testing.assert_close(out32.double(), out64, rtol=1e-5, atol=1e-5)
    # Batched result equals the per-env result.
    torch.testing.assert_close(set_log_prob(probs[3:4], adj[3:4], 3), out32[3:4])


def test_zero_probability_agents_give_minus_inf_and_finite_gradients():
    logits = torch.randn(2, 5, 6, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    logits = logits.requires_grad_()
    dead = torch.tensor([[False, True, False, False, True], [False, False, False, True, False]])
    probs = torch.softmax(logits.masked_fill(dead[:, :, None], -math.inf), dim=1)
    sets = [(0,), (1,), (0, 2), (1, 3), (2, 3, 4), (0, 2, 3)]
    adj = sets_to_adjacency(sets, 5).expand(2, 5, 6).contiguous()
    out = set_log_prob(probs, adj, 3)
    contains_dead = (adj & dead[:, :, None]).any(1)
    assert torch.equal(torch.isneginf(out), contains_dead)
    assert torch.isfinite(out[~contains_dead]).all()
    out[~contains_dead].sum().backward(retain_graph=True)
    assert torch.isfinite(logits.grad).all() and logits.grad.abs().sum() > 0
    # Even backpropagating through the -inf entries gives zero, not NaN, gradients.
    logits.grad = None
    probs_leaf = probs.detach().requires_grad_()
    set_log_prob(probs_leaf, adj, 3).sum().backward()
    assert torch.isfinite(probs_leaf.grad).all()


def test_set_log_prob_gradcheck():
    gen = torch.Generator().manual_seed(2)
    probs = torch.softmax(torch.randn(2, 5, 8, dtype=torch.float64, generator=gen), dim=1)
    adj = sample_factor_graph(probs, 4, generator=gen)
    adj[0, :, 0] = False
    adj[0, 2, 0] = True  # make sure an order-1 factor is present
    probs = probs.requires_grad_()
    assert torch.autograd.gradcheck(lambda p: set_log_prob(p, adj, 4), (probs,))


# ----------------------------------------------------------------------------- entropy


def test_factor_entropy():
    probs = torch.tensor([[[0.5, 1.0], [0.5, 0.0], [0.0, 0.0]]], dtype=torch.float64)
    ent = factor_entropy(probs)
    assert ent.shape == (1,)
    assert ent.item() == pytest.approx(math.log(2) / 2)
    probs = probs.clone().requires_grad_()
    factor_entropy(probs, alive=torch.tensor([[True, True, False]])).sum().backward()
    assert torch.isfinite(probs.grad).all()
    uniform = torch.full((3, 4, 5), 0.25)
    torch.testing.assert_close(factor_entropy(uniform), torch.full((3,), math.log(4)))


# ----------------------------------------------------------------------------- greedy sets


@pytest.mark.parametrize("n, dmax", [(3, 2), (5, 3), (6, 2), (4, 4), (5, 1)])
def test_most_probable_sets_equals_brute_force(n, dmax):
    gen = torch.Generator().manual_seed(10 * n + dmax)
    probs = torch.softmax(2 * torch.randn(3, n, 7, dtype=torch.float64, generator=gen), dim=1)
    probs[0, 0, :] = 0.0  # a dead agent
    probs[0] /= probs[0].sum(0, keepdim=True)
    got = most_probable_sets(probs, dmax)
    assert got.shape == probs.shape and got.dtype == torch.bool
    for b, j in itertools.product(range(3), range(7)):
        ref = brute_force_set_probs(probs[b, :, j].tolist(), dmax)
        sets = all_sets(n, dmax)
        best = max(sets, key=lambda s: ref.get(s, 0.0))  # max keeps the first on ties
        assert got[b, :, j].nonzero().flatten().tolist() == list(best)


def test_most_probable_sets_ties_go_to_first_enumerated_set():
    # Uniform over 9 agents with Dmax 3: every pair and every triple have probability 6/729.
    got = most_probable_sets(torch.full((2, 9, 4), 1 / 9), 3)
    assert (got.sum(1) == 2).all() and got[:, :2].all()
    got = most_probable_sets(torch.full((1, 4, 1), 0.25), 2)
    assert got[0, :, 0].tolist() == [True, True, False, False]


def test_most_probable_sets_chunks(monkeypatch):
    import ddfg.method.graph_policy as gp

    gen = torch.Generator().manual_seed(3)
    probs = torch.softmax(torch.randn(4, 8, 5, generator=gen), dim=1)
    full = most_probable_sets(probs, 3)
    monkeypatch.setattr(gp, "_CHUNK_ELEMENTS", 7)
    assert torch.equal(most_probable_sets(probs, 3), full)


# ----------------------------------------------------------------------------- grouping


def test_group_factors_round_trip_and_counts():
    gen = torch.Generator().manual_seed(4)
    probs = torch.softmax(torch.randn(16, 9, 25, generator=gen), dim=1)
    adj = sample_factor_graph(probs, 3, generator=gen)
    adj[0, :, 3] = False  # an empty factor is skipped
    groups = group_factors(adj, 3)
    assert sorted(groups) == [1, 2, 3]
    orders = factor_orders(adj)
    for d, (agents, valid, factor_index) in groups.items():
        f_d = int((orders == d).sum(1).max())
        assert agents.shape == (16, f_d, d) and valid.shape == factor_index.shape == (16, f_d)
        assert torch.equal(valid.sum(1), (orders == d).sum(1))
        # Valid rows first, ascending factor index; agents ascending and distinct.
        assert torch.equal(valid, valid.sort(dim=1, descending=True, stable=True).values)
        for b in range(16):
            idx = factor_index[b, valid[b]].tolist()
            assert idx == sorted(idx) and idx == (orders[b] == d).nonzero().flatten().tolist()
        assert (agents.diff(dim=-1) > 0).all()
        pad = ~valid
        assert (agents[pad] == torch.arange(d)).all() and (factor_index[pad] == 0).all()
        assert torch.equal(
            adj[torch.arange(16)[:, None, None], agents, factor_index[..., None]][valid],
            torch.ones(int(valid.sum()), d, dtype=torch.bool),
        )
    assert torch.equal(adjacency_from_groups(groups, 9, 25), adj)


def test_group_factors_edge_cases():
    adj = torch.zeros(2, 4, 3, dtype=torch.bool)
    adj[0, [0, 2], 1] = True
    groups = group_factors(adj, 2)
    assert groups[1][0].shape == (2, 0, 1)
    agents, valid, factor_index = groups[2]
    assert agents.tolist() == [[[0, 2]], [[0, 1]]] and valid.tolist() == [[True], [False]]
    assert factor_index.tolist() == [[1], [0]]
    assert torch.equal(adjacency_from_groups(groups, 4, 3), adj)
    adj[1, :3, 0] = True
    with pytest.raises(ValueError, match="max_order"):
        group_factors(adj, 2)


def test_factor_agents_members_first_ascending():
    adj = torch.tensor([[[False], [True], [False], [True]]])
    assert factor_agents(adj, 3).tolist() == [[[1, 3, 0]]]


# ----------------------------------------------------------------------------- network


def _policy_inputs(b=4, n=5, h=8, c=6, seed=0):
    gen = torch.Generator().manual_seed(seed)
    hidden = torch.randn(b, n, h, generator=gen).requires_grad_()
    cond = torch.randn(b, c, generator=gen)
    alive = torch.ones(b, n, dtype=torch.bool)
    alive[0, 1] = False
    alive[1, :] = False  # nobody alive: uniform, no NaN
    return hidden, cond, alive


def test_graph_policy_learned_outputs():
    torch.manual_seed(0)
    pol = GraphPolicy(5, 7, 8, 6)
    hidden, cond, alive = _policy_inputs()
    probs = pol(hidden, cond)
    assert probs.shape == (4, 5, 7)
    torch.testing.assert_close(probs, torch.full_like(probs, 0.2))  # near-uniform init
    with torch.no_grad():
        pol.action.weight.normal_()
        pol.action.bias.normal_()
    probs = pol(hidden, cond, alive)
    assert not torch.isnan(probs).any()
    torch.testing.assert_close(probs.sum(1), torch.ones(4, 7))
    assert (probs[0, 1] == 0).all() and (probs[0, [0, 2, 3, 4]] > 0).all()
    torch.testing.assert_close(probs[1], torch.full((5, 7), 0.2))
    assert not torch.allclose(probs[2], probs[3])  # depends on inputs once trained


def test_graph_policy_gradients_reach_hypernetwork_not_hidden():
    torch.manual_seed(1)
    pol = GraphPolicy(5, 7, 8, 6, hyper_hidden=16, embed_dim=4)
    with torch.no_grad():
        pol.action.weight.normal_()  # at the zero init only the output layer gets gradient
    hidden, cond, alive = _policy_inputs()
    probs = pol(hidden, cond, alive)
    adj = sample_factor_graph(probs, 3, generator=torch.Generator().manual_seed(0))
    logp = set_log_prob(probs, adj, 3)
    (logp[torch.isfinite(logp)].sum() + factor_entropy(probs, alive).sum()).backward()
    for name, param in pol.named_parameters():
        assert param.grad is not None and torch.isfinite(param.grad).all(), name
        if name.startswith("hyper"):
            assert param.grad.abs().sum() > 0, name
    assert hidden.grad is None


def test_graph_policy_tells_agents_apart_by_their_own_features():
    """Agents with the same hidden state are equally probable for every factor unless their
    own features (``agent_features``: HO-PP's positions) differ; then they are told apart."""
    torch.manual_seed(2)
    pol = GraphPolicy(4, 3, 8, 6, agent_features=5, init_gain=1.0)
    hidden = torch.randn(2, 1, 8).expand(2, 4, 8).contiguous()
    cond = torch.randn(2, 6)
    same = torch.zeros(2, 4, 5)
    same[..., 0] = 1
    probs = pol(hidden, cond, None, same)
    torch.testing.assert_close(probs, torch.full_like(probs, 0.25))
    apart = torch.eye(5)[:4].expand(2, 4, 5)  # each agent its own one-hot feature
    probs = pol(hidden, cond, None, apart)
    assert (probs.std(dim=1) > 1e-3).all()
    with pytest.raises(ValueError, match=r"agent_x must be \[2, 4, 5\], got None"):
        pol(hidden, cond)


def test_graph_policy_random_kind_and_unknown_kind():
    pol = GraphPolicy(5, 7, 8, 6, kind="random")
    assert list(pol.parameters()) == []
    hidden, cond, alive = _policy_inputs()
    probs = pol(hidden, cond, alive)
    torch.testing.assert_close(probs[0, [0, 2, 3, 4]], torch.full((4, 7), 0.25))
    assert (probs[0, 1] == 0).all()
    torch.testing.assert_close(probs[2], torch.full((5, 7), 0.2))
    torch.testing.assert_close(probs[1], torch.full((5, 7), 0.2))
    with pytest.raises(ValueError, match="learned, random"):
        GraphPolicy(5, 7, 8, 6, kind="attention")


@settings(max_examples=40, deadline=None)
@given(n=st.integers(1, 7), dmax=st.integers(1, 4), seed=st.integers(0, 10_000))
def test_top_agents_are_each_factors_dmax_most_probable_agents(n, dmax, seed):
    """Brute force: a factor's agents are exactly the min(Dmax, #positive) agents of
    highest probability (no positive agent outside is more probable than one inside);
    zero-probability agents never enter."""
    g = torch.Generator().manual_seed(seed)
    probs = torch.rand(3, n, 4, generator=g, dtype=torch.float64)
    probs[probs < 0.2] = 0.0
    probs[:, 0] += 1e-3  # every factor has a positive agent
    probs = probs / probs.sum(1, keepdim=True)
    adj = top_agents(probs, dmax, generator=g)
    for b in range(3):
        for j in range(4):
            p = probs[b, :, j]
            inside = adj[b, :, j]
            assert int(inside.sum()) == min(dmax, int((p > 0).sum()))
            assert (p[inside] > 0).all()
            out = p[~inside & (p > 0)]
            if out.numel() and inside.any():
                assert out.max() <= p[inside].min()


def test_top_agents_break_uniform_ties_at_random():
    """A uniform policy (algo.graph_policy=random) with eval.graph=topk gives Dmax distinct
    agents per factor, spread over the agents (not always {0, 1, 2})."""
    probs = torch.full((50, 9, 25), 1 / 9)
    adj = top_agents(probs, 3, generator=torch.Generator().manual_seed(0))
    assert (adj.sum(1) == 3).all()
    sets = {
        tuple(adj[b, :, j].nonzero().squeeze(-1).tolist()) for b in range(50) for j in range(25)
    }
    assert len(sets) > 70  # of C(9, 3) = 84
    share = adj.float().mean((0, 2))
    assert (share - 1 / 3).abs().max() < 0.05


def test_graph_init_gain_gives_near_uniform_state_dependent_probs():
    torch.manual_seed(0)
    hidden, cond, _ = _policy_inputs()
    exact = GraphPolicy(5, 7, 8, 6)(hidden, cond)
    torch.testing.assert_close(exact, torch.full_like(exact, 0.2))
    near = GraphPolicy(5, 7, 8, 6, init_gain=0.01)(hidden, cond)
    assert (near - 0.2).abs().max() < 0.01 and not torch.equal(near, exact)
    assert not torch.allclose(near[2], near[3], atol=0, rtol=0)


# ----------------------------------------------------------------------------- distinct draws


def brute_force_distinct_probs(p: list[float], dmax: int) -> dict:
    """P(set) of dmax successive draws without replacement, by walking every draw sequence."""
    out: dict[tuple[int, ...], float] = {}
    positive = [i for i, pi in enumerate(p) if pi > 0]
    k = min(dmax, len(positive))
    total = sum(p)
    for seq in itertools.permutations(positive, k):
        prob, left = 1.0, total
        for i in seq:
            prob *= p[i] / left
            left -= p[i]
        key = tuple(sorted(seq))
        out[key] = out.get(key, 0.0) + prob
    return out


@settings(max_examples=60, deadline=None)
@given(probs_and_order())
def test_distinct_set_log_prob_matches_brute_force(case):
    p, dmax = case
    n = len(p)
    sets = all_sets(n, dmax)
    logp = distinct_set_log_prob(column_probs(p, len(sets)), sets_to_adjacency(sets, n), dmax)
    want = brute_force_distinct_probs(p, dmax)
    got = np.exp(logp[0].numpy())
    for s, g in zip(sets, got):
        assert g == pytest.approx(want.get(s, 0.0), rel=1e-9, abs=1e-12), s
    assert got.sum() == pytest.approx(1.0, rel=1e-9)


@pytest.mark.parametrize("dmax, seed", [(2, 0), (3, 1), (4, 2)])
def test_distinct_draws_match_their_log_prob_and_are_not_the_multinomial(dmax, seed):
    n_samples = 60_000
    gen = torch.Generator().manual_seed(seed)
    probs = column_probs(PROBS_5, n_samples, torch.float32)
    adj = draw_factor_graph(probs, dmax, "distinct", generator=gen)
    assert (factor_orders(adj) == dmax).all()  # every factor has Dmax distinct agents
    sets, counts = full_set_counts(adj, 5, dmax)
    adj_sets = sets_to_adjacency(sets, 5)
    exact = draws_log_prob(column_probs(PROBS_5, len(sets)), adj_sets, dmax, "distinct")
    assert pooled_chisquare(counts, np.exp(exact[0].numpy()) * n_samples).pvalue > 1e-3
    # the with-replacement law restricted to Dmax-sets (renormalised) is rejected
    wrong = np.exp(set_log_prob(column_probs(PROBS_5, len(sets)), adj_sets, dmax)[0].numpy())
    assert pooled_chisquare(counts, wrong / wrong.sum() * n_samples).pvalue < 1e-6


def test_distinct_draws_skip_dead_agents_and_take_all_when_fewer_are_alive():
    probs = torch.tensor([0.5, 0.0, 0.3, 0.0, 0.2])[None, :, None].expand(2, 5, 300)
    a = sample_distinct_factor_graph(probs, 2, generator=torch.Generator().manual_seed(7))
    b = sample_distinct_factor_graph(probs, 2, generator=torch.Generator().manual_seed(7))
    assert torch.equal(a, b)
    assert not a[:, 1].any() and not a[:, 3].any() and (factor_orders(a) == 2).all()
    # 3 alive agents, Dmax 4: every factor takes all three, with probability 1
    everyone = sample_distinct_factor_graph(probs, 4)
    assert (everyone[:, [0, 2, 4]]).all() and (factor_orders(everyone) == 3).all()
    logp = distinct_set_log_prob(probs.double(), everyone, 4)
    torch.testing.assert_close(logp, torch.zeros_like(logp))


def test_distinct_set_log_prob_invalid_sets_and_finite_gradients():
    p = torch.tensor([0.5, 0.0, 0.3, 0.2], dtype=torch.float64, requires_grad=True)
    sets = [(0,), (0, 2), (0, 1, 2), (0, 2, 3), (0, 1, 2, 3)]
    adj = sets_to_adjacency(sets, 4)
    logp = distinct_set_log_prob(p[None, :, None].expand(1, 4, len(sets)), adj, 3)[0]
    # (0,), (0, 2): too few agents for Dmax 3 with 3 alive; (0, 1, 2): a dead agent;
    # 4 agents: above Dmax. Only (0, 2, 3) can be drawn, with probability 1.
    assert torch.isinf(logp[[0, 1, 2, 4]]).all() and logp[3].item() == pytest.approx(0.0)
    torch.where(torch.isinf(logp), 0.0, logp).sum().backward()
    assert torch.isfinite(p.grad).all()


def test_distinct_set_log_prob_is_stable_for_a_dominant_agent():
    """With one agent at 1 - 1e-9 the later draws' denominators (1 - p_1) are tiny: summing
    them from the other agents' mass keeps float32 exact where 1 - p_1 would round to 0."""
    rest = [1e-9 / 4] * 4
    p = [1 - 1e-9, *rest]
    sets = [(0, 1, 2), (1, 2, 3)]
    adj = sets_to_adjacency(sets, 5)
    got = distinct_set_log_prob(column_probs(p, 2, torch.float32), adj, 3)[0]
    want = brute_force_distinct_probs(p, 3)
    assert math.exp(got[0].item()) == pytest.approx(want[(0, 1, 2)], rel=1e-4)
    assert torch.isfinite(got).all()


@pytest.mark.parametrize("seed", range(6))
def test_distinct_share_counts_the_sets_no_earlier_factor_holds(seed):
    from ddfg.method.graph_policy import distinct_share

    rng = np.random.default_rng(seed)
    R, N, M = 5, 5, 6
    adj = rng.random((R, N, M)) < 0.4
    adj[:, :, 3] = adj[:, :, 1]  # a repeat in every graph
    adj[0, :, 5] = False  # an empty factor: not counted
    sets = [[frozenset(np.flatnonzero(adj[r, :, j])) for j in range(M)] for r in range(R)]
    nonempty = [(r, j) for r in range(R) for j in range(M) if sets[r][j]]
    first = [(r, j) for r, j in nonempty if sets[r][j] not in sets[r][:j]]
    got = distinct_share(torch.from_numpy(adj))
    assert got == pytest.approx(len(first) / len(nonempty))
    assert got < 1.0
    assert distinct_share(torch.zeros(2, N, M, dtype=torch.bool)) == 1.0
