"""Max-plus timings: the learner's batch (1,600 graphs) and the actor's (16 graphs).

Graphs: N=9 agents, A=6 actions, 25 dense order-3 factors each, 4 iterations, normalized,
anytime, all actions available (no rows skipped: the slowest case). ``run(report)`` records
``report(name, value, unit, note)``; ``python -m bench.bench_maxplus`` prints the figures.
"""

from __future__ import annotations

import statistics
import time

import numpy as np
import torch

from ddfg.method import _maxplus_kernel
from ddfg.method.maxplus import FactorGraph, max_plus

N, A, F, ITERATIONS = 9, 6, 25, 4


def workload(B: int, seed: int = 0) -> FactorGraph:
    """B random graphs of the benchmark shape (distinct agents per factor)."""
    g = torch.Generator().manual_seed(seed)
    agents = torch.rand(B * F, N, generator=g).argsort(-1)[:, :3].reshape(B, F, 3)
    return FactorGraph(
        unary=torch.randn(B, N, A, generator=g),
        agents={3: agents},
        tables={3: torch.randn(B, F, A, A, A, generator=g)},
    )


def _ms(fn, reps: int) -> tuple[float, float]:
    """(median, min) wall time of ``fn()`` in milliseconds."""
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times), min(times)


def _flat(graph: FactorGraph):
    B = graph.unary.shape[0]
    return (
        graph.unary.numpy(),
        np.ones((B, N, A), np.bool_),
        graph.agents[3].reshape(B, -1).numpy(),
        graph.tables[3].reshape(B, -1).numpy(),
        np.full(F, 3),
        A,
    )


def run(report) -> None:
    import numba

    torch_threads, numba_threads = torch.get_num_threads(), numba.get_num_threads()
    try:
        t = time.perf_counter()
        _maxplus_kernel.warmup()
        report(
            "maxplus.compile.serial",
            time.perf_counter() - t,
            "s",
            "first call: numba compile, or load from the on-disk cache",
        )
        torch.set_num_threads(1)
        numba.set_num_threads(1)

        learner = workload(1600)
        shape = f"1600 graphs, N={N}, A={A}, F3={F}, {ITERATIONS} it"
        a_numba = max_plus(learner, ITERATIONS, backend="numba")[0]
        a_torch = max_plus(learner, ITERATIONS, backend="torch")[0]
        report(
            "maxplus.learner.backends_agree",
            float((a_numba == a_torch).all(-1).float().mean()),
            "fraction",
            shape,
        )
        for backend, reps in [("torch", 3), ("numba", 7)]:
            med, best = _ms(lambda b=backend: max_plus(learner, ITERATIONS, backend=b), reps)
            report(f"maxplus.learner.{backend}_1t", med, "ms", f"{shape}; min {best:.1f} ms")
        flat = _flat(learner)
        med, best = _ms(lambda: _maxplus_kernel.max_plus_arrays(*flat), 7)
        report(
            "maxplus.learner.kernel_1t",
            med,
            "ms",
            f"kernel alone, no conversion/evaluate; min {best:.1f} ms",
        )

        if numba.config.NUMBA_NUM_THREADS >= 2:
            t = time.perf_counter()
            _maxplus_kernel.warmup(parallel=True)
            report(
                "maxplus.compile.parallel",
                time.perf_counter() - t,
                "s",
                "first call of the prange kernel",
            )
            numba.set_num_threads(2)
            med, best = _ms(lambda: _maxplus_kernel.max_plus_arrays(*flat, parallel=True), 7)
            report(
                "maxplus.learner.kernel_2t",
                med,
                "ms",
                f"prange over the batch (opt-in, kernel API); min {best:.1f} ms",
            )
            numba.set_num_threads(1)

        actor = workload(16, seed=1)
        for backend, reps in [("torch", 50), ("numba", 300)]:
            med, best = _ms(lambda b=backend: max_plus(actor, ITERATIONS, backend=b), reps)
            report(
                f"maxplus.actor.{backend}_1t",
                med,
                "ms",
                f"16 graphs, whole max_plus call; min {best:.3f} ms",
            )
    finally:
        torch.set_num_threads(torch_threads)
        numba.set_num_threads(numba_threads)


if __name__ == "__main__":
    run(lambda name, value, unit, note="": print(f"{name:34s} {value:10.3f} {unit:9s} {note}"))
