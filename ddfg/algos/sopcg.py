"""SOP-CG: self-organised polynomial-time coordination graphs (Yang et al. 2022; the
paper's appendix A).

Q(tau, u; G) = sum_i f^i(u_i) + sum_{ij in G} f^ij(u_i, u_j) (sums, no mean scaling), with
G chosen every step from a class whose greedy action is exact in polynomial time
(``algo.sopcg_graph``): ``tree``, a maximum spanning tree (Prim, greedy) of the complete
graph, or ``matching``, a greedy maximal matching of N//2 pairs. The coordinator's
objective is G = argmax_G max_u Q(u; G); an edge's weight is its best payoff over the
available action pairs, max_{u_i, u_j} f^ij(u_i, u_j), the most the edge can add to the
joint value, so the tree maximises the sum of these bounds. The joint action is then solved
exactly by dynamic programming on the chosen forest (``ddfg.method.coordination.forest_dp``).
The graph goes to replay with the episode (M = N-1 or N//2 columns) and the Q target uses
the stored next-step graph (double Q: online DP, target net scores).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
from torch import Tensor

from ddfg.algos import register
from ddfg.algos.dcg import PairwiseCG, PairwisePolicy
from ddfg.algos.settings import CoordinationSettings
from ddfg.method.coordination import (
    edges_to_adjacency,
    forest_dp,
    greedy_matching,
    max_pair_payoff,
    max_spanning_tree,
)
from ddfg.method.factors import Factors


class SOPCGPolicy(PairwisePolicy):
    scaling = "sum"

    def __init__(self, cfg, spec):
        super().__init__(cfg, spec)
        self.graph_class = cfg.algo.sopcg_graph
        N = spec.n_agents
        self.n_factors = max(0, N - 1) if self.graph_class == "tree" else N // 2

    def choose_graph(self, h: Tensor, avail: Tensor) -> Tensor:
        N = h.shape[1]
        if self.n_factors == 0:
            return torch.zeros(h.shape[0], N, 0, dtype=torch.bool)
        weights = max_pair_payoff(self.pair_payoffs(h).detach(), avail)
        edges = (
            max_spanning_tree(weights) if self.graph_class == "tree" else greedy_matching(weights)
        )
        return edges_to_adjacency(edges, N)

    def greedy(self, f: Factors, avail: Tensor) -> Tensor:
        """Exact argmax on the stored forest (padding steps have no edges)."""
        g = f.graph(avail)
        G, N, A = g.unary.shape
        if 2 in g.agents:
            edges, tables, valid = g.agents[2], g.tables[2], f.groups[2].valid
        else:
            edges = torch.zeros(G, 0, 2, dtype=torch.long)
            tables = g.unary.new_zeros(G, 0, A, A)
            valid = torch.zeros(G, 0, dtype=torch.bool)
        actions, _ = forest_dp(g.unary, edges, tables, valid, avail)
        return actions


@dataclass
class SOPCGSettings(CoordinationSettings):
    sopcg_graph: Literal["tree", "matching"] = "tree"
    """The graph class: tree (greedy maximum spanning tree, exact DP) | matching."""


@register("sopcg", settings=SOPCGSettings)
class SOPCG(PairwiseCG):
    policy_cls = SOPCGPolicy
