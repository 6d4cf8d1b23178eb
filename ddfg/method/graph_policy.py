"""Graph structure generation policy (paper Section III-B, Propositions 1-3).

Each of the M factors owns a categorical distribution over the N agents
(``probs[b, :, j]`` sums to 1 over the agent axis; dead agents have probability 0).
A factor draws ``max_order`` (Dmax) agents with replacement (a multinomial with Dmax trials)
and connects the *distinct* agents drawn, so its order is 1..Dmax (Proposition 1).
The probability of an agent set G is the quasi-multinomial probability (Proposition 2)

    P(G) = sum over count vectors m with support exactly G of  Dmax! / prod m_i! * prod p_i^m_i,

i.e. the sum, over the compositions of Dmax into |G| positive parts, of multinomial pmf terms.
The PPO ratio of a factor is the ratio of these set probabilities (Proposition 3).

``draws="distinct"`` (``algo.graph_draws``, our extension) draws the Dmax agents *without*
replacement (successive sampling: each draw from the agents not yet taken, renormalised), so
every factor has exactly min(Dmax, alive) agents and the graph policy chooses which agents
to group, never an order. Its exact set probability is the sum over the |G|! orders in
which G can be drawn, ``prod_k p_(k) / (1 - p_(1) - .. - p_(k-1))``
(``distinct_set_log_prob``).

Conventions: ``probs`` and ``adjacency`` are ``[B, N, M]`` (batch, agents, factors), as the
paper's adjacency matrix A_t in {0,1}^{N x M}. All functions are pure (no state besides
cached index tables) and vectorised over B and M.
"""

from __future__ import annotations

import functools
import itertools
import math

import torch
from torch import Tensor, nn

__all__ = [
    "GRAPH_DRAWS",
    "GRAPH_POLICY_KINDS",
    "GraphPolicy",
    "adjacency_from_groups",
    "distinct_set_log_prob",
    "distinct_share",
    "draw_factor_graph",
    "draws_log_prob",
    "factor_agents",
    "factor_entropy",
    "factor_orders",
    "group_factors",
    "mode_sets",
    "most_probable_sets",
    "sample_distinct_factor_graph",
    "sample_factor_graph",
    "top_agents",
    "set_log_prob",
    "uniform_probs",
]

GRAPH_POLICY_KINDS = ("learned", "random")
# How a factor's Dmax agents are drawn: with replacement (the paper) | without (ours).
GRAPH_DRAWS = ("replacement", "distinct")

# Keep the [B, M, subsets, terms] intermediates of most_probable_sets under this many elements.
_CHUNK_ELEMENTS = 1 << 22
# Set log-probabilities within this of the best count as tied (float64 round-off only).
_TIE_TOL = 1e-9


# ----------------------------------------------------------------------------- tables


@functools.cache
def _composition_table(total: int, parts: int) -> tuple[tuple[tuple[int, ...], ...], tuple]:
    """Compositions of ``total`` into ``parts`` positive integers and their log coefficients.

    Returns ``(counts, log_coef)``: ``counts`` has C(total-1, parts-1) tuples of length
    ``parts`` (ordered: each assignment of counts to the sorted agents of a set is one
    count vector); ``log_coef[k] = log(total! / prod counts[k]!)``.
    """
    counts = []
    for cuts in itertools.combinations(range(1, total), parts - 1):
        bounds = (0, *cuts, total)
        counts.append(tuple(bounds[i + 1] - bounds[i] for i in range(parts)))
    log_coef = tuple(
        math.lgamma(total + 1) - sum(math.lgamma(c + 1) for c in row) for row in counts
    )
    return tuple(counts), log_coef


@functools.lru_cache(maxsize=256)
def _composition_tensors(
    total: int, parts: int, dtype: torch.dtype, device: torch.device
) -> tuple[Tensor, Tensor]:
    """``(counts_T [parts, C], log_coef [C])`` as tensors, cached per dtype/device."""
    counts, log_coef = _composition_table(total, parts)
    counts_t = torch.tensor(counts, dtype=dtype, device=device).T.contiguous()
    return counts_t, torch.tensor(log_coef, dtype=dtype, device=device)


@functools.lru_cache(maxsize=64)
def _subset_tables(n_agents: int, max_size: int) -> tuple[tuple[Tensor, ...], Tensor]:
    """All agent subsets of size 1..max_size in the fixed enumeration order.

    Order: by size ascending, then lexicographic (``itertools.combinations``). Returns
    ``(index_by_size, membership)``: ``index_by_size[d-1]`` is LongTensor[S_d, d] (agents
    ascending) and ``membership`` is BoolTensor[S, N] with S = sum_d S_d, rows in the same
    order as the concatenation of ``index_by_size``. CPU tensors; callers move them.
    """
    index_by_size = []
    rows = []
    for d in range(1, max_size + 1):
        combos = list(itertools.combinations(range(n_agents), d))
        index_by_size.append(torch.tensor(combos, dtype=torch.long).reshape(len(combos), d))
        rows.extend(combos)
    membership = torch.zeros(len(rows), n_agents, dtype=torch.bool)
    for s, combo in enumerate(rows):
        membership[s, list(combo)] = True
    return tuple(index_by_size), membership


# ----------------------------------------------------------------------------- helpers


def _check_pair(probs: Tensor, adjacency: Tensor, max_order: int) -> None:
    if probs.dim() != 3:
        raise ValueError(f"probs must be [B, N, M], got shape {tuple(probs.shape)}")
    if adjacency.shape != probs.shape:
        raise ValueError(
            f"adjacency shape {tuple(adjacency.shape)} != probs shape {tuple(probs.shape)}"
        )
    if adjacency.dtype != torch.bool:
        raise TypeError(f"adjacency must be a bool tensor, got {adjacency.dtype}")
    if max_order < 1:
        raise ValueError(f"max_order must be >= 1, got {max_order}")


def _safe_log(p: Tensor) -> tuple[Tensor, Tensor]:
    """``(log p with zeros replaced by 0, p > 0)``.

    Zeros are swapped for 1 *before* the log so neither the value nor the gradient is
    inf/NaN; callers mask the affected results to -inf afterwards. The clamp at the
    smallest normal number keeps 1/p finite for denormal probabilities.
    """
    positive = p > 0
    tiny = torch.finfo(p.dtype).tiny
    return torch.where(positive, p.clamp_min(tiny), torch.ones_like(p)).log(), positive


def factor_orders(adjacency: Tensor) -> Tensor:
    """Number of agents connected to each factor.

    adjacency: BoolTensor[B, N, M] -> LongTensor[B, M].
    """
    return adjacency.sum(dim=1)


def distinct_share(adjacency: Tensor) -> float:
    """The share of the non-empty sampled factors whose agent set no earlier factor of the
    same graph holds: adjacency Bool[R, N, M] -> a number in [0, 1] (1 if none is empty).
    Repeated sets merge into one factor, so a graph policy that puts its factors on the
    same agents has fewer factors than M (the metric ``graph_distinct``)."""
    R, N, M = adjacency.shape
    cols = adjacency.transpose(1, 2)  # [R, M, N]
    same = (cols.unsqueeze(2) == cols.unsqueeze(1)).all(-1)  # [R, M, M]
    earlier = torch.ones(M, M, dtype=torch.bool, device=adjacency.device).tril(-1)
    repeat = (same & earlier).any(-1)  # factor k repeats some j < k
    nonempty = cols.any(-1)
    n = int(nonempty.sum())
    return float((nonempty & ~repeat).sum()) / n if n else 1.0


def factor_agents(adjacency: Tensor, k: int) -> Tensor:
    """The first ``k`` agents of each factor, members first in ascending agent index.

    adjacency: BoolTensor[B, N, M] -> LongTensor[B, M, min(k, N)]. For a factor of order
    d <= k, entries ``[..., :d]`` are exactly its agents sorted ascending; the remaining
    entries are non-member agents (ascending) and are padding.
    """
    n = adjacency.shape[1]
    k = min(k, n)
    # Members score N - i (> 0), non-members -i - 1 (< 0): topk is then "members by
    # ascending index, then non-members by ascending index".
    idx = torch.arange(n, device=adjacency.device)
    score = torch.where(adjacency.transpose(1, 2), n - idx, -idx - 1)
    return score.topk(k, dim=-1, sorted=True).indices


# ----------------------------------------------------------------------------- sampling


def sample_factor_graph(
    probs: Tensor, max_order: int, generator: torch.Generator | None = None
) -> Tensor:
    """Sample an adjacency matrix from the graph policy.

    probs: Tensor[B, N, M], each column a distribution over the N agents (need not be
    exactly normalised; zero entries are never drawn). For every factor, ``max_order``
    agents are drawn with replacement; column j of the result marks the distinct agents
    drawn. Returns BoolTensor[B, N, M] (contiguous) with 1..max_order True per column.
    No gradient (sampling is not differentiable; use ``set_log_prob`` for the score).
    """
    if probs.dim() != 3:
        raise ValueError(f"probs must be [B, N, M], got shape {tuple(probs.shape)}")
    if max_order < 1:
        raise ValueError(f"max_order must be >= 1, got {max_order}")
    b, n, m = probs.shape
    flat = probs.detach().transpose(1, 2).reshape(b * m, n)
    if flat.dtype not in (torch.float32, torch.float64):
        flat = flat.float()
    adj = torch.zeros(b * m, n, dtype=torch.bool, device=probs.device)
    if b * m > 0:
        draws = torch.multinomial(flat, max_order, replacement=True, generator=generator)
        adj.scatter_(1, draws, True)
    return adj.view(b, m, n).transpose(1, 2).contiguous()


def sample_distinct_factor_graph(
    probs: Tensor, max_order: int, generator: torch.Generator | None = None
) -> Tensor:
    """Sample an adjacency matrix whose factors draw ``max_order`` agents *without*
    replacement (successive sampling from each column's distribution).

    probs: Tensor[B, N, M] (need not be normalised; zero entries are never drawn) ->
    BoolTensor[B, N, M] with min(max_order, #positive agents) True per column. Drawn as
    the top-k of log p + Gumbel noise, which is exactly successive sampling
    (Plackett-Luce). No gradient; ``distinct_set_log_prob`` scores the sets.
    """
    if probs.dim() != 3:
        raise ValueError(f"probs must be [B, N, M], got shape {tuple(probs.shape)}")
    if max_order < 1:
        raise ValueError(f"max_order must be >= 1, got {max_order}")
    p = probs.detach()
    if p.dtype not in (torch.float32, torch.float64):
        p = p.float()
    k = min(max_order, p.shape[1])
    u = torch.rand(p.shape, dtype=p.dtype, generator=generator, device=p.device)
    tiny = torch.finfo(p.dtype).tiny
    gumbel = -(-u.clamp_min(tiny).log()).log()
    keys = torch.where(p > 0, p.clamp_min(tiny).log() + gumbel, -math.inf)
    return _top_sets(keys, p > 0, k)


def _top_sets(keys: Tensor, positive: Tensor, k: int) -> Tensor:
    """Each column's ``k`` largest keys as a set, zero-probability agents left out:
    keys Tensor[B, N, M], positive Bool[B, N, M] -> BoolTensor[B, N, M]."""
    top = keys.topk(k, dim=1).indices  # [B, k, M]
    adj = torch.zeros(keys.shape, dtype=torch.bool, device=keys.device)
    adj.scatter_(1, top, True)
    return adj & positive


def draw_factor_graph(
    probs: Tensor, max_order: int, draws: str, generator: torch.Generator | None = None
) -> Tensor:
    """``sample_factor_graph`` (draws="replacement") or ``sample_distinct_factor_graph``
    ("distinct"): probs Tensor[B, N, M] -> BoolTensor[B, N, M]."""
    if draws == "replacement":
        return sample_factor_graph(probs, max_order, generator=generator)
    if draws == "distinct":
        return sample_distinct_factor_graph(probs, max_order, generator=generator)
    raise ValueError(f"unknown graph draws {draws!r}; known: {', '.join(GRAPH_DRAWS)}")


# ----------------------------------------------------------------------------- probabilities


def set_log_prob(
    probs: Tensor, adjacency: Tensor, max_order: int, *, members: Tensor | None = None
) -> Tensor:
    """Exact log quasi-multinomial probability of each factor's agent set.

    probs: Tensor[B, N, M]; adjacency: BoolTensor[B, N, M]; returns Tensor[B, M] in the
    dtype of ``probs``: log P(support of the Dmax-draw count vector == column's set).
    Computed as logsumexp over the compositions (m_1..m_d) of Dmax into d = |G| positive
    parts of ``log(Dmax!/prod m_i!) + sum_i m_i log p_i`` (stable, no cancellation).
    Empty sets, sets larger than ``max_order`` and sets containing a zero-probability agent
    give -inf. Differentiable w.r.t. ``probs``; the gradient is finite everywhere (zero for
    the -inf entries), so ``set_log_prob(...).sum().backward()`` never yields NaN.
    ``members``: ``factor_agents(adjacency, min(max_order, N))`` when the caller has it
    (PPO epochs score the same adjacency many times).
    """
    _check_pair(probs, adjacency, max_order)
    b, n, m = probs.shape
    k = min(max_order, n)
    orders = factor_orders(adjacency)
    logp, positive = _safe_log(probs.transpose(1, 2))  # [B, M, N]
    if members is None:
        members = factor_agents(adjacency, k)
    members_logp = logp.gather(2, members)  # [B, M, k]
    out = probs.new_full((b, m), -math.inf)
    # One pass per set size over all factors (padded gather): 2^(Dmax-1) terms per factor
    # in total, cheaper than grouping (no nonzero / host sync) at these sizes.
    for d in range(1, k + 1):
        counts_t, log_coef = _composition_tensors(max_order, d, probs.dtype, probs.device)
        terms = members_logp[..., :d] @ counts_t + log_coef  # [B, M, C_d]
        out = torch.where(orders == d, torch.logsumexp(terms, dim=-1), out)
    has_zero = (adjacency & ~positive.transpose(1, 2)).any(dim=1)
    return torch.where(has_zero, -math.inf, out)


def distinct_set_log_prob(
    probs: Tensor, adjacency: Tensor, max_order: int, *, members: Tensor | None = None
) -> Tensor:
    """Exact log probability of each factor's agent set under ``max_order`` draws without
    replacement (``sample_distinct_factor_graph``).

    probs: Tensor[B, N, M]; adjacency: BoolTensor[B, N, M] -> Tensor[B, M] in the dtype of
    ``probs``. A set G can only be drawn when |G| = min(Dmax, #positive agents); then
    P(G) = sum over the orderings (g_1..g_d) of G of prod_k p_gk / (R + p_gk + .. + p_gd),
    with R the mass outside G (each denominator is the mass not yet drawn, summed from its
    parts so that no 1 - p cancels). logsumexp over the d! <= 24 orderings. Other sets give
    -inf; the gradient is finite everywhere (zero for the -inf entries). ``members``: as
    for ``set_log_prob``.
    """
    _check_pair(probs, adjacency, max_order)
    b, n, m = probs.shape
    k = min(max_order, n)
    orders = factor_orders(adjacency)
    pt = probs.transpose(1, 2)  # [B, M, N]
    logp, positive = _safe_log(pt)
    n_pos = positive.sum(dim=-1)  # [B, M]
    if members is None:
        members = factor_agents(adjacency, k)  # [B, M, k]
    members_p = pt.gather(2, members)
    members_logp = logp.gather(2, members)
    inside = adjacency.transpose(1, 2)
    outside = torch.where(inside, torch.zeros_like(pt), pt).sum(dim=-1)  # [B, M]
    out = probs.new_full((b, m), -math.inf)
    tiny = torch.finfo(probs.dtype).tiny
    for d in range(1, k + 1):
        perms = torch.tensor(list(itertools.permutations(range(d))), device=probs.device)
        mp = members_p[..., perms]  # [B, M, d!, d]
        # Mass left before the j-th draw: R + the members not drawn yet (a reverse cumsum).
        left = outside[..., None, None] + mp.flip(-1).cumsum(-1).flip(-1)
        terms = (members_logp[..., perms] - left.clamp_min(tiny).log()).sum(-1)
        ok = orders == d
        out = torch.where(ok, torch.logsumexp(terms, dim=-1), out)
    drawable = orders == torch.clamp(n_pos, max=max_order)
    has_zero = (adjacency & ~positive.transpose(1, 2)).any(dim=1)
    return torch.where(drawable & ~has_zero, out, -math.inf)


def draws_log_prob(
    probs: Tensor,
    adjacency: Tensor,
    max_order: int,
    draws: str,
    *,
    members: Tensor | None = None,
) -> Tensor:
    """``set_log_prob`` (draws="replacement") or ``distinct_set_log_prob`` ("distinct")."""
    if draws == "replacement":
        return set_log_prob(probs, adjacency, max_order, members=members)
    if draws == "distinct":
        return distinct_set_log_prob(probs, adjacency, max_order, members=members)
    raise ValueError(f"unknown graph draws {draws!r}; known: {', '.join(GRAPH_DRAWS)}")


def factor_entropy(probs: Tensor, alive: Tensor | None = None) -> Tensor:
    """The paper's graph-policy entropy term: per factor -sum_i p_ij log p_ij, mean over j.

    probs: Tensor[B, N, M]; alive: optional BoolTensor[B, N] (dead agents' terms are
    dropped). Returns Tensor[B]. 0 log 0 = 0 with a zero (not NaN) gradient there.
    """
    logp, positive = _safe_log(probs)
    keep = positive if alive is None else positive & alive[:, :, None]
    plogp = torch.where(keep, probs * logp, torch.zeros_like(probs))
    return -plogp.sum(dim=1).mean(dim=-1)


def most_probable_sets(probs: Tensor, max_order: int) -> Tensor:
    """Greedy graph: each factor's agent set (size 1..Dmax) of highest set probability.

    probs: Tensor[B, N, M] -> BoolTensor[B, N, M]. Enumerates every subset of size
    <= min(Dmax, N) (tables cached per (N, Dmax)), scores it with the quasi-multinomial
    log-probability in float64, chunked over subsets to bound memory. Ties (within 1e-9 in
    log space) go to the first set in the enumeration order "size ascending, then
    lexicographic", e.g. uniform probs with N=9, Dmax=3 (pairs and triples both 6/729)
    give {0, 1}. Not differentiable.
    """
    if probs.dim() != 3:
        raise ValueError(f"probs must be [B, N, M], got shape {tuple(probs.shape)}")
    if max_order < 1:
        raise ValueError(f"max_order must be >= 1, got {max_order}")
    b, n, m = probs.shape
    k = min(max_order, n)
    index_by_size, membership = _subset_tables(n, k)
    device = probs.device
    logp, positive = _safe_log(probs.detach().double().transpose(1, 2))  # [B, M, N]
    zero = ~positive
    scores = []
    for d, idx in enumerate(index_by_size, start=1):
        idx = idx.to(device)
        counts_t, log_coef = _composition_tensors(max_order, d, torch.float64, device)
        width = max(d, counts_t.shape[1])
        chunk = max(1, _CHUNK_ELEMENTS // max(1, b * m * width))
        for start in range(0, idx.shape[0], chunk):
            sub = idx[start : start + chunk]  # [S_c, d]
            terms = logp[:, :, sub] @ counts_t + log_coef  # [B, M, S_c, C_d]
            val = torch.logsumexp(terms, dim=-1)
            scores.append(val.masked_fill(zero[:, :, sub].any(-1), -math.inf))
    score = torch.cat(scores, dim=-1)  # [B, M, S]
    best = score.max(dim=-1, keepdim=True).values
    near = score >= best - _TIE_TOL * (1.0 + best.abs())
    choice = near.to(torch.uint8).argmax(dim=-1)  # argmax returns the first maximum
    return membership.to(device)[choice].transpose(1, 2).contiguous()


def top_agents(probs: Tensor, max_order: int, generator: torch.Generator | None = None) -> Tensor:
    """Greedy graph of the paper's code: each factor's ``max_order`` most probable agents
    (always min(Dmax, alive) distinct agents, unlike the most probable *set*).

    probs: Tensor[B, N, M] -> BoolTensor[B, N, M]. Exact ties (e.g. a uniform policy) are
    broken at random (``generator``), so a uniform policy gives uniformly random sets, not
    the same lowest-index agents for every factor; zero-probability agents are never
    taken. Not differentiable.
    """
    if probs.dim() != 3:
        raise ValueError(f"probs must be [B, N, M], got shape {tuple(probs.shape)}")
    p = probs.detach().double()
    jitter = torch.rand(p.shape, dtype=torch.float64, generator=generator, device=p.device)
    keys = torch.where(p > 0, p + 1e-12 * jitter, torch.full_like(p, -1.0))
    return _top_sets(keys, p > 0, min(max_order, p.shape[1]))


def mode_sets(probs: Tensor, max_order: int) -> Tensor:
    """Greedy graph: the support of each factor's most probable count vector (the mode of
    its Dmax-draw multinomial).

    probs: Tensor[B, N, M] -> BoolTensor[B, N, M]. Unlike ``most_probable_sets``, a
    near-uniform factor gets Dmax distinct agents (the count vector (1,..,1) is the mode),
    whereas the most probable *set* of order Dmax only ever ties with smaller sets when
    Dmax = 3. The mode is built greedily, adding one count at a time to the agent with the
    largest p_i / (m_i + 1) (the multinomial pmf is log-concave, so greedy is exact).
    Ties go to the lowest agent index. Not differentiable.
    """
    if probs.dim() != 3:
        raise ValueError(f"probs must be [B, N, M], got shape {tuple(probs.shape)}")
    p = probs.detach().double()
    counts = torch.zeros_like(p)
    for _ in range(max_order):
        pick = (p / (counts + 1.0)).argmax(dim=1, keepdim=True)  # [B, 1, M]
        counts.scatter_add_(1, pick, torch.ones_like(pick, dtype=counts.dtype))
    return counts > 0


# ----------------------------------------------------------------------------- grouping


def group_factors(adjacency: Tensor, max_order: int) -> dict[int, tuple[Tensor, Tensor, Tensor]]:
    """Group factors by order for batched per-order heads and max-plus.

    adjacency: BoolTensor[B, N, M]. Returns ``{d: (agents, valid, factor_index)}`` for
    every d in 1..min(max_order, N) (a key is present even when no factor has order d):

    - ``agents``: LongTensor[B, F_d, d], the agents of each factor, ascending;
    - ``valid``: BoolTensor[B, F_d], False for padding rows;
    - ``factor_index``: LongTensor[B, F_d], the factor's column j in ``adjacency``.

    F_d is the largest number of order-d factors over the batch. Within a row, the valid
    entries come first, in ascending factor index; padding rows have agents 0..d-1 and
    factor_index 0, so they can be fed to a head and masked afterwards. Empty columns
    (order 0) are skipped; orders above ``max_order`` raise ValueError. Vectorised: one
    host sync per order (for F_d); no Python loop over B or M.
    """
    if adjacency.dim() != 3 or adjacency.dtype != torch.bool:
        raise ValueError("adjacency must be a BoolTensor[B, N, M]")
    b, n, m = adjacency.shape
    device = adjacency.device
    orders = factor_orders(adjacency)
    if m > 0 and b > 0 and int(orders.max()) > max_order:
        raise ValueError(f"a factor has order {int(orders.max())} > max_order {max_order}")
    k = min(max_order, n)
    agents_all = factor_agents(adjacency, k)  # [B, M, k]
    groups = {}
    for d in range(1, k + 1):
        in_group = orders == d  # [B, M]
        count = in_group.sum(dim=1)  # [B]
        f_d = int(count.max()) if b > 0 and m > 0 else 0
        # Stable sort puts the group's factors first, keeping ascending factor index.
        order = torch.argsort((~in_group).to(torch.uint8), dim=1, stable=True)[:, :f_d]
        valid = torch.arange(f_d, device=device) < count[:, None]
        factor_index = torch.where(valid, order, 0)
        agents = agents_all[:, :, :d].gather(1, factor_index[:, :, None].expand(b, f_d, d))
        pad = torch.arange(d, device=device).expand(b, f_d, d)
        agents = torch.where(valid[:, :, None], agents, pad)
        groups[d] = (agents, valid, factor_index)
    return groups


def adjacency_from_groups(
    groups: dict[int, tuple[Tensor, Tensor, Tensor]], n_agents: int, n_factors: int
) -> Tensor:
    """Inverse of ``group_factors``: BoolTensor[B, n_agents, n_factors].

    Invalid (padding) rows are ignored; factors absent from every group are empty columns.
    """
    adj = None
    for agents, valid, factor_index in groups.values():
        b, f_d, d = agents.shape
        if adj is None:
            adj = torch.zeros(b, n_agents, n_factors, dtype=torch.bool, device=agents.device)
        if f_d == 0:
            continue
        bi, fi = valid.nonzero(as_tuple=True)
        cols = factor_index[bi, fi]
        adj[bi[:, None].expand(-1, d), agents[bi, fi], cols[:, None].expand(-1, d)] = True
    if adj is None:
        raise ValueError("groups is empty: cannot infer the batch size")
    return adj


# ----------------------------------------------------------------------------- network


class GraphPolicy(nn.Module):
    """The graph policy network rho(A_t | tau_t): per-factor distributions over agents.

    ``kind="learned"``: a two-layer hypernetwork (QMIX-style, weights not abs-restricted)
    maps ``cond`` (the global state by default) to the weights W1 [H, E] and bias b1 [E] of
    a per-agent layer z_i = relu(h_i W1 + b1); an output ("action") layer Linear(E, M),
    zero-initialised so every agent starts equally probable, gives logits [B, N, M];
    softmax over the agent axis per factor. Note: with the zero output layer the
    hypernetwork's gradient is exactly zero at the first step and becomes non-zero once
    the output layer has moved.
    ``kind="random"``: uniform over alive agents, no trainable parameters (paper ablation).

    ``init_gain``: the output layer's default init times this (0: exactly uniform at first).

    ``agent_features`` F > 0: each agent's F env features (``EnvSpec.agent_state_features``,
    e.g. HO-PP's one-hot position) join its hidden state in that layer, z_i = relu([h_i,
    x_i] W1 + b1): the agent's own features, where the state alone says nothing of which
    agent is which.

    Hidden states are the Q network's GRU states; the graph policy never trains the RNN
    (``hidden`` is detached inside ``forward``).
    """

    def __init__(
        self,
        n_agents: int,
        n_factors: int,
        hidden_dim: int,
        cond_dim: int,
        *,
        hyper_hidden: int = 64,
        embed_dim: int = 32,
        kind: str = "learned",
        init_gain: float = 0.0,
        agent_features: int = 0,
    ) -> None:
        super().__init__()
        if kind not in GRAPH_POLICY_KINDS:
            raise ValueError(
                f"unknown graph policy kind {kind!r}; known kinds: {', '.join(GRAPH_POLICY_KINDS)}"
            )
        self.n_agents = n_agents
        self.n_factors = n_factors
        self.hidden_dim = hidden_dim
        self.cond_dim = cond_dim
        self.embed_dim = embed_dim
        self.kind = kind
        self.agent_features = agent_features
        if kind == "learned":
            self.hyper_w1 = nn.Sequential(
                nn.Linear(cond_dim, hyper_hidden),
                nn.ReLU(),
                nn.Linear(hyper_hidden, (hidden_dim + agent_features) * embed_dim),
            )
            self.hyper_b1 = nn.Sequential(
                nn.Linear(cond_dim, hyper_hidden), nn.ReLU(), nn.Linear(hyper_hidden, embed_dim)
            )
            self.action = nn.Linear(embed_dim, n_factors)
            # init_gain 0: zero logits, the initial policy is exactly uniform over (alive)
            # agents for every factor; > 0: PyTorch's init scaled by it (the paper's code:
            # 0.01, near-uniform probabilities that differ a little per state and factor)
            with torch.no_grad():
                self.action.weight.mul_(init_gain)
                self.action.bias.mul_(init_gain)

    def forward(
        self,
        hidden: Tensor,
        cond: Tensor,
        alive: Tensor | None = None,
        agent_x: Tensor | None = None,
    ) -> Tensor:
        """hidden: Tensor[B, N, H]; cond: Tensor[B, C]; alive: BoolTensor[B, N] or None;
        agent_x: Tensor[B, N, F] (F = ``agent_features``; required when F > 0).

        Returns probs Tensor[B, N, M]: each column sums to 1 over agents, dead agents get
        exactly 0; an env with no alive agent gets a uniform column (avoids NaN).
        """
        hidden = hidden.detach()
        b, n, _ = hidden.shape
        if self.kind == "random":
            logits = hidden.new_zeros(b, n, self.n_factors)
        else:
            if self.agent_features:
                if agent_x is None or agent_x.shape != (b, n, self.agent_features):
                    got = None if agent_x is None else tuple(agent_x.shape)
                    raise ValueError(
                        f"agent_x must be [{b}, {n}, {self.agent_features}], got {got}"
                    )
                hidden = torch.cat([hidden, agent_x.to(hidden.dtype)], dim=-1)
            w1 = self.hyper_w1(cond).view(b, self.hidden_dim + self.agent_features, self.embed_dim)
            b1 = self.hyper_b1(cond).view(b, 1, self.embed_dim)
            z = torch.relu(torch.bmm(hidden, w1) + b1)  # [B, N, E]
            logits = self.action(z)  # [B, N, M]
        return agent_softmax(logits, alive)


def agent_softmax(logits: Tensor, alive: Tensor | None = None) -> Tensor:
    """logits Tensor[B, N, M] -> probs [B, N, M]: softmax over the agents of each factor,
    dead agents exactly 0; an env with no alive agent gets a uniform column (avoids NaN)."""
    if alive is not None:
        nobody = ~alive.any(dim=1, keepdim=True)  # [B, 1]
        logits = logits.masked_fill(nobody[:, :, None], 0.0)
        logits = logits.masked_fill(~(alive | nobody)[:, :, None], -math.inf)
    return torch.softmax(logits, dim=1)


def uniform_probs(alive: Tensor, n_factors: int) -> Tensor:
    """alive BoolTensor[B, N] -> probs [B, N, M]: every factor uniform over the alive agents
    (what ``kind="random"`` gives; ``eval.graph=uniform`` puts it under a learned policy)."""
    return agent_softmax(alive.new_zeros(*alive.shape, n_factors, dtype=torch.float), alive)
