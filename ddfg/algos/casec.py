"""CASEC: context-aware sparse coordination graphs (Wang et al. 2022; the paper's
appendix A).

Every step, each pair's payoff variance zeta_ij = max_{u_i} Var_{u_j} f^ij(u_i, u_j) (over
available actions; the larger of the two directions, payoffs being symmetric) ranks the
N(N-1)/2 edges and the top ``algo.casec_edge_fraction`` of them are kept:
M = max(1, round(fraction * N(N-1)/2)) (half up). Q is DCG's on that sparse graph
(utilities / |V|, payoffs / |E|), the joint action comes from max-sum (max-plus), and the
graph goes to replay with the episode; the Q target uses the stored next-step graph. The
loss adds ``algo.casec_sparsity_coef`` times the sparsity loss: the payoff variance
Var_{u_j} f^ij(u_i, u_j) averaged over ordered pairs i != j and available u_i, on every
step. The graph is built from the online payoffs (actors hold no target net); the
action-representation payoff network of the CASEC paper is not part of this baseline.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from ddfg.algos import register
from ddfg.algos.dcg import MaxPlusPairwisePolicy, PairwiseCG
from ddfg.algos.settings import MaxPlusSettings
from ddfg.method.coordination import edge_variance, pair_index, payoff_variance, top_edges


def casec_edges(n_agents: int, fraction: float) -> int:
    """M: the number of edges kept, max(1, round(fraction * P)) half up (0 without pairs)."""
    P = n_agents * (n_agents - 1) // 2
    return min(P, max(1, math.floor(fraction * P + 0.5))) if P else 0


class CASECPolicy(MaxPlusPairwisePolicy):
    scaling = "mean"

    def __init__(self, cfg, spec):
        super().__init__(cfg, spec)
        self.n_factors = casec_edges(spec.n_agents, cfg.algo.casec_edge_fraction)

    def choose_graph(self, h: Tensor, avail: Tensor) -> Tensor:
        if self.n_factors == 0:
            return torch.zeros(h.shape[0], h.shape[1], 0, dtype=torch.bool)
        zeta = edge_variance(self.pair_payoffs(h).detach(), avail)
        return top_edges(zeta, h.shape[1], self.n_factors)


def sparsity_loss(tables: Tensor, avail: Tensor, steps: Tensor) -> Tensor:
    """Mean payoff variance: tables ``[G, P, A, A]`` (``pair_index`` order), avail
    ``Bool[G, N, A]``, steps ``[G]`` weights -> scalar. Each unordered pair stands for its
    two ordered pairs (Var over u_j given u_i, and over u_i given u_j)."""
    pairs = pair_index(avail.shape[1])
    av_i, av_j = avail[:, pairs[:, 0]], avail[:, pairs[:, 1]]
    var_j, var_i = payoff_variance(tables, av_i, av_j)
    per_i = (var_j * av_i).sum(-1) / av_i.sum(-1).clamp(min=1)  # mean over available u_i
    per_j = (var_i * av_j).sum(-1) / av_j.sum(-1).clamp(min=1)
    per_step = 0.5 * (per_i + per_j).mean(-1)  # [G]
    return (per_step * steps).sum() / steps.sum().clamp(min=1.0)


@dataclass
class CASECSettings(MaxPlusSettings):
    casec_edge_fraction: float = 0.3
    """Fraction of the N(N-1)/2 edges kept (largest payoff variance)."""
    casec_sparsity_coef: float = 1e-4
    """Weight of the payoff-variance sparsity loss."""

    def validate(self) -> None:
        super().validate()
        self.need(0 < self.casec_edge_fraction <= 1, "casec_edge_fraction", "must be in (0, 1]")


@register("casec", settings=CASECSettings)
class CASEC(PairwiseCG):
    policy_cls = CASECPolicy

    def extra_loss(
        self, h: Tensor, avail: Tensor, steps: Tensor
    ) -> dict[str, tuple[float, Tensor]]:
        if h.shape[1] < 2:
            return {}
        loss = sparsity_loss(self.net.pair_payoffs(h), avail, steps)
        return {"loss_sparse": (self.cfg.algo.casec_sparsity_coef, loss)}
