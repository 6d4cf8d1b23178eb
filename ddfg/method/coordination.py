"""Pairwise coordination graphs: choosing sparse graphs and solving them exactly.

Pure, batched functions for the coordination-graph baselines (SOP-CG, CASEC):

- ``pair_index``: all N(N-1)/2 agent pairs, the order pair tables ``[B, P, A, A]`` use;
- ``max_pair_payoff``: the best available payoff of each pair (SOP-CG's edge weight);
- ``max_spanning_tree`` (Prim, greedy), ``greedy_matching``: SOP-CG's graph classes;
- ``payoff_variance``, ``edge_variance``, ``top_edges``: CASEC's edge criterion, top-k graph;
- ``edges_to_adjacency``: edges as the ``Bool[B, N, M]`` adjacency the service stores;
- ``forest_dp``: the exact argmax joint action of a pairwise graph without cycles.

Shapes: B graphs, N agents, A actions, P = N(N-1)/2 pairs, E edges. A pair table
``tables[b, e, u, v]`` is indexed by the actions of ``edges[b, e, 0]`` then ``edges[b, e, 1]``.
"""

from __future__ import annotations

import itertools

import torch
from torch import Tensor

__all__ = [
    "edge_variance",
    "edges_to_adjacency",
    "forest_dp",
    "greedy_matching",
    "max_pair_payoff",
    "max_spanning_tree",
    "pair_index",
    "payoff_variance",
    "top_edges",
]


def pair_index(n_agents: int) -> Tensor:
    """Long[P, 2]: the pairs (i, j), i < j, in lexicographic order."""
    pairs = list(itertools.combinations(range(n_agents), 2))
    return torch.tensor(pairs, dtype=torch.long).reshape(len(pairs), 2)


def max_pair_payoff(tables: Tensor, avail: Tensor) -> Tensor:
    """The largest payoff over available action pairs: tables ``[B, P, A, A]`` of the
    ``pair_index`` pairs, avail ``Bool[B, N, A]`` -> weights ``[B, N, N]`` (symmetric, the
    diagonal -inf: no self edges)."""
    B, P, A, _ = tables.shape
    N = avail.shape[1]
    pairs = pair_index(N)
    ok = avail[:, pairs[:, 0], :, None] & avail[:, pairs[:, 1], None, :]  # [B, P, A, A]
    best = tables.masked_fill(~ok, float("-inf")).flatten(-2).amax(-1)  # [B, P]
    w = tables.new_full((B, N, N), float("-inf"))
    w[:, pairs[:, 0], pairs[:, 1]] = best
    w[:, pairs[:, 1], pairs[:, 0]] = best
    return w


def max_spanning_tree(weights: Tensor) -> Tensor:
    """A maximum-weight spanning tree of the complete graph (Prim's greedy algorithm).

    weights ``[B, N, N]`` symmetric (the diagonal is ignored; -inf allowed) -> edges
    ``Long[B, N-1, 2]`` with ``edges[b, e, 0] < edges[b, e, 1]``: edge e joins the (e+1)-th
    vertex added to the tree grown from vertex 0 to its heaviest link into the tree. Exact:
    each step takes the heaviest edge leaving the tree (cut property). Ties go to the
    lowest vertex index.
    """
    B, N, _ = weights.shape
    if N < 2:
        return torch.zeros(B, 0, 2, dtype=torch.long)
    w = _finite(weights.detach())
    rows = torch.arange(B)
    in_tree = torch.zeros(B, N, dtype=torch.bool)
    in_tree[:, 0] = True
    best = w[:, 0].clone()  # heaviest edge from the tree to each outside vertex
    link = torch.zeros(B, N, dtype=torch.long)  # its end in the tree
    edges = torch.empty(B, N - 1, 2, dtype=torch.long)
    for e in range(N - 1):
        v = best.masked_fill(in_tree, float("-inf")).argmax(-1)  # [B]
        u = link[rows, v]
        edges[:, e, 0], edges[:, e, 1] = torch.minimum(u, v), torch.maximum(u, v)
        in_tree[rows, v] = True
        w_v = w[rows, v]  # [B, N]
        closer = w_v > best
        best = torch.where(closer, w_v, best)
        link = torch.where(closer, v.unsqueeze(-1).expand(-1, N), link)
    return edges


def greedy_matching(weights: Tensor) -> Tensor:
    """A maximal matching of N//2 edges, heaviest edge first (greedy; a 1/2-approximation
    of the maximum-weight matching, which SOP-CG's matching class permits).

    weights ``[B, N, N]`` symmetric (the diagonal ignored; -inf allowed) -> edges
    ``Long[B, N//2, 2]``, ``edges[b, e, 0] < edges[b, e, 1]``, in the order picked.
    """
    B, N, _ = weights.shape
    K = N // 2
    w = _finite(weights.detach())
    rows = torch.arange(B)
    free = torch.ones(B, N, dtype=torch.bool)
    off = ~torch.eye(N, dtype=torch.bool)
    edges = torch.empty(B, K, 2, dtype=torch.long)
    for e in range(K):
        ok = free[:, :, None] & free[:, None, :] & off
        flat = w.masked_fill(~ok, float("-inf")).reshape(B, N * N).argmax(-1)
        i, j = flat // N, flat % N
        edges[:, e, 0], edges[:, e, 1] = torch.minimum(i, j), torch.maximum(i, j)
        free[rows, i] = False
        free[rows, j] = False
    return edges


def _finite(w: Tensor) -> Tensor:
    """-inf (an edge with no available action pair) -> the lowest finite weight, so that
    masking with -inf still tells 'not allowed' from 'allowed but worthless'."""
    return w.nan_to_num(neginf=torch.finfo(w.dtype).min)


def edges_to_adjacency(edges: Tensor, n_agents: int, valid: Tensor | None = None) -> Tensor:
    """edges ``Long[B, E, 2]`` (valid ``Bool[B, E]``) -> adjacency ``Bool[B, N, E]``:
    column e marks the two agents of edge e (no agent where the edge is not valid)."""
    B, E, _ = edges.shape
    adj = torch.zeros(B, n_agents, E, dtype=torch.bool)
    cols = torch.arange(E).expand(B, E)
    rows = torch.arange(B).unsqueeze(-1).expand(B, E)
    ok = torch.ones(B, E, dtype=torch.bool) if valid is None else valid
    adj[rows[ok], edges[..., 0][ok], cols[ok]] = True
    adj[rows[ok], edges[..., 1][ok], cols[ok]] = True
    return adj


def payoff_variance(tables: Tensor, avail_a: Tensor, avail_b: Tensor) -> tuple[Tensor, Tensor]:
    """Conditional variances of pair tables over the available actions (CASEC's q_var).

    tables ``[B, P, A, A]`` over (agent a, agent b); avail_a / avail_b ``Bool[B, P, A]``.
    Returns ``var_b [B, P, A]``: for each action u_a, Var over available u_b of
    ``tables[u_a, u_b]``; and ``var_a [B, P, A]``: for each u_b, Var over available u_a.
    Population variances; 0 for unavailable conditioning actions. Differentiable.
    """
    pair = avail_a.unsqueeze(-1) & avail_b.unsqueeze(-2)  # [B, P, A, A]
    return _masked_var(tables, pair, -1), _masked_var(
        tables.transpose(-1, -2), pair.transpose(-1, -2), -1
    )


def _masked_var(x: Tensor, mask: Tensor, dim: int) -> Tensor:
    m = mask.to(x.dtype)
    n = m.sum(dim, keepdim=True).clamp(min=1.0)
    mean = (x * m).sum(dim, keepdim=True) / n
    return ((x - mean).pow(2) * m).sum(dim) / n.squeeze(dim)


def edge_variance(tables: Tensor, avail: Tensor) -> Tensor:
    """CASEC's edge score zeta_ij = max_{u_i} Var_{u_j} q_ij(u_i, u_j), for the undirected
    edge the larger of its two directions: tables ``[B, P, A, A]`` of the ``pair_index``
    pairs, avail ``Bool[B, N, A]`` -> ``[B, P]``."""
    pairs = pair_index(avail.shape[1])
    var_b, var_a = payoff_variance(tables, avail[:, pairs[:, 0]], avail[:, pairs[:, 1]])
    return torch.maximum(var_b.amax(-1), var_a.amax(-1))


def top_edges(scores: Tensor, n_agents: int, k: int) -> Tensor:
    """The k pairs with the largest scores ``[B, P]`` (``pair_index`` order) -> adjacency
    ``Bool[B, N, k]``, columns in descending score."""
    idx = torch.topk(scores.detach(), k, dim=-1, sorted=True).indices  # [B, k]
    return edges_to_adjacency(pair_index(n_agents)[idx], n_agents)


def forest_dp(
    unary: Tensor,
    edges: Tensor,
    tables: Tensor,
    valid: Tensor | None = None,
    avail: Tensor | None = None,
) -> tuple[Tensor, Tensor]:
    """Exact maximisation of a pairwise graph without cycles by dynamic programming.

    unary ``[B, N, A]``; edges ``Long[B, E, 2]`` (distinct agents); tables ``[B, E, A, A]``
    indexed by the actions of ``edges[b, e, 0]`` then ``edges[b, e, 1]``; valid
    ``Bool[B, E]`` (None: all); avail ``Bool[B, N, A]`` (None: all; each agent needs one).
    The valid edges of each graph must form a forest (ValueError otherwise).
    Returns ``actions Long[B, N]`` maximising sum_i unary[i, u_i] + sum_e tables[e][u, u']
    over available actions, and ``value [B]``, that maximum.

    Each tree is rooted at its lowest agent; messages go up level by level (every agent of
    one depth at once, over the whole batch), m_v(u_p) = max_{u_v} [val_v(u_v) +
    T_pv(u_p, u_v)], remembering the maximiser; the roots take their best action and the
    choices are read back down. O(B N^2 + B N A^2) per level, at most N - 1 levels.
    """
    B, N, A = unary.shape
    E = edges.shape[1]
    valid = torch.ones(B, E, dtype=torch.bool) if valid is None else valid.bool()
    if avail is not None and not avail.any(-1).all():
        raise ValueError("forest_dp: every agent needs at least one available action")
    val = unary if avail is None else unary.masked_fill(~avail.bool(), float("-inf"))
    if E == 0 or not valid.any():
        best, actions = val.max(-1)
        return actions, best.sum(-1)
    rows = torch.arange(B).unsqueeze(-1).expand(B, E)
    a0, a1 = edges[..., 0], edges[..., 1]
    adj = torch.zeros(B, N, N, dtype=torch.bool)
    eid = torch.zeros(B, N, N, dtype=torch.long)
    adj[rows[valid], a0[valid], a1[valid]] = True
    adj[rows[valid], a1[valid], a0[valid]] = True
    ids = torch.arange(E).expand(B, E)
    eid[rows[valid], a0[valid], a1[valid]] = ids[valid]
    eid[rows[valid], a1[valid], a0[valid]] = ids[valid]

    # components (label = lowest agent reached), their roots, then depths and parents
    agent = torch.arange(N)
    label = agent.expand(B, N).clone()
    for _ in range(N - 1):
        label = torch.minimum(
            label, label.unsqueeze(1).expand(B, N, N).masked_fill(~adj, N).amin(-1)
        )
    roots = label == agent
    if (valid.sum(-1) != N - roots.sum(-1)).any():
        raise ValueError(
            "forest_dp: the valid edges of a graph contain a cycle (or a repeated edge)"
        )
    depth = torch.where(roots, 0, -1)
    parent = torch.zeros(B, N, dtype=torch.long)
    for d in range(N - 1):
        frontier = depth == d
        if not frontier.any():
            break
        link = adj & frontier.unsqueeze(1)  # [B, child, parent in frontier]
        new = link.any(-1) & (depth < 0)
        parent = torch.where(new, link.to(torch.uint8).argmax(-1), parent)
        depth = torch.where(new, d + 1, depth)

    # each agent's table with its parent, oriented [parent action, own action]
    e_up = eid.gather(2, parent.unsqueeze(-1)).squeeze(-1)  # [B, N]
    t_up = tables.gather(1, e_up.view(B, N, 1, 1).expand(B, N, A, A))
    parent_first = edges[..., 0].gather(1, e_up) == parent
    t_up = torch.where(parent_first.view(B, N, 1, 1), t_up, t_up.transpose(-1, -2))

    choice = torch.zeros(B, N, A, dtype=torch.long)
    max_depth = int(depth.max())
    up = parent.unsqueeze(-1).expand(B, N, A)
    for d in range(max_depth, 0, -1):
        at = (depth == d).unsqueeze(-1)
        msg, arg = (val.unsqueeze(-2) + t_up).max(-1)  # [B, N, A_parent]
        choice = torch.where(at, arg, choice)
        val = val.scatter_add(1, up, torch.where(at, msg, torch.zeros_like(msg)))
    best, actions = val.max(-1)
    value = (best * roots).sum(-1)
    for d in range(1, max_depth + 1):
        u_parent = actions.gather(1, parent)
        mine = choice.gather(2, u_parent.unsqueeze(-1)).squeeze(-1)
        actions = torch.where(depth == d, mine, actions)
    return actions, value


def full_pairwise(n_agents: int) -> Tensor:
    """Bool[N, C(N,2)]: one factor per pair of agents (DCG's fixed graph)."""
    pairs = list(itertools.combinations(range(n_agents), 2))
    adj = torch.zeros(n_agents, len(pairs), dtype=torch.bool)
    for j, (a, b) in enumerate(pairs):
        adj[a, j] = adj[b, j] = True
    return adj
