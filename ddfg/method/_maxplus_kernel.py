"""Compiled max-plus (numba, float32): the whole iteration loop of ``ddfg.method.maxplus.max_plus``.

It repeats the torch reference's float32 operations in the same order (see that module), so
both return the same actions. Factors of all orders share one flat layout per graph:

- ``agents[B, L]``: the factor slots, orders ascending, then factor, then slot;
- ``tables[B, T]``: each factor's table flattened row-major, in the same factor order;
- ``order[K]``: each factor's order (shared by the batch).

Per factor and iteration the kernel walks the table once, adding all incoming
variable->factor messages and keeping just enough running maxima to read off every slot's
max-marginal (the receiver's own message is subtracted afterwards); slices whose leading
actions are unavailable are skipped. Constant tables (padding) are skipped altogether.
Buffers are allocated once per batch chunk, never inside the iteration loop; every function
releases the GIL.
"""

from __future__ import annotations

import numba
import numpy as np
from numba import njit, prange

NEG = np.float32(-1e9)  # as ddfg.method.maxplus.NEG: unavailable actions inside messages
_NEG_INF = np.float32(-np.inf)


@njit(cache=True, nogil=True)
def _argmax(g, av, out):
    """Masked argmax per agent, lowest index on ties: ``g, av [N, A]`` -> ``out [N]``."""
    for i in range(g.shape[0]):
        best = _NEG_INF
        arg = -1
        for a in range(g.shape[1]):
            if av[i, a] and (arg < 0 or g[i, a] > best):
                best = g[i, a]
                arg = a
        out[i] = arg


@njit(cache=True, nogil=True)
def _value64(unary, agents, tables, order, toff, soff, act):
    """Joint value in float64: agents first, then factors, one add at a time (as the torch
    reference) so that anytime comparisons agree exactly."""
    A = unary.shape[1]
    v = 0.0
    for i in range(unary.shape[0]):
        v += np.float64(unary[i, act[i]])
    for k in range(order.shape[0]):
        lin = 0
        for l in range(order[k]):
            lin = lin * A + act[agents[soff[k] + l]]
        v += np.float64(tables[toff[k] + lin])
    return v


@njit(cache=True, nogil=True)
def _max_marginals3(tab, q, av, i0, s0, A, m, work):
    """``_max_marginals`` for d = 3 (the learner's hot loop), plane by plane.

    For each available first action a, the A*A plane ``x = (tab[a] + (q_0[a] + q_1)) + q_2``
    is computed with contiguous, vectorisable loops; ``m_0[a]`` is its maximum and a running
    elementwise maximum over the planes gives ``m_1`` and ``m_2``. ``work``: ``[4, A*A]``.
    """
    P = A * A
    e1, e2, w, x = work[0], work[1], work[2], work[3]
    q0, q1, q2 = q[s0], q[s0 + 1], q[s0 + 2]
    for b in range(A):
        for c in range(A):
            e1[b * A + c] = q1[b]
            e2[b * A + c] = q2[c]
            w[b * A + c] = _NEG_INF
    for a in range(A):
        if not av[i0, a]:
            continue
        qa = q0[a]
        plane = tab[a * P :]
        # two loops: fewer arrays per loop keep LLVM's alias checks, and so SIMD, in play
        for j in range(P):
            x[j] = (plane[j] + (qa + e1[j])) + e2[j]
        for j in range(P):
            v = x[j]
            wj = w[j]
            w[j] = v if v > wj else wj
        # four independent running maxima (max is exact in any order)
        r0 = r1 = r2 = r3 = _NEG_INF
        j = 0
        while j + 4 <= P:
            r0 = x[j] if x[j] > r0 else r0
            r1 = x[j + 1] if x[j + 1] > r1 else r1
            r2 = x[j + 2] if x[j + 2] > r2 else r2
            r3 = x[j + 3] if x[j + 3] > r3 else r3
            j += 4
        while j < P:
            r0 = x[j] if x[j] > r0 else r0
            j += 1
        r0 = r1 if r1 > r0 else r0
        r2 = r3 if r3 > r2 else r2
        m[0, a] = r2 if r2 > r0 else r0
    for b in range(A):
        acc = _NEG_INF
        for c in range(A):
            v = w[b * A + c]
            acc = v if v > acc else acc
        m[1, b] = acc
    for c in range(A):
        acc = _NEG_INF
        for b in range(A):
            v = w[b * A + c]
            acc = v if v > acc else acc
        m[2, c] = acc


@njit(cache=True, nogil=True)
def _max_marginals(tab, q, av, agents, s0, d, A, m, idx, work):
    """Max-marginals of one factor into ``m[:d, :A]``.

    ``m[l, a] = max over the other slots of (tab + sum_k q[s0 + k])`` with slot l at a, the sum
    built as ``(tab + ((q_0 + q_1) + ...)) + q_{d-1}`` like the torch reference. Entries of
    unavailable actions are left at -inf (the caller masks them).
    """
    for l in range(d):
        for a in range(A):
            m[l, a] = _NEG_INF
    if d == 3:
        _max_marginals3(tab, q, av, agents[s0], s0, A, m, work)
        return
    last = s0 + d - 1
    for k in range(d - 1):
        idx[k] = 0
    n_rows = A ** (d - 1)
    for row in range(n_rows):
        skip = False
        for k in range(d - 1):
            if not av[agents[s0 + k], idx[k]]:
                skip = True
        if not skip:
            # a row with an unavailable action only holds ~NEG sums: it never wins a max at
            # an available entry, so it can be skipped
            p = q[s0, idx[0]]
            for k in range(1, d - 1):
                p = p + q[s0 + k, idx[k]]
            base = row * A
            rowmax = _NEG_INF
            for c in range(A):
                v = (tab[base + c] + p) + q[last, c]
                # unconditional stores compile to max instructions, not unpredictable branches
                mc = m[d - 1, c]
                m[d - 1, c] = v if v > mc else mc
                rowmax = v if v > rowmax else rowmax
            for k in range(d - 1):
                mk = m[k, idx[k]]
                m[k, idx[k]] = rowmax if rowmax > mk else mk
        # odometer over the d-1 leading axes, last one fastest (row-major)
        k = d - 2
        while k >= 0:
            idx[k] += 1
            if idx[k] < A:
                break
            idx[k] = 0
            k -= 1


@njit(cache=True, nogil=True)
def _to_factors(g, r, av, agents, count, normalize, q):
    """Variable -> factor messages ``q [L, A]``: own belief minus what that factor sent;
    normalizing subtracts the mean over available actions (summed in action order)."""
    A = g.shape[1]
    for s in range(agents.shape[0]):
        i = agents[s]
        acc = np.float32(0.0)
        for a in range(A):
            if av[i, a]:
                x = g[i, a] - r[s, a]
                q[s, a] = x
                acc += x
            else:
                q[s, a] = NEG
        if normalize:
            mean = acc / count[i]
            for a in range(A):
                if av[i, a]:
                    q[s, a] = q[s, a] - mean


@njit(cache=True, nogil=True)
def _to_variables(tables, q, av, agents, order, toff, soff, active, count, cfg, r, m, idx, work):
    """Factor -> variable messages ``r [L, A]``, in place: each factor's max-marginal of
    table + all incoming, minus the receiver's own message; normalized, then damped."""
    _, w_new, w_old, damped, normalize, _ = cfg
    A = q.shape[1]
    for k in range(order.shape[0]):
        if not active[k]:
            continue
        d = order[k]
        _max_marginals(tables[toff[k] :], q, av, agents, soff[k], d, A, m, idx, work)
        for l in range(d):
            s = soff[k] + l
            i = agents[s]
            acc = np.float32(0.0)
            for a in range(A):
                if av[i, a]:
                    x = m[l, a] - q[s, a]
                    m[l, a] = x
                    acc += x
                else:
                    m[l, a] = np.float32(0.0)
            if normalize:
                mean = acc / count[i]
                for a in range(A):
                    if av[i, a]:
                        m[l, a] = m[l, a] - mean
            for a in range(A):
                r[s, a] = m[l, a] * w_new + r[s, a] * w_old if damped else m[l, a]


@njit(cache=True, nogil=True)
def _beliefs(unary, r, agents, g):
    """``g = unary + incoming messages``, summed in slot order (as torch's index_add_)."""
    N, A = unary.shape
    for i in range(N):
        for a in range(A):
            g[i, a] = np.float32(0.0)
    for s in range(agents.shape[0]):
        i = agents[s]
        for a in range(A):
            g[i, a] += r[s, a]
    for i in range(N):
        for a in range(A):
            g[i, a] = unary[i, a] + g[i, a]


@njit(cache=True, nogil=True)
def _solve(unary, av, agents, tables, order, toff, soff, cfg, out, bufs):
    """One graph: ``unary, av [N, A]``, ``agents [L]``, ``tables [T]`` -> ``out [N]``."""
    iterations, _, _, _, _, anytime = cfg
    q, r, g, m, idx, act, best, active, count, work = bufs
    N, A = unary.shape
    K = order.shape[0]
    for k in range(K):
        # constant tables (e.g. zero padding) only send constant messages: skip them
        t0 = tables[toff[k]]
        active[k] = False
        for j in range(A ** order[k]):
            if tables[toff[k] + j] != t0:
                active[k] = True
                break
    for i in range(N):
        c = 0
        for a in range(A):
            c += av[i, a]
        count[i] = np.float32(c)
    r[:] = np.float32(0.0)
    g[:] = unary
    _argmax(g, av, act)
    best[:] = act
    best_v = _value64(unary, agents, tables, order, toff, soff, act) if anytime else 0.0
    for _ in range(iterations if K else 0):
        _to_factors(g, r, av, agents, count, cfg[4], q)
        _to_variables(tables, q, av, agents, order, toff, soff, active, count, cfg, r, m, idx, work)
        _beliefs(unary, r, agents, g)
        _argmax(g, av, act)
        if anytime:
            v = _value64(unary, agents, tables, order, toff, soff, act)
            if v > best_v:  # strict: the earliest of equal values is kept
                best_v = v
                best[:] = act
    out[:] = best if anytime else act


@njit(cache=True, nogil=True)
def _solve_range(lo, hi, unary, avail, agents, tables, meta, cfg, out):
    """Graphs ``lo..hi-1``; the work buffers are allocated once here, for all of them."""
    order, toff, soff = meta
    N, A = unary.shape[1], unary.shape[2]
    L = agents.shape[1]
    dmax = max(2, order.max()) if order.shape[0] else 2
    bufs = (
        np.empty((L, A), np.float32),  # q: variable -> factor
        np.empty((L, A), np.float32),  # r: factor -> variable
        np.empty((N, A), np.float32),  # g: beliefs
        np.empty((dmax, A), np.float32),  # m: one factor's max-marginals
        np.empty(dmax, np.int64),  # idx: odometer
        np.empty(N, np.int64),  # act
        np.empty(N, np.int64),  # best
        np.empty(order.shape[0], np.bool_),  # active: non-constant tables
        np.empty(N, np.float32),  # count: available actions per agent
        np.empty((4, A * A), np.float32),  # work: order-3 planes
    )
    for b in range(lo, hi):
        _solve(unary[b], avail[b], agents[b], tables[b], order, toff, soff, cfg, out[b], bufs)


@njit(cache=True, nogil=True)
def _run_serial(unary, avail, agents, tables, meta, cfg, out):
    _solve_range(0, unary.shape[0], unary, avail, agents, tables, meta, cfg, out)


@njit(cache=True, nogil=True, parallel=True)
def _run_parallel(unary, avail, agents, tables, meta, cfg, out, chunks):
    B = unary.shape[0]
    for c in prange(chunks):
        lo, hi = c * B // chunks, (c + 1) * B // chunks
        _solve_range(lo, hi, unary, avail, agents, tables, meta, cfg, out)


def max_plus_arrays(
    unary: np.ndarray,
    avail: np.ndarray,
    agents: np.ndarray,
    tables: np.ndarray,
    order: np.ndarray,
    n_actions: int,
    *,
    iterations: int = 4,
    damping: float = 0.0,
    normalize: bool = True,
    anytime: bool = True,
    parallel: bool = False,
) -> np.ndarray:
    """Max-plus actions ``int64 [B, N]`` from flat arrays (see the module docstring).

    ``unary float32 [B, N, A]``, ``avail bool [B, N, A]``, ``agents int64 [B, L]``,
    ``tables float32 [B, T]``, ``order int64 [K]``. ``parallel`` splits the batch over
    numba's threads (``numba.set_num_threads``); the result does not depend on it. It is
    opt-in because numba's default threading layer (workqueue) must not be entered from two
    Python threads at once.
    """
    order = np.ascontiguousarray(order, dtype=np.int64)
    sizes = n_actions**order
    toff = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    soff = np.concatenate([[0], np.cumsum(order)[:-1]]).astype(np.int64)
    B, N, _ = unary.shape
    if agents.shape[1] != order.sum() or tables.shape[1] != sizes.sum():
        raise ValueError("agents/tables: flat widths do not match the factor orders")
    # weights as float32, exactly as the torch reference rounds them
    cfg = (
        int(iterations),
        np.float32(1.0 - damping),
        np.float32(damping),
        bool(damping != 0.0),
        bool(normalize),
        bool(anytime),
    )
    out = np.empty((B, N), np.int64)
    args = (
        np.ascontiguousarray(unary, np.float32),
        np.ascontiguousarray(avail, np.bool_),
        np.ascontiguousarray(agents, np.int64),
        np.ascontiguousarray(tables, np.float32),
        (order, toff, soff),
        cfg,
        out,
    )
    if parallel and B > 1:
        _run_parallel(*args, min(B, numba.get_num_threads()))
    else:
        _run_serial(*args)
    return out


@njit(cache=True, nogil=True)
def merge_rows(tables, first):
    """In place: add ``tables[g, j]`` into ``tables[g, first[g, j]]`` and zero it, for every
    ``j`` with ``first[g, j] != j`` (``first[g, j] <= j``, so sums run in ascending j).
    ``tables [G, F, S]`` C-contiguous, ``first`` int64 ``[G, F]``."""
    G, F, S = tables.shape
    for g in range(G):
        for j in range(F):
            i = first[g, j]
            if i != j:
                for s in range(S):
                    tables[g, i, s] += tables[g, j, s]
                    tables[g, j, s] = 0.0


@njit(cache=True, nogil=True)
def dense_merged(cp, first, out):
    """Dense CP tables of order 2 or 3 with duplicate sets merged, in one pass:
    ``out[g, first[g, j]] += sum_k prod_s cp[g, j, s, k, a_s]``; rows ``j`` merged into an
    earlier one are zero. ``cp [G, F, d, K, A]``, ``first`` int64 ``[G, F]`` (``<= j``),
    ``out [G, F, A**d]`` (every row is written: no need to clear it)."""
    G, F, d, K, A = cp.shape
    S = A**d
    for g in range(G):
        for j in range(F):
            i = first[g, j]
            if i != j:
                for s in range(S):
                    out[g, j, s] = 0.0
            for k in range(K):
                fresh = i == j and k == 0
                for a in range(A):
                    x = cp[g, j, 0, k, a]
                    if d == 2:
                        for b in range(A):
                            v = x * cp[g, j, 1, k, b]
                            if fresh:
                                out[g, i, a * A + b] = v
                            else:
                                out[g, i, a * A + b] += v
                    else:
                        for b in range(A):
                            xy = x * cp[g, j, 1, k, b]
                            base = (a * A + b) * A
                            for c in range(A):
                                v = xy * cp[g, j, 2, k, c]
                                if fresh:
                                    out[g, i, base + c] = v
                                else:
                                    out[g, i, base + c] += v


def warmup(parallel: bool = False) -> None:
    """Compile (or load from cache) the kernel on a tiny graph."""
    A = 2
    unary = np.zeros((2, 3, A), np.float32)
    tables = np.arange(2 * (A**2 + A**3), dtype=np.float32).reshape(2, -1)
    agents = np.array([[0, 1, 0, 1, 2]] * 2, np.int64)
    max_plus_arrays(
        unary,
        np.ones_like(unary, np.bool_),
        agents,
        tables,
        np.array([2, 3], np.int64),
        A,
        damping=0.5,
        parallel=parallel,
    )
