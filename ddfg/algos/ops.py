"""Tensor ops and losses the families share: pure functions of their inputs, no modules,
no optimiser steps."""

from __future__ import annotations

import torch
from torch import Tensor


def masked_mean(x: Tensor, mask: Tensor) -> Tensor:
    """Mean of ``x`` over the entries where ``mask`` is 1 (0 when the mask is empty)."""
    return (x * mask).sum() / mask.sum().clamp(min=1.0)


def masked_argmax(q: Tensor, avail: Tensor) -> Tensor:
    """q [..., A], avail Bool[..., A] -> Long[...]; lowest index on ties, never unavailable."""
    return torch.where(avail, q, float("-inf")).argmax(-1)


def masked_max(q: Tensor, avail: Tensor) -> Tensor:
    """q [..., A], avail Bool[..., A] -> the max over available actions [...]."""
    return torch.where(avail, q, float("-inf")).amax(-1)


def pick(q: Tensor, actions: Tensor) -> Tensor:
    """q [..., A], actions Long[...] -> q at the actions [...]."""
    return q.gather(-1, actions.unsqueeze(-1)).squeeze(-1)


def prev_actions(actions: Tensor) -> Tensor:
    """actions Long[B, T, N] -> previous actions Long[B, T+1, N] (-1 at t=0)."""
    B, _, N = actions.shape
    first = torch.full((B, 1, N), -1, dtype=actions.dtype, device=actions.device)
    return torch.cat([first, actions], dim=1)


def bootstrap_steps(mask: Tensor) -> Tensor:
    """mask [B, T] (1 on an episode's steps) -> Bool[B, T+1]: the steps whose greedy next
    action some TD target reads (1 .. length); step 0 and the padding need none."""
    return torch.cat([torch.zeros_like(mask[:, :1]), mask], 1).bool()


def greedy_where_bootstrapped(greedy, f, avail: Tensor, mask: Tensor) -> Tensor:
    """Double Q's next actions u* Long[G, N] (G = B * (T+1)): ``greedy(f.rows(r), avail[r])``
    on the rows r that a TD target reads (``bootstrap_steps(mask)``), action 0 elsewhere
    (only masked targets read those). ``f``: the batch's ``Factors``, avail Bool[G, N, A]."""
    return greedy_where(greedy, f, avail, bootstrap_steps(mask).reshape(-1))


def greedy_where(greedy, f, avail: Tensor, where: Tensor) -> Tensor:
    """Joint actions Long[G, N]: ``greedy(f.rows(r), avail[r])`` on the rows r where
    ``where`` Bool[G] holds, action 0 elsewhere (max-plus is the costly part: run it only
    where it is read)."""
    rows = where.nonzero().squeeze(1)
    u = torch.zeros(avail.shape[:2], dtype=torch.long, device=avail.device)
    u[rows] = greedy(f.rows(rows), avail[rows])
    return u


def gae(delta: Tensor, mask: Tensor, discount: Tensor | float) -> Tensor:
    """adv_t = delta_t + discount * adv_{t+1} within each episode. delta [B,T,M], mask [B,T]."""
    adv = torch.zeros_like(delta)
    running = torch.zeros_like(delta[:, 0])
    for t in range(delta.shape[1] - 1, -1, -1):
        m = mask[:, t].unsqueeze(-1)
        running = (delta[:, t] + discount * running) * m
        adv[:, t] = running
    return adv


def td_loss(q: Tensor, target: Tensor, mask: Tensor, over_weight: float = 1.0) -> Tensor:
    """Masked mean squared TD error ``q - target`` (all [B, T]); errors where ``q`` lies above
    its target weigh ``over_weight`` (1: plain MSE; below 1 the minimiser is the
    1 / (1 + over_weight) expectile of the targets: an optimistic, hysteretic-style loss;
    above 1 a pessimistic one)."""
    td = q - target
    if over_weight == 1.0:
        return masked_mean(td.pow(2), mask)
    return masked_mean(torch.where(td > 0, over_weight, 1.0) * td.pow(2), mask)
