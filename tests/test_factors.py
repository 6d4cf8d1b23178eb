"""Factor values (ddfg.method.factors) and the CP heads they are built from (ddfg.method.networks).

The differentiable Q_tot (``Factors.value_at``), the per-factor split (``per_factor_at``), the
dense max-plus graph (``Factors.graph``) and a brute-force formula written from the paper's
definitions (per-order mean of CP factors, identity factors counted as order 1) must agree.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch

from ddfg.method.factors import build_factors, factor_v, merge_duplicates
from ddfg.method.maxplus import FactorGraph, evaluate, max_plus
from ddfg.method.networks import FactorHeads, ValueHeads, signed_root

DT = torch.float64


# ----------------------------------------------------------------------------- helpers


def random_case(seed: int):
    """A random problem: sizes, heads, hidden states, adjacency with empty columns."""
    rng = np.random.default_rng(seed)
    N = int(rng.integers(2, 7))
    A = int(rng.integers(2, 5))
    dmax = int(rng.integers(1, 4))
    M = int(rng.integers(0, 7))
    K = int(rng.integers(1, 3))
    H, G = 5, 3
    adj = np.zeros((G, N, M), dtype=bool)
    for g in range(G):
        for j in range(M):
            k = int(rng.integers(0, min(dmax, N) + 1))  # 0: an empty column
            adj[g, rng.choice(N, size=k, replace=False), j] = True
    torch.manual_seed(seed)
    heads = FactorHeads(H, A, dmax, rank=K, out_gain=1.0).to(DT)
    with torch.no_grad():
        for lin in heads.heads:
            lin.bias.normal_(0.0, 0.3)
    h = torch.randn(G, N, H, dtype=DT)
    actions = torch.from_numpy(rng.integers(0, A, size=(G, N))).long()
    return heads, h, torch.from_numpy(adj), dmax, actions


def brute_cp(heads: FactorHeads, hg: torch.Tensor, agents: tuple[int, ...]) -> torch.Tensor:
    """CP vectors [d, K, A] of one factor: Linear on the ascending-order concatenation of its
    agents' hidden states, then sign(x) |x|^(1/d) (written out, not via ``heads.cp``)."""
    d = len(agents)
    x = torch.cat([hg[a] for a in agents])
    out = heads.heads[d - 1](x).reshape(d, heads.rank, heads.n_actions)
    if d == 1:
        return out
    return torch.sign(out) * (out.abs() + 1e-6) ** (1.0 / d)


def brute_factor(heads, hg, agents, ug) -> float:
    """Q_f(u) = sum_r prod_k f[k, r, u_{agent k}] by loops."""
    f = brute_cp(heads, hg, agents)
    total = 0.0
    for r in range(heads.rank):
        p = 1.0
        for k, a in enumerate(agents):
            p *= float(f[k, r, int(ug[a])])
        total += p
    return total


def columns(adj_g: torch.Tensor) -> list[tuple[int, ...]]:
    """Agent set (ascending) of every column of one graph's adjacency [N, M]."""
    return [
        tuple(int(i) for i in torch.nonzero(adj_g[:, j]).flatten()) for j in range(adj_g.shape[1])
    ]


def brute_value(heads, h, adj, actions, scaling: str) -> list[float]:
    """Q_tot per graph: sum over orders of the mean (or sum) of that order's factor values;
    the N identity factors count as order-1 factors."""
    out = []
    for g in range(h.shape[0]):
        N = h.shape[1]
        by_order: dict[int, list[float]] = {1: []}
        for i in range(N):
            by_order[1].append(brute_factor(heads, h[g], (i,), actions[g]))
        for agents in columns(adj[g]):
            if agents:
                by_order.setdefault(len(agents), []).append(
                    brute_factor(heads, h[g], agents, actions[g])
                )
        if scaling == "mean":
            out.append(sum(sum(v) / len(v) for v in by_order.values()))
        else:
            out.append(sum(sum(v) for v in by_order.values()))
    return out


def identity_part(f, actions: torch.Tensor) -> torch.Tensor:
    return FactorHeads.at(f.unary_cp, actions.unsqueeze(-1)).sum(-1) * f.scale[1]


def all_joint(N: int, A: int) -> torch.Tensor:
    return torch.tensor(list(itertools.product(range(A), repeat=N)), dtype=torch.long)


# ----------------------------------------------------------------------------- CP heads


@pytest.mark.parametrize("k", [1, 2, 3])
@pytest.mark.parametrize("K", [1, 3])
def test_dense_equals_cp_sum_by_loops(k, K):
    A = 3
    g = torch.Generator().manual_seed(10 * k + K)
    cp = torch.randn(2, 4, k, K, A, generator=g, dtype=DT)
    dense = FactorHeads.dense(cp)
    assert dense.shape == (2, 4) + (A,) * k
    for b, f in itertools.product(range(2), range(4)):
        for u in itertools.product(range(A), repeat=k):
            want = sum(np.prod([float(cp[b, f, d, r, u[d]]) for d in range(k)]) for r in range(K))
            assert float(dense[(b, f) + u]) == pytest.approx(want, abs=1e-12)


@pytest.mark.parametrize("k", [1, 2, 3])
def test_at_equals_indexing_the_dense_table(k):
    A, K = 4, 2
    g = torch.Generator().manual_seed(k)
    cp = torch.randn(3, 5, k, K, A, generator=g, dtype=DT)
    actions = torch.randint(0, A, (3, 5, k), generator=g)
    dense = FactorHeads.dense(cp)
    got = FactorHeads.at(cp, actions)
    for b, f in itertools.product(range(3), range(5)):
        idx = (b, f) + tuple(int(a) for a in actions[b, f])
        assert float(got[b, f]) == pytest.approx(float(dense[idx]), abs=1e-12)


def test_at_is_differentiable():
    cp = torch.randn(2, 3, 2, 1, 4, dtype=DT, requires_grad=True)
    FactorHeads.at(cp, torch.zeros(2, 3, 2, dtype=torch.long)).sum().backward()
    assert cp.grad is not None and cp.grad[..., 0].abs().sum() > 0
    assert (cp.grad[..., 1:] == 0).all()  # only the picked actions get a gradient


@pytest.mark.parametrize("k", [1, 2, 3, 4])
def test_signed_root_keeps_sign_and_kth_power_magnitude(k):
    x = torch.cat([torch.linspace(-5, 5, 41, dtype=DT), torch.tensor([1e-3, -1e-3], dtype=DT)])
    y = signed_root(x, k)
    assert torch.equal(torch.sign(y), torch.sign(x))
    # |y|^k = |x| (+ the 1e-6 epsilon), and y^k has the sign of x for odd k
    assert torch.allclose(y.abs() ** k, x.abs(), atol=2e-6, rtol=1e-9)
    if k % 2 == 1:
        assert torch.allclose(y**k, x, atol=2e-6, rtol=1e-9)
    if k == 1:
        assert torch.equal(y, x)


@pytest.mark.parametrize("k", [2, 3])
def test_signed_root_gradient_finite_at_zero(k):
    x = torch.zeros(5, dtype=DT, requires_grad=True)
    signed_root(x, k).sum().backward()
    assert torch.isfinite(x.grad).all()


# ----------------------------------------------------------------------------- build_factors

SEEDS = list(range(24))


@pytest.mark.parametrize("scaling", ["mean", "sum"])
@pytest.mark.parametrize("seed", SEEDS)
def test_value_at_equals_maxplus_evaluate_of_graph(seed, scaling):
    heads, h, adj, dmax, actions = random_case(seed)
    f = build_factors(heads, h, adj, max_order=dmax, scaling=scaling)
    graph = f.graph()
    got = f.value_at(actions)
    want = evaluate(graph, actions)
    assert torch.allclose(got, want, atol=1e-10, rtol=1e-9)
    # and for several more joint actions on the same graphs
    rng = np.random.default_rng(seed + 1000)
    for _ in range(5):
        u = torch.from_numpy(rng.integers(0, heads.n_actions, size=actions.shape)).long()
        assert torch.allclose(f.value_at(u), evaluate(graph, u), atol=1e-10, rtol=1e-9)


@pytest.mark.parametrize("scaling", ["mean", "sum"])
@pytest.mark.parametrize("seed", SEEDS)
def test_value_at_equals_bruteforce_formula(seed, scaling):
    heads, h, adj, dmax, actions = random_case(seed)
    f = build_factors(heads, h, adj, max_order=dmax, scaling=scaling)
    with torch.no_grad():
        want = brute_value(heads, h, adj, actions, scaling)
    got = f.value_at(actions)
    assert got.tolist() == pytest.approx(want, abs=1e-9, rel=1e-9)


@pytest.mark.parametrize("scaling", ["mean", "sum"])
@pytest.mark.parametrize("seed", SEEDS[:12])
def test_per_factor_at_splits_value(seed, scaling):
    heads, h, adj, dmax, actions = random_case(seed)
    f = build_factors(heads, h, adj, max_order=dmax, scaling=scaling)
    per = f.per_factor_at(actions)
    G, N, M = adj.shape
    assert per.shape == (G, M)
    total = per.sum(-1) + identity_part(f, actions)
    assert torch.allclose(total, f.value_at(actions), atol=1e-10)
    # each column: its own factor value times its order's scale; empty columns are 0
    with torch.no_grad():
        for g in range(G):
            orders = adj[g].sum(0)
            for j, agents in enumerate(columns(adj[g])):
                if not agents:
                    assert float(per[g, j]) == 0.0
                    continue
                d = len(agents)
                count = int((orders == d).sum()) + (N if d == 1 else 0)
                w = 1.0 / count if scaling == "mean" else 1.0
                want = w * brute_factor(heads, h[g], agents, actions[g])
                assert float(per[g, j]) == pytest.approx(want, abs=1e-10)


def test_value_at_gradient_reaches_heads_and_hidden():
    heads, h, adj, dmax, actions = random_case(3)
    h = h.clone().requires_grad_(True)
    f = build_factors(heads, h, adj, max_order=dmax)
    f.value_at(actions).sum().backward()
    assert h.grad is not None and h.grad.abs().sum() > 0
    assert all(p.grad is not None for p in heads.heads[0].parameters())
    tables = [f.graph().unary, *f.graph().tables.values()]
    assert not any(t.requires_grad for t in tables)  # the max-plus graph is detached


def test_no_sampled_factors_is_the_mean_of_utilities():
    """M = 0: Q_tot is the mean (or sum) of the N agent utilities."""
    torch.manual_seed(0)
    heads = FactorHeads(4, 3, 2, out_gain=1.0).to(DT)
    h = torch.randn(2, 5, 4, dtype=DT)
    adj = torch.zeros(2, 5, 0, dtype=torch.bool)
    u = torch.tensor([[0, 1, 2, 0, 1], [2, 2, 2, 1, 0]])
    util = FactorHeads.at(heads.cp(h, 1), u.unsqueeze(-1))  # [2, 5]
    mean = build_factors(heads, h, adj, max_order=2, scaling="mean")
    total = build_factors(heads, h, adj, max_order=2, scaling="sum")
    assert torch.allclose(mean.value_at(u), util.mean(-1))
    assert torch.allclose(total.value_at(u), util.sum(-1))
    assert mean.per_factor_at(u).shape == (2, 0)
    assert torch.allclose(evaluate(mean.graph(), u), util.mean(-1))


# ----------------------------------------------------------------------------- merge_duplicates


@pytest.mark.parametrize("seed", range(10))
def test_merge_duplicates_keeps_joint_value(seed):
    rng = np.random.default_rng(seed)
    N, A, G, F = 5, 3, 4, 7
    d = int(rng.integers(2, 4))
    sets = [tuple(sorted(rng.choice(N, size=d, replace=False))) for _ in range(3)]
    agents = torch.tensor([[sets[int(rng.integers(0, 3))] for _ in range(F)] for _ in range(G)])
    valid = torch.from_numpy(rng.random((G, F)) < 0.8)
    tables = torch.randn(G, F, *([A] * d), dtype=DT, generator=torch.Generator().manual_seed(seed))
    tables = tables * valid.view(G, F, *([1] * d))  # padding rows hold zero tables
    unary = torch.randn(G, N, A, dtype=DT)
    merged = merge_duplicates(agents, valid, tables)
    before = FactorGraph(unary, {d: agents}, {d: tables})
    after = FactorGraph(unary, {d: agents}, {d: merged})
    for u in all_joint(N, A)[::7]:
        uu = u.expand(G, N).contiguous()
        assert torch.allclose(evaluate(before, uu), evaluate(after, uu), atol=1e-12)
    # the first factor of each set holds the sum, later copies are emptied (constant)
    for g in range(G):
        seen: dict[tuple, int] = {}
        for f in range(F):
            if not valid[g, f]:
                continue
            key = tuple(agents[g, f].tolist())
            if key in seen:
                assert (merged[g, f] == 0).all()
            else:
                seen[key] = f
                same = [k for k in range(F) if valid[g, k] and tuple(agents[g, k].tolist()) == key]
                assert torch.allclose(merged[g, f], tables[g, same].sum(0))


def test_merge_duplicates_never_merges_padding_rows():
    # row 1 is padding with the same agents as the valid row 0: it must stay where it is
    agents = torch.tensor([[[0, 1], [0, 1], [1, 2]]])
    valid = torch.tensor([[True, False, True]])
    tables = torch.arange(3 * 4, dtype=DT).reshape(1, 3, 2, 2) + 1.0
    merged = merge_duplicates(agents, valid, tables)
    assert torch.equal(merged, tables)


def test_graph_merges_repeated_agent_sets():
    """Factors.graph() hands max-plus one table per distinct agent set."""
    torch.manual_seed(1)
    N, A = 4, 3
    heads = FactorHeads(6, A, 2, out_gain=1.0).to(DT)
    h = torch.randn(1, N, 6, dtype=DT)
    adj = torch.zeros(1, N, 4, dtype=torch.bool)
    adj[0, [0, 2], 0] = adj[0, [0, 2], 1] = adj[0, [0, 2], 3] = True
    adj[0, [1, 3], 2] = True
    f = build_factors(heads, h, adj, max_order=2)
    t = f.graph().tables[2][0]  # 4 order-2 factors in column order: sets {0,2},{0,2},{1,3},{0,2}
    nonconst = [bool((t[k] != t[k].flatten()[0]).any()) for k in range(4)]
    assert nonconst == [True, False, True, False]


# ----------------------------------------------------------------------------- factor_v


@pytest.mark.parametrize("scaling", ["mean", "sum"])
@pytest.mark.parametrize("seed", range(8))
def test_factor_v_consistency(seed, scaling):
    heads, h, adj, dmax, _ = random_case(seed)
    torch.manual_seed(seed)
    vheads = ValueHeads(h.shape[-1], dmax).to(DT)
    f = build_factors(heads, h, adj, max_order=dmax, scaling=scaling)
    v_tot, v_j = factor_v(vheads, h, f.groups, f.n_factors, f.scale)
    G, N, M = adj.shape
    assert v_tot.shape == (G,) and v_j.shape == (G, M)
    ident = vheads(h, 1).sum(-1) * f.scale[1]
    assert torch.allclose(v_tot, ident + v_j.sum(-1), atol=1e-10)
    with torch.no_grad():
        for g in range(G):
            orders = adj[g].sum(0)
            for j, agents in enumerate(columns(adj[g])):
                if not agents:
                    assert float(v_j[g, j]) == 0.0
                    continue
                d = len(agents)
                count = int((orders == d).sum()) + (N if d == 1 else 0)
                w = 1.0 / count if scaling == "mean" else 1.0
                x = torch.cat([h[g, a] for a in agents])
                want = w * float(vheads.heads[d - 1](x))
                assert float(v_j[g, j]) == pytest.approx(want, abs=1e-10)


# ----------------------------------------------------------------------------- max-plus exactness


def brute_argmax(f, N: int, A: int, avail: torch.Tensor | None = None):
    joint = all_joint(N, A)
    G = f.unary_cp.shape[0]
    with torch.no_grad():
        vals = torch.stack([f.value_at(u.expand(G, N).contiguous()) for u in joint])  # [J, G]
    if avail is not None:
        ok = torch.stack([avail[:, torch.arange(N), u].all(-1) for u in joint])
        vals = torch.where(ok, vals, -torch.inf)
    best = vals.max(0)
    return joint[best.indices], best.values


@pytest.mark.parametrize("backend", ["torch", "numba"])
@pytest.mark.parametrize("seed", range(8))
def test_max_plus_exact_single_full_order_factor(seed, backend):
    """One factor over all N agents plus identity (and sampled order-1) factors is a tree."""
    rng = np.random.default_rng(seed)
    N, A = int(rng.integers(2, 5)), int(rng.integers(2, 4))
    G, M = 3, 3
    adj = torch.zeros(G, N, M, dtype=torch.bool)
    adj[:, :, 0] = True
    for g in range(G):  # the other columns: order 1 or empty
        for j in (1, 2):
            if rng.random() < 0.7:
                adj[g, int(rng.integers(0, N)), j] = True
    torch.manual_seed(seed)
    heads = FactorHeads(5, A, N, rank=2, out_gain=1.0).to(DT)
    h = torch.randn(G, N, 5, dtype=DT)
    avail = torch.from_numpy(rng.random((G, N, A)) < 0.75)
    avail[:, :, 0] |= ~avail.any(-1)
    for scaling in ("mean", "sum"):
        f = build_factors(heads, h, adj, max_order=N, scaling=scaling)
        actions, value = max_plus(f.graph(avail), backend=backend)
        want_u, want_v = brute_argmax(f, N, A, avail)
        assert torch.equal(actions, want_u)
        assert torch.allclose(value, want_v, atol=1e-9)


@pytest.mark.parametrize("backend", ["torch", "numba"])
@pytest.mark.parametrize("seed", range(8))
def test_max_plus_exact_duplicated_copies_of_one_factor(seed, backend):
    """Repeated copies of one agent set form a loop; merging them must make max-plus exact."""
    rng = np.random.default_rng(100 + seed)
    N, A, d = 4, 3, int(rng.integers(2, 4))
    G, M = 4, 5
    adj = torch.zeros(G, N, M, dtype=torch.bool)
    for g in range(G):
        agents = rng.choice(N, size=d, replace=False)
        for j in range(M):
            r = rng.random()
            if r < 0.6:
                adj[g, agents, j] = True
            elif r < 0.8:
                adj[g, int(rng.integers(0, N)), j] = True
        adj[g, :, :2] = False
        adj[g, agents, :2] = True  # at least two copies
    torch.manual_seed(seed)
    heads = FactorHeads(5, A, 3, rank=1, out_gain=1.0).to(DT)
    h = torch.randn(G, N, 5, dtype=DT)
    f = build_factors(heads, h, adj, max_order=3)
    actions, value = max_plus(f.graph(), backend=backend)
    want_u, want_v = brute_argmax(f, N, A)
    assert torch.equal(actions, want_u)
    assert torch.allclose(value, want_v, atol=1e-9)
    assert torch.allclose(value, f.value_at(actions), atol=1e-9)


@pytest.mark.parametrize("rank", [1, 3])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_graph_tables_from_the_numba_pass_equal_dense_then_merge(rank, dtype):
    """Factors.graph builds order-2/3 tables and merges repeated sets in one numba pass:
    the same tables as FactorHeads.dense + merge_duplicates (torch), padding included."""
    from ddfg.method.factors import first_of_set, group

    torch.manual_seed(rank)
    G, N, A, M = 6, 5, 3, 9
    heads = FactorHeads(4, A, 3, rank).to(dtype)
    h = torch.randn(G, N, 4, dtype=dtype)
    adj = torch.zeros(G, N, M, dtype=torch.bool)
    for g in range(G):
        for j in range(M):  # few distinct sets: many repeats; some order 1
            size = 1 + (g + j) % 3
            adj[g, torch.randperm(3)[:size], j] = True
    f = build_factors(heads, h, adj, max_order=3)
    fg = f.graph()
    for d, grp in group(adj, 3).items():
        if d == 1:
            continue
        w = grp.valid.to(dtype) * f.scale[d].unsqueeze(-1)
        cp = f.cps[d].detach().clone()
        cp[:, :, 0] *= w.view(*w.shape, 1, 1)
        ref = merge_duplicates(grp.agents, grp.valid, FactorHeads.dense(cp))
        assert (first_of_set(grp.agents, grp.valid) != torch.arange(grp.valid.shape[1])).any()
        torch.testing.assert_close(fg.tables[d], ref, rtol=1e-5, atol=1e-6)


# ------------------------------------------- leave-one-out contributions (graph_advantage)


@pytest.mark.parametrize("seed", SEEDS[:8])
def test_leave_one_out_is_q_tot_without_one_factors_payoff(seed):
    heads, h, adj, dmax, actions = random_case(seed)
    f = build_factors(heads, h, adj, max_order=dmax, scaling="mean")
    G, N, M = adj.shape
    loo = f.leave_one_out()
    with torch.no_grad():
        got = loo.value_at(actions.repeat_interleave(M, 0)).reshape(G, M)
        want = f.value_at(actions).unsqueeze(-1) - f.per_factor_at(actions)
    torch.testing.assert_close(got, want)


@pytest.mark.parametrize("seed", SEEDS[:8])
def test_marginal_contributions_against_brute_force(seed):
    from ddfg.algos.ddfg import marginal_contributions

    heads, h, adj, dmax, _ = random_case(seed)
    f = build_factors(heads, h, adj, max_order=dmax, scaling="mean")
    G, N, M = adj.shape
    A = heads.n_actions
    avail = torch.rand(G, N, A, generator=torch.Generator().manual_seed(seed)) < 0.7
    avail[..., 0] = True
    got = marginal_contributions(f, lambda fr, av: brute_argmax(fr, N, A, av)[0], avail)
    assert got.shape == (G, M)
    joint = torch.tensor(list(itertools.product(range(A), repeat=N)), dtype=torch.long)
    with torch.no_grad():
        for g in range(G):
            ok = avail[g].gather(1, joint.T).all(0)
            rows = f.rows(torch.full((len(joint),), g, dtype=torch.long))
            q = rows.value_at(joint).masked_fill(~ok, -torch.inf)
            per = rows.per_factor_at(joint)
            for j in range(M):
                without = (q - per[:, j]).argmax()  # the choice of the graph without j
                want = float(q.max() - q[without])
                assert float(got[g, j]) == pytest.approx(want, abs=1e-9)
                assert float(got[g, j]) >= -1e-9  # an exact greedy never loses by a factor
                if not adj[g, :, j].any():  # an empty column changes nothing
                    assert float(got[g, j]) == pytest.approx(0.0, abs=1e-9)
