"""Max-plus joint action selection on factor graphs (paper Sec. III-C).

A graph holds per-agent utilities ``unary[B, N, A]`` and, per order d >= 2, factors over d
distinct agents with dense tables ``[B, F_d, A, ..., A]``. ``max_plus`` runs the synchronous
factor-graph max-plus (all variable->factor messages, then all factor->variable messages per
iteration) and returns the masked argmax of the beliefs, optionally the best joint action seen
over the iterations ("anytime").

Two backends share one arithmetic recipe, op for op in float32, so that they return identical
actions: ``"torch"`` (this module, the reference) and ``"numba"`` (``ddfg.method._maxplus_kernel``).
Every sum whose order could differ between them (message means, belief sums, the anytime
value) is written as an explicit sequential loop; maxima are exact in any order.

Shapes: B graphs, N agents, A actions, F_d factors of order d, L = sum_d F_d * d factor slots.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

__all__ = ["FactorGraph", "evaluate", "max_plus"]

# Stands in for -inf on unavailable actions inside messages: finite, so inf - inf never makes a
# NaN, and far below any sum of real utilities, so a factor never picks an unavailable action.
NEG = -1e9

_BACKENDS = ("auto", "torch", "numba")


@dataclass
class FactorGraph:
    """Factor graphs of a batch; the joint value of actions u is
    ``sum_i unary[b, i, u_i] + sum_{d, f} tables[d][b, f, u[agents[d][b, f, 0]], ...]``.

    unary: ``[B, N, A]`` float.
    agents: order d >= 2 -> ``Long[B, F_d, d]``, distinct agent indices per factor.
    tables: order d -> ``[B, F_d, A, ..., A]`` (d action axes, in the order of ``agents[d]``).
    avail: ``Bool[B, N, A]`` or None (all available); each agent needs one available action.
    """

    unary: Tensor
    agents: dict[int, Tensor]
    tables: dict[int, Tensor]
    avail: Tensor | None = None

    def __post_init__(self) -> None:
        u = self.unary
        if not isinstance(u, Tensor) or u.dim() != 3 or not u.is_floating_point():
            raise ValueError(
                f"FactorGraph.unary: expected a float tensor [B, N, A], got {_describe(u)}"
            )
        B, N, A = u.shape
        if N < 1 or A < 1:
            raise ValueError(
                f"FactorGraph.unary: expected N >= 1 agents and A >= 1 actions, "
                f"got shape {list(u.shape)}"
            )
        if not isinstance(self.agents, dict) or not isinstance(self.tables, dict):
            raise ValueError(
                "FactorGraph.agents / FactorGraph.tables: expected dicts keyed by "
                "factor order d >= 2"
            )
        if set(self.agents) != set(self.tables):
            raise ValueError(
                f"FactorGraph.agents / FactorGraph.tables: orders differ: "
                f"{sorted(self.agents)} vs {sorted(self.tables)}"
            )
        for d in self.agents:
            if not isinstance(d, int) or isinstance(d, bool) or d < 2 or d > N:
                raise ValueError(
                    f"FactorGraph.agents: order keys must be ints in [2, N={N}], "
                    f"got {d!r} (order-1 factors belong in unary)"
                )
            ag, tb = self.agents[d], self.tables[d]
            if (
                not isinstance(ag, Tensor)
                or ag.dtype != torch.long
                or ag.dim() != 3
                or ag.shape[0] != B
                or ag.shape[2] != d
            ):
                raise ValueError(
                    f"FactorGraph.agents[{d}]: expected a LongTensor [B, F_{d}, {d}]"
                    f" with B={B}, got {_describe(ag)}"
                )
            F = ag.shape[1]
            want = [B, F] + [A] * d
            if not isinstance(tb, Tensor) or not tb.is_floating_point() or list(tb.shape) != want:
                raise ValueError(
                    f"FactorGraph.tables[{d}]: expected a float tensor "
                    f"[B, F_{d}, {', '.join(['A'] * d)}] = {want}, got "
                    f"{_describe(tb)}"
                )
            if F and (ag.min() < 0 or ag.max() >= N):
                raise ValueError(f"FactorGraph.agents[{d}]: agent indices must be in [0, {N})")
            if F and (ag.sort(-1).values.diff(dim=-1) == 0).any():
                raise ValueError(
                    f"FactorGraph.agents[{d}]: the agents of a factor must be distinct"
                )
        av = self.avail
        if av is not None:
            if not isinstance(av, Tensor) or av.dtype != torch.bool or list(av.shape) != [B, N, A]:
                raise ValueError(
                    f"FactorGraph.avail: expected a BoolTensor [B, N, A] = "
                    f"{[B, N, A]}, got {_describe(av)}"
                )
            if not av.any(-1).all():
                raise ValueError(
                    "FactorGraph.avail: every agent needs at least one available action"
                )

    @property
    def orders(self) -> list[int]:
        """Orders that hold at least one factor, ascending (the order messages are summed in)."""
        return [d for d in sorted(self.agents) if self.agents[d].shape[1] > 0]


def _describe(x: object) -> str:
    if isinstance(x, Tensor):
        return f"{x.dtype} tensor of shape {list(x.shape)}"
    return type(x).__name__


def evaluate(graph: FactorGraph, actions: Tensor) -> Tensor:
    """Exact joint value of ``actions: Long[B, N]`` -> ``[B]``; differentiable (gathers)."""
    u, B, N, A = graph.unary, *graph.unary.shape
    if (
        not isinstance(actions, Tensor)
        or actions.dtype != torch.long
        or list(actions.shape) != [B, N]
    ):
        raise ValueError(
            f"actions: expected a LongTensor [B, N] = {[B, N]}, got {_describe(actions)}"
        )
    value = u.gather(2, actions.unsqueeze(-1)).squeeze(-1).sum(-1)
    for d in graph.orders:
        lin = _joint_index(graph.agents[d], actions, A)
        tab = graph.tables[d].reshape(B, lin.shape[1], -1)
        value = value + tab.gather(2, lin.unsqueeze(-1)).squeeze(-1).sum(-1)
    return value


def _joint_index(agents: Tensor, actions: Tensor, A: int) -> Tensor:
    """Row-major index into a factor's flattened table: ``[B, F, d]``, ``[B, N]`` -> ``[B, F]``."""
    B, F, d = agents.shape
    ua = actions.gather(1, agents.reshape(B, F * d)).view(B, F, d)
    lin = ua[..., 0]
    for k in range(1, d):
        lin = lin * A + ua[..., k]
    return lin


@torch.no_grad()
def max_plus(
    graph: FactorGraph,
    iterations: int = 4,
    damping: float = 0.0,
    normalize: bool = True,
    anytime: bool = True,
    *,
    backend: str = "auto",
) -> tuple[Tensor, Tensor]:
    """Max-plus joint actions -> ``(actions Long[B, N], value [B])``.

    ``value`` is the exact joint value of ``actions`` (``evaluate``). Iteration 0 is the argmax
    of the unary (zero messages); with ``anytime`` the best iteration per graph is returned
    (earliest on ties), otherwise the last. ``damping`` blends each factor->variable message
    with its previous value. Constant tables (e.g. all-zero padding) send no messages: they
    shift every message by a constant only, which never changes a decision. Both backends
    compute in float32. ``backend``: "torch", "numba", or "auto" (numba for CPU tensors when
    numba is importable).
    """
    if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 0:
        raise ValueError(f"iterations: expected an int >= 0, got {iterations!r}")
    if not 0.0 <= float(damping) < 1.0:
        raise ValueError(f"damping: expected a float in [0, 1), got {damping!r}")
    if backend not in _BACKENDS:
        raise ValueError(f"backend: expected one of {_BACKENDS}, got {backend!r}")
    if backend == "auto":
        backend = "numba" if graph.unary.device.type == "cpu" and _kernel() is not None else "torch"
    if backend == "numba":
        if _kernel() is None:
            raise ValueError("backend: 'numba' requested but numba is not importable")
        actions = _max_plus_numba(graph, iterations, float(damping), normalize, anytime)
    else:
        actions = _max_plus_torch(graph, iterations, float(damping), normalize, anytime)
    return actions, evaluate(graph, actions)


def _kernel():
    """The compiled kernel module, or None where numba is unavailable."""
    global _KERNEL
    if _KERNEL is False:
        try:
            from ddfg.method import _maxplus_kernel
        except ImportError:
            _KERNEL = None
        else:
            _KERNEL = _maxplus_kernel
    return _KERNEL


_KERNEL = False  # not imported yet; importing numba costs ~0.5 s, so only on first use


# ---------------------------------------------------------------------------------------------
# torch reference


def _masked_argmax(belief: Tensor, avail: Tensor) -> Tensor:
    """``[B, N, A]`` -> ``Long[B, N]``; lowest index on ties, never an unavailable action."""
    return torch.where(avail, belief, float("-inf")).argmax(-1)


def _normalize(x: Tensor, avail: Tensor, count: Tensor, fill: float) -> Tensor:
    """Subtract the mean over available actions; ``x, avail [..., A]``, ``count [...]``.

    The sum runs in action order one add at a time, as in the kernel; unavailable entries
    become ``fill``.
    """
    xm = torch.where(avail, x, 0.0)
    acc = xm[..., 0]
    for a in range(1, x.shape[-1]):
        acc = acc + xm[..., a]
    return torch.where(avail, x - (acc / count).unsqueeze(-1), fill)


def _max_marginals(table: Tensor, q: Tensor) -> Tensor:
    """Per-slot max-marginals of table + all incoming messages.

    ``table [B, F, A**d]`` (flattened), ``q [B, F, d, A]`` -> ``m [B, F, d, A]`` where
    ``m[..., l, a] = max over the other slots of (table + sum_k q_k)`` with slot l fixed to a.
    The sum is built as ``(table + ((q_0 + q_1) + ...)) + q_{d-1}``, as in the kernel.
    """
    B, F, d, A = q.shape
    table = table.view(B, F, *([A] * d))
    prefix = q[:, :, 0]
    for k in range(1, d - 1):
        prefix = prefix.unsqueeze(-1) + q[:, :, k].view(B, F, *([1] * k), A)
    total = table + prefix.unsqueeze(-1)
    total += q[:, :, d - 1].view(B, F, *([1] * (d - 1)), A)
    row = total.amax(-1)  # [B, F, A, ..., A] (d-1 axes): shared by every slot but the last
    out = [
        row.amax(dim=[2 + j for j in range(d - 1) if j != l]) if d > 2 else row
        for l in range(d - 1)
    ]
    out.append(total.amax(dim=list(range(2, d + 1))))
    return torch.stack(out, dim=2)


def _value64(unary: Tensor, lins: list[tuple[Tensor, Tensor]], actions: Tensor) -> Tensor:
    """Joint value in float64, summed one term at a time (agents, then factors in order), so
    anytime comparisons match the kernel bit for bit. ``lins``: (flat tables, agents) pairs."""
    ua = unary.gather(2, actions.unsqueeze(-1)).squeeze(-1).double()
    value = torch.zeros(actions.shape[0], dtype=torch.float64, device=actions.device)
    for i in range(ua.shape[1]):
        value = value + ua[:, i]
    for tab, agents in lins:
        tv = tab.gather(2, _joint_index(agents, actions, unary.shape[2]).unsqueeze(-1))
        tv = tv.squeeze(-1).double()
        for f in range(tv.shape[1]):
            value = value + tv[:, f]
    return value


def _unary_and_avail(graph: FactorGraph) -> tuple[Tensor, Tensor]:
    """The utilities as float32 [B, N, A] (detached) and the mask (all True if none)."""
    unary = graph.unary.detach().float()
    if graph.avail is not None:
        return unary, graph.avail
    return unary, torch.ones(unary.shape, dtype=torch.bool, device=unary.device)


def _max_plus_torch(
    graph: FactorGraph, iterations: int, damping: float, normalize: bool, anytime: bool
) -> Tensor:
    unary, avail = _unary_and_avail(graph)
    B, N, A = unary.shape
    orders = graph.orders
    tabs = [
        graph.tables[d].detach().float().reshape(B, graph.agents[d].shape[1], -1) for d in orders
    ]
    lins = list(zip(tabs, [graph.agents[d] for d in orders]))

    actions = _masked_argmax(unary, avail)
    if iterations == 0 or not orders:
        return actions
    best, best_value = actions, _value64(unary, lins, actions) if anytime else None

    # Flat slot list over all factors (orders ascending, then factor, then slot): the order in
    # which factor messages are summed into beliefs.
    offset = torch.arange(B, device=unary.device).view(B, 1) * N
    slot = torch.cat([graph.agents[d].reshape(B, -1) for d in orders], 1) + offset  # [B, L]
    flat_slot = slot.reshape(-1)
    avail_at = avail.reshape(B * N, A)[slot]  # [B, L, A]
    count_at = avail.sum(-1).float().reshape(-1)[slot]  # [B, L]
    # Constant tables send only constant messages (zero after normalizing): skip them exactly.
    active = torch.cat(
        [(t != t[..., :1]).any(-1).repeat_interleave(d, dim=1) for t, d in zip(tabs, orders)], 1
    ).unsqueeze(-1)  # [B, L, 1]
    sizes = [graph.agents[d].shape[1] * d for d in orders]
    w_new = torch.tensor(1.0 - damping, dtype=torch.float32)
    w_old = torch.tensor(damping, dtype=torch.float32)

    r = torch.zeros(B, slot.shape[1], A, device=unary.device)  # factor -> variable
    belief = unary
    for _ in range(iterations):
        # variable -> factor: own belief minus what this factor sent
        q = torch.where(avail_at, belief.reshape(B * N, A)[slot] - r, NEG)
        if normalize:
            q = _normalize(q, avail_at, count_at, NEG)
        # factor -> variable: max-marginal of table + all incoming, minus the receiver's own
        parts = [
            _max_marginals(t, qd.reshape(B, -1, d, A)).reshape(B, -1, A)
            for t, qd, d in zip(tabs, q.split(sizes, 1), orders)
        ]
        new = torch.where(avail_at, torch.cat(parts, 1) - q, 0.0)
        if normalize:
            new = _normalize(new, avail_at, count_at, 0.0)
        if damping:
            new = new * w_new + r * w_old
        r = torch.where(active, new, 0.0)
        # one add per slot in slot order (index_add_ on CPU accumulates sequentially; on CUDA
        # it uses atomics, so there the kernel's bit-identity is not promised)
        incoming = torch.zeros(B * N, A, device=unary.device).index_add_(
            0, flat_slot, r.reshape(-1, A)
        )
        belief = unary + incoming.view(B, N, A)
        actions = _masked_argmax(belief, avail)
        if anytime:
            value = _value64(unary, lins, actions)
            better = value > best_value
            best = torch.where(better.unsqueeze(-1), actions, best)
            best_value = torch.where(better, value, best_value)
    return best if anytime else actions


# ---------------------------------------------------------------------------------------------
# numba backend


def _max_plus_numba(
    graph: FactorGraph, iterations: int, damping: float, normalize: bool, anytime: bool
) -> Tensor:
    kernel = _kernel()
    device = graph.unary.device
    unary = graph.unary.detach().to("cpu", torch.float32).contiguous()
    B, N, A = unary.shape
    avail = (
        graph.avail.detach().cpu().contiguous()
        if graph.avail is not None
        else torch.ones(B, N, A, dtype=torch.bool)
    )
    orders = graph.orders
    agents = [graph.agents[d].detach().cpu().reshape(B, -1) for d in orders]
    tables = [graph.tables[d].detach().to("cpu", torch.float32).reshape(B, -1) for d in orders]
    agents = _cat(agents, torch.zeros(B, 0, dtype=torch.long))
    tables = _cat(tables, torch.zeros(B, 0))
    order = (
        torch.cat([torch.full((graph.agents[d].shape[1],), d) for d in orders])
        if orders
        else torch.zeros(0, dtype=torch.long)
    )
    actions = kernel.max_plus_arrays(
        unary.numpy(),
        avail.numpy(),
        agents.contiguous().numpy(),
        tables.contiguous().numpy(),
        order.numpy(),
        A,
        iterations=iterations,
        damping=damping,
        normalize=normalize,
        anytime=anytime,
    )
    return torch.from_numpy(actions).to(device)


def _cat(parts: list[Tensor], empty: Tensor) -> Tensor:
    """Concatenate along dim 1; a single part (one order, the common case) is not copied."""
    if len(parts) == 1:
        return parts[0]
    return torch.cat(parts, 1) if parts else empty
