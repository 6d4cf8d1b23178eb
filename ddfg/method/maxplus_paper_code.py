"""The paper's released code's max-plus (``algo.maxplus_variant=paper_code``, the shipped
recipe ``recipes/paper-code.yaml``): a setting to reproduce its runs, not an exact maximiser.
``ddfg.method.maxplus`` is ours; this one shares its graph type and masking helpers."""

from __future__ import annotations

import torch
from torch import Tensor

from ddfg.method.maxplus import NEG, FactorGraph, _masked_argmax, _unary_and_avail, evaluate

__all__ = ["max_plus_paper_code"]


@torch.no_grad()
def max_plus_paper_code(graph: FactorGraph, iterations: int = 4) -> tuple[Tensor, Tensor]:
    """Max-plus as the paper's released code runs it -> ``(actions Long[B, N], value [B])``.

    Unlike ``max_plus``: factor messages go first (every variable->factor message is 0 in
    the first iteration, so a factor->variable message maximises over *all* partner
    actions, unavailable ones included); unavailable actions enter only as -inf in each
    agent's own utility; only factor->variable messages are mean-normalised (over all
    actions); the anytime choice is the best joint value over iterations 1..``iterations``
    only: the utility-only argmax is never a candidate. With raw-product payoffs its first
    messages favour large entries of either sign (what the released code's greedy policy
    does early in training). Pure torch, float32; ``value`` is the exact joint value.
    """
    if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 1:
        raise ValueError(f"iterations: expected an int >= 1, got {iterations!r}")
    unary, avail = _unary_and_avail(graph)
    B, N, A = unary.shape
    utility = torch.where(avail, unary, NEG)
    orders = graph.orders
    if not orders:
        actions = _masked_argmax(unary, avail)
        return actions, evaluate(graph, actions)
    tabs = {d: graph.tables[d].detach().float() for d in orders}
    agents = graph.agents
    bidx = torch.arange(B, device=unary.device).view(B, 1)
    r = {d: torch.zeros(B, agents[d].shape[1], d, A, device=unary.device) for d in orders}
    belief = utility.clone()
    best = best_value = None
    for it in range(iterations):
        new_r = {}
        for d in orders:
            ag, F = agents[d], agents[d].shape[1]
            if it == 0:
                q = torch.zeros(B, F, d, A, device=unary.device)
            else:  # own belief minus what this factor sent (not normalised)
                q = belief[bidx.unsqueeze(-1), ag] - r[d]
            msgs = []
            for slot in range(d):  # max over the other slots of table + their messages
                total = tabs[d]
                for k in range(d):
                    if k != slot:
                        shape = [B, F] + [1] * d
                        shape[2 + k] = A
                        total = total + q[:, :, k].reshape(shape)
                others = [2 + k for k in range(d) if k != slot]
                msgs.append(total.amax(dim=others))
            m = torch.stack(msgs, dim=2)  # [B, F, d, A]
            new_r[d] = m - m.mean(-1, keepdim=True)
        r = new_r
        incoming = torch.zeros(B, N, A, device=unary.device)
        for d in orders:
            ag = agents[d]
            incoming.index_put_(
                (bidx.unsqueeze(-1).expand_as(ag).reshape(-1), ag.reshape(-1)),
                r[d].reshape(-1, A),
                accumulate=True,
            )
        belief = utility + incoming
        actions = _masked_argmax(belief, avail)
        value = evaluate(graph, actions)
        if best is None:
            best, best_value = actions, value
        else:
            better = value > best_value
            best = torch.where(better.unsqueeze(-1), actions, best)
            best_value = torch.where(better, value, best_value)
    return best, best_value
