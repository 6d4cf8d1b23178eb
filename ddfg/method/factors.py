"""From hidden states and an adjacency matrix to factor values: Q_tot, per-factor Q_j, V_j.

A graph is an adjacency ``Bool[G, N, M]`` (column j marks the agents of sampled factor j)
plus N identity factors (one per agent, always present). Factors are grouped by order d;
each order's head gives CP vectors ``[G, F_d, d, K, A]``. Scaling ``mean`` divides each
order's factors by their count (identity factors count as order 1), ``sum`` does not.
Shapes: G graphs, N agents, M sampled factors, H hidden, A actions, K CP rank.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from ddfg.method.graph_policy import group_factors
from ddfg.method.maxplus import FactorGraph
from ddfg.method.networks import FactorHeads, ValueHeads


@dataclass
class FactorGroup:
    agents: Tensor  # Long[G, F, d], ascending agent indices (padding rows 0..d-1)
    valid: Tensor  # Bool[G, F]
    index: Tensor  # Long[G, F], column of the adjacency this factor came from


@dataclass
class Factors:
    """The factor values of G graphs; CP vectors carry gradients, ``graph()`` does not."""

    n_agents: int
    n_factors: int
    unary_cp: Tensor  # [G, N, 1, K, A] identity factors
    groups: dict[int, FactorGroup]
    cps: dict[int, Tensor]  # d -> [G, F_d, d, K, A]
    scale: dict[int, Tensor]  # d -> [G] per-order weight (1/count or 1)

    def value_at(self, actions: Tensor) -> Tensor:
        """Q_tot at joint actions ``Long[G, N]`` -> ``[G]`` (differentiable)."""
        total = FactorHeads.at(self.unary_cp, actions.unsqueeze(-1)).sum(-1) * self.scale[1]
        for d, g in self.groups.items():
            total = total + (self._group_at(d, g, actions) * g.valid).sum(-1) * self.scale[d]
        return total

    def per_factor_at(self, actions: Tensor) -> Tensor:
        """Scaled contribution of each sampled factor at ``actions`` -> ``[G, M]`` (0 if absent)."""
        G = actions.shape[0]
        out = torch.zeros(G, self.n_factors + 1, dtype=self.unary_cp.dtype, device=actions.device)
        for d, g in self.groups.items():
            vals = self._group_at(d, g, actions) * self.scale[d].unsqueeze(-1)
            # padding rows go to a spare column M that is dropped
            idx = torch.where(g.valid, g.index, torch.full_like(g.index, self.n_factors))
            out.scatter_add_(1, idx, vals * g.valid)
        return out[:, : self.n_factors]

    def _group_at(self, d: int, g: FactorGroup, actions: Tensor) -> Tensor:
        u = actions.gather(1, g.agents.reshape(actions.shape[0], -1)).reshape(g.agents.shape)
        return FactorHeads.at(self.cps[d], u)

    def rows(self, idx: Tensor) -> Factors:
        """Graphs ``idx`` (Long[R]) of these, detached: for a max-plus whose actions only
        some graphs need (e.g. the steps a TD target bootstraps from)."""
        return Factors(
            n_agents=self.n_agents,
            n_factors=self.n_factors,
            unary_cp=self.unary_cp.detach()[idx],
            groups={
                d: FactorGroup(agents=g.agents[idx], valid=g.valid[idx], index=g.index[idx])
                for d, g in self.groups.items()
            },
            cps={d: c.detach()[idx] for d, c in self.cps.items()},
            scale={d: s[idx] for d, s in self.scale.items()},
        )

    def leave_one_out(self) -> Factors:
        """G * M graphs, detached: row g * M + j is graph g without its sampled factor j
        (the identity factors and the other M - 1 kept; ``algo.graph_advantage=marginal``)."""
        G, M = self.unary_cp.shape[0], self.n_factors
        rows = self.rows(torch.arange(G, device=self.unary_cp.device).repeat_interleave(M))
        drop = torch.arange(M, device=self.unary_cp.device).repeat(G).unsqueeze(-1)  # [G*M, 1]
        for g in rows.groups.values():
            g.valid = g.valid & (g.index != drop)
        return rows

    @torch.no_grad()
    def graph(self, avail: Tensor | None = None) -> FactorGraph:
        """Dense, scaled, detached tables for max-plus; order-1 sampled factors fold into unary."""
        G, N = self.unary_cp.shape[:2]
        unary = FactorHeads.dense(self.unary_cp.detach()) * self.scale[1].view(G, 1, 1)
        agents, tables = {}, {}
        for d, g in self.groups.items():
            # weights (validity x order scale) go on the first CP slot: the table is linear
            # in it, and that is d-1 axes cheaper than scaling the dense table
            w = g.valid.to(self.unary_cp.dtype) * self.scale[d].unsqueeze(-1)
            cp = self.cps[d].detach().clone()
            cp[:, :, 0] *= w.view(*w.shape, 1, 1)
            numba = cp.device.type == "cpu" and cp.dtype in (torch.float32, torch.float64)
            if d in (2, 3) and numba:
                # numba: tables and the merge of repeated sets in one pass, no temporaries
                from ddfg.method._maxplus_kernel import dense_merged

                A = cp.shape[-1]
                out = torch.empty(*g.valid.shape, *([A] * d), dtype=cp.dtype)
                dense_merged(
                    cp.numpy(),
                    first_of_set(g.agents, g.valid).numpy(),
                    out.view(*g.valid.shape, -1).numpy(),
                )
                agents[d], tables[d] = g.agents, out
                continue
            dense = FactorHeads.dense(cp)
            if d == 1:
                unary = unary.scatter_add(
                    1, g.agents[..., 0:1].expand(-1, -1, unary.shape[-1]), dense
                )
            else:
                agents[d], tables[d] = (
                    g.agents,
                    merge_duplicates(g.agents, g.valid, dense, inplace=True),
                )
        return FactorGraph(unary=unary, agents=agents, tables=tables, avail=avail)


def merge_duplicates(
    agents: Tensor, valid: Tensor, tables: Tensor, *, inplace: bool = False
) -> Tensor:
    """Sum the tables of factors over the same agent set into the first of them.

    The joint value is unchanged, but max-plus improves: two factors over one set form a
    loop, and each alone may not outweigh the unary terms in the first messages (greedy
    graphs repeat sets often). The emptied tables are constant, which max-plus skips.
    agents Long[G, F, d] ascending, valid Bool[G, F], tables [G, F, A, ..., A].
    ``inplace``: ``tables`` (no grad, contiguous) may be overwritten (numba, no copies).
    """
    G, F, d = agents.shape
    if F < 2:
        return tables
    first = first_of_set(agents, valid)
    rows = (first != torch.arange(F, device=agents.device)).any(-1).nonzero().squeeze(-1)
    if rows.numel() == 0:
        return tables
    numba = tables.device.type == "cpu" and tables.dtype in (torch.float32, torch.float64)
    if not tables.requires_grad and numba:
        from ddfg.method._maxplus_kernel import merge_rows

        out = tables if inplace and tables.is_contiguous() else tables.contiguous().clone()
        merge_rows(out.view(G, F, -1).numpy(), first.contiguous().numpy())
        return out
    # only the graphs that repeat a set are rewritten
    sub = tables[rows]
    idx = first[rows].view(len(rows), F, *([1] * d)).expand_as(sub)
    tables = tables.clone() if tables.requires_grad else tables
    tables[rows] = torch.zeros_like(sub).scatter_add_(1, idx, sub)
    return tables


def first_of_set(agents: Tensor, valid: Tensor) -> Tensor:
    """Long[G, F]: the index of the first valid factor over the same agent set (itself when
    it is the first; padding rows never merge). agents Long[G, F, d] ascending."""
    G, F, d = agents.shape
    if F == 0:
        return torch.zeros(G, 0, dtype=torch.long, device=agents.device)
    n = int(agents.max()) + 1
    weights = n ** torch.arange(d, dtype=torch.long, device=agents.device)
    key = (agents * weights).sum(-1)
    key = torch.where(valid, key, -1 - torch.arange(F, device=agents.device).expand(G, F))
    return (key.unsqueeze(-1) == key.unsqueeze(-2)).to(torch.uint8).argmax(-1).contiguous()


def group(adjacency: Tensor, max_order: int) -> dict[int, FactorGroup]:
    """Bool[G, N, M] -> non-empty groups by order (empty columns are ignored)."""
    if adjacency.shape[-1] == 0:
        return {}
    out = {}
    for d, (agents, valid, index) in group_factors(adjacency, max_order).items():
        if agents.shape[1] > 0:
            out[d] = FactorGroup(agents, valid, index)
    return out


def _scales(
    groups: dict[int, FactorGroup],
    G: int,
    N: int,
    mode: str,
    dtype: torch.dtype,
    device: torch.device | None = None,
) -> dict[int, Tensor]:
    counts = {d: g.valid.sum(-1).to(dtype) for d, g in groups.items()}
    counts[1] = counts.get(1, torch.zeros(G, dtype=dtype, device=device)) + N
    if mode == "sum":
        return {d: torch.ones(G, dtype=dtype, device=device) for d in counts}
    return {d: 1.0 / c.clamp(min=1.0) for d, c in counts.items()}


def gather_hidden(h: Tensor, agents: Tensor) -> Tensor:
    """h [G, N, H], agents Long[G, F, d] -> concatenated hidden states [G, F, d*H]."""
    G, F, d = agents.shape
    idx = agents.reshape(G, F * d, 1).expand(-1, -1, h.shape[-1])
    return h.gather(1, idx).reshape(G, F, d * h.shape[-1])


def build_factors(
    heads: FactorHeads,
    h: Tensor,
    adjacency: Tensor,
    *,
    max_order: int,
    scaling: str = "mean",
    groups: dict[int, FactorGroup] | None = None,
) -> Factors:
    """Factor values of G graphs from hidden states ``h [G, N, H]`` and ``Bool[G, N, M]``."""
    G, N, _ = h.shape
    groups = group(adjacency, max_order) if groups is None else groups
    cps = {d: heads.cp_of(h, g.agents) for d, g in groups.items()}
    return Factors(
        n_agents=N,
        n_factors=adjacency.shape[-1],
        unary_cp=heads.cp(h, 1),
        groups=groups,
        cps=cps,
        scale=_scales(groups, G, N, scaling, h.dtype, h.device),
    )


def factor_v(
    vheads: ValueHeads,
    h: Tensor,
    groups: dict[int, FactorGroup],
    n_factors: int,
    scale: dict[int, Tensor],
) -> tuple[Tensor, Tensor]:
    """V_tot ``[G]`` and scaled per-factor V_j ``[G, M]`` on the same graphs as Q."""
    G = h.shape[0]
    v_tot = vheads(h, 1).sum(-1) * scale[1]
    v_j = torch.zeros(G, n_factors + 1, dtype=h.dtype, device=h.device)
    for d, g in groups.items():
        vals = vheads.of(h, g.agents) * scale[d].unsqueeze(-1) * g.valid
        v_tot = v_tot + vals.sum(-1)
        idx = torch.where(g.valid, g.index, torch.full_like(g.index, n_factors))
        v_j = v_j.scatter_add(1, idx, vals)
    return v_tot, v_j[:, :n_factors]
