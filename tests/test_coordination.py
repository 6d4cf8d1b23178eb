"""Coordination-graph building blocks (ddfg.method.coordination) against brute force: the forest
dynamic program, the maximum spanning tree, the greedy matching, CASEC's variances."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch

from ddfg.method.coordination import (
    edge_variance,
    edges_to_adjacency,
    forest_dp,
    greedy_matching,
    max_pair_payoff,
    max_spanning_tree,
    pair_index,
    payoff_variance,
    top_edges,
)


def random_avail(rng, N, A, p=0.7):
    avail = rng.random((N, A)) < p
    avail[np.arange(N), rng.integers(0, A, N)] = True
    return avail


def random_tree(rng, N) -> list[tuple[int, int]]:
    """A uniformly shuffled random recursive tree, each edge in a random orientation."""
    perm = rng.permutation(N)
    edges = []
    for k in range(1, N):
        a, b = int(perm[k]), int(perm[rng.integers(0, k)])
        edges.append((a, b) if rng.random() < 0.5 else (b, a))
    return [edges[i] for i in rng.permutation(len(edges))]


def brute_force(unary, edges, tables, valid, avail):
    """Max over all available joint actions of a pairwise graph (numpy) -> (value, all
    joint actions [J, N], their values [J])."""
    N, A = unary.shape
    joint = np.array(list(itertools.product(range(A), repeat=N)), dtype=np.int64)
    vals = unary[np.arange(N), joint].sum(-1).astype(np.float64)
    for (a, b), t, ok in zip(edges, tables, valid):
        if ok:
            vals = vals + t[joint[:, a], joint[:, b]]
    allowed = avail[np.arange(N), joint].all(-1)
    vals = np.where(allowed, vals, -np.inf)
    return vals.max(), joint, vals


def test_forest_dp_equals_brute_force_on_random_trees_and_forests():
    rng = np.random.default_rng(0)
    cases = 0
    for _ in range(70):
        N, A, B = int(rng.integers(1, 7)), int(rng.integers(2, 5)), 4
        E = max(0, N - 1) + int(rng.integers(0, 2))  # sometimes one padding row
        edges = np.zeros((B, E, 2), dtype=np.int64)
        valid = np.zeros((B, E), dtype=bool)
        for b in range(B):
            tree = random_tree(rng, N)
            keep = rng.random(len(tree)) < (1.0 if b % 2 == 0 else 0.6)  # odd b: a forest
            rows = list(zip(tree, keep)) + [((0, 1 % max(N, 2)), False)] * (E - len(tree))
            order = rng.permutation(E)
            for e, i in enumerate(order):
                (x, y), ok = rows[i]
                edges[b, e], valid[b, e] = (x, y), ok
        if N == 1:
            edges[:] = 0
            valid[:] = False
            edges = edges[:, :0]
            valid = valid[:, :0]
        unary = rng.normal(size=(B, N, A)).astype(np.float32)
        tables = rng.normal(size=(B, edges.shape[1], A, A)).astype(np.float32)
        avail = np.stack([random_avail(rng, N, A) for _ in range(B)])
        actions, value = forest_dp(
            torch.from_numpy(unary),
            torch.from_numpy(edges),
            torch.from_numpy(tables),
            torch.from_numpy(valid),
            torch.from_numpy(avail),
        )
        for b in range(B):
            best, joint, vals = brute_force(unary[b], edges[b], tables[b], valid[b], avail[b])
            u = actions[b].numpy()
            assert avail[b][np.arange(N), u].all()
            got = vals[(joint == u).all(-1)][0]  # the true value of the returned action
            assert got == pytest.approx(best, abs=1e-4)
            assert float(value[b]) == pytest.approx(best, abs=1e-4)
            cases += 1
    assert cases >= 200


def test_forest_dp_without_avail_and_in_float64():
    rng = np.random.default_rng(1)
    N, A = 5, 3
    edges = torch.tensor([random_tree(rng, N)])
    unary = torch.from_numpy(rng.normal(size=(1, N, A)))
    tables = torch.from_numpy(rng.normal(size=(1, N - 1, A, A)))
    actions, value = forest_dp(unary, edges, tables)
    best, _, _ = brute_force(
        unary[0].numpy(),
        edges[0].numpy(),
        tables[0].numpy(),
        [True] * (N - 1),
        np.ones((N, A), dtype=bool),
    )
    assert value.dtype == torch.float64 and float(value[0]) == pytest.approx(best, abs=1e-9)


def test_forest_dp_rejects_a_cycle():
    edges = torch.tensor([[[0, 1], [1, 2], [0, 2]]])
    with pytest.raises(ValueError, match="cycle"):
        forest_dp(torch.zeros(1, 3, 2), edges, torch.zeros(1, 3, 2, 2))
    with pytest.raises(ValueError, match="cycle"):  # the same edge twice
        forest_dp(torch.zeros(1, 3, 2), torch.tensor([[[0, 1], [1, 0]]]), torch.zeros(1, 2, 2, 2))


def _is_spanning_tree(edges, N) -> bool:
    """N-1 edges (i < j) without a cycle (union-find)."""
    parent = list(range(N))

    def find(x):
        while parent[x] != x:
            x = parent[x]
        return x

    for a, b in edges:
        if a >= b or find(a) == find(b):
            return False
        parent[find(a)] = find(b)
    return len(edges) == N - 1


def _spanning_trees(N):
    """Every spanning tree of the complete graph on N vertices, as edge lists."""
    for combo in itertools.combinations(itertools.combinations(range(N), 2), N - 1):
        if _is_spanning_tree(combo, N):
            yield combo


def test_max_spanning_tree_is_a_tree_of_maximum_weight():
    rng = np.random.default_rng(2)
    trees = {N: list(_spanning_trees(N)) for N in range(2, 7)}
    assert len(trees[5]) == 5**3 and len(trees[6]) == 6**4  # Cayley
    for _ in range(40):
        N, B = int(rng.integers(2, 7)), 3
        w = rng.normal(size=(B, N, N))
        w = w + w.transpose(0, 2, 1)
        w[rng.random((B, N, N)) < 0.1] = -np.inf  # pairs with no available action pair
        w = np.minimum(w, w.transpose(0, 2, 1))
        edges = max_spanning_tree(torch.from_numpy(w)).numpy()
        assert edges.shape == (B, N - 1, 2)
        for b in range(B):
            got = [tuple(e) for e in edges[b]]
            assert _is_spanning_tree(got, N)
            W = np.where(np.isinf(w[b]), -1e6, w[b])  # -inf edges are just the worst ones
            best = max(sum(W[a, c] for a, c in t) for t in trees[N])
            assert sum(W[a, c] for a, c in got) == pytest.approx(best)


def test_greedy_matching_takes_the_heaviest_free_pair_each_time():
    rng = np.random.default_rng(3)
    for N in range(1, 8):
        w = rng.normal(size=(4, N, N))
        w = w + w.transpose(0, 2, 1)
        edges = greedy_matching(torch.from_numpy(w)).numpy()
        assert edges.shape == (4, N // 2, 2)
        for b in range(4):
            free, want = set(range(N)), []
            for _ in range(N // 2):
                i, j = max(
                    ((i, j) for i in free for j in free if i < j), key=lambda p: w[b, p[0], p[1]]
                )
                want.append((i, j))
                free -= {i, j}
            assert [tuple(e) for e in edges[b]] == want


def test_max_pair_payoff_uses_available_action_pairs_only():
    rng = np.random.default_rng(4)
    N, A = 4, 3
    tables = rng.normal(size=(2, 6, A, A))
    avail = np.stack([random_avail(rng, N, A, 0.5) for _ in range(2)])
    w = max_pair_payoff(torch.from_numpy(tables), torch.from_numpy(avail)).numpy()
    for b in range(2):
        for p, (i, j) in enumerate(pair_index(N).tolist()):
            want = tables[b, p][np.ix_(avail[b, i], avail[b, j])].max()
            assert w[b, i, j] == pytest.approx(want) and w[b, j, i] == pytest.approx(want)
        assert np.isinf(np.diag(w[b])).all()


def test_payoff_variance_and_top_edges_against_numpy():
    rng = np.random.default_rng(5)
    N, A, B = 5, 4, 3
    P = N * (N - 1) // 2
    tables = rng.normal(size=(B, P, A, A))
    avail = np.stack([random_avail(rng, N, A, 0.6) for _ in range(B)])
    pairs = pair_index(N).numpy()
    zeta = edge_variance(torch.from_numpy(tables), torch.from_numpy(avail)).numpy()
    var_b, var_a = payoff_variance(
        torch.from_numpy(tables),
        torch.from_numpy(avail[:, pairs[:, 0]]),
        torch.from_numpy(avail[:, pairs[:, 1]]),
    )
    for b in range(B):
        for p, (i, j) in enumerate(pairs):
            t = tables[b, p][np.ix_(avail[b, i], avail[b, j])]
            want_b = t.var(axis=1)  # Var over u_j for each available u_i
            want_a = t.var(axis=0)
            np.testing.assert_allclose(var_b[b, p].numpy()[avail[b, i]], want_b, atol=1e-12)
            np.testing.assert_allclose(var_a[b, p].numpy()[avail[b, j]], want_a, atol=1e-12)
            assert zeta[b, p] == pytest.approx(max(want_b.max(), want_a.max()))
    for k in (1, 3, P):
        adj = top_edges(torch.from_numpy(zeta), N, k).numpy()
        assert adj.shape == (B, N, k) and (adj.sum(1) == 2).all()
        for b in range(B):
            chosen = {tuple(np.flatnonzero(adj[b, :, c])) for c in range(k)}
            want = {tuple(pairs[p]) for p in np.argsort(-zeta[b])[:k]}
            assert chosen == want


def test_edges_to_adjacency_marks_two_agents_per_valid_column():
    edges = torch.tensor([[[0, 2], [1, 3], [0, 1]]])
    adj = edges_to_adjacency(edges, 4, torch.tensor([[True, True, False]]))
    assert adj.shape == (1, 4, 3)
    assert adj[0, :, 0].tolist() == [True, False, True, False]
    assert adj[0, :, 1].tolist() == [False, True, False, True]
    assert not adj[0, :, 2].any()
