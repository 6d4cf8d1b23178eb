"""Max-plus (ddfg.method.maxplus): exactness on acyclic graphs, anytime, masks, padding, backends.

Graphs are built as plain numpy "specs" (unary [N, A], a list of (agents, table) factors,
avail [N, A]) and compared with a brute-force enumeration of all joint actions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
import torch

from ddfg.method import _maxplus_kernel
from ddfg.method.maxplus import FactorGraph, evaluate, max_plus

BACKENDS = ["torch", "numba"]


@dataclass
class Spec:
    unary: np.ndarray  # float32 [N, A]
    factors: list[tuple[tuple[int, ...], np.ndarray]]  # (distinct agents, table (A,)*d)
    avail: np.ndarray  # bool [N, A]


def random_avail(rng, N, A, p=0.7):
    avail = rng.random((N, A)) < p
    avail[np.arange(N), rng.integers(0, A, N)] = True  # at least one action per agent
    return avail


def random_forest(rng, N, A) -> Spec:
    """Acyclic factor graph: each factor (order 2 or 3) joins agents of distinct components;
    order-1 factors are folded into the unary."""
    unary = rng.normal(size=(N, A))
    for _ in range(rng.integers(0, N + 1)):
        unary[rng.integers(N)] += rng.normal(size=A)
    comp = list(range(N))
    factors = []
    for _ in range(rng.integers(0, 2 * N)):
        d = int(rng.choice([2, 3]))
        roots = sorted(set(comp))
        if len(roots) < d:
            continue
        picked = rng.choice(roots, d, replace=False)
        agents = [int(rng.choice([i for i in range(N) if comp[i] == r])) for r in picked]
        factors.append((tuple(agents), rng.normal(size=(A,) * d).astype(np.float32)))
        comp = [picked[0] if c in picked else c for c in comp]
    return Spec(unary.astype(np.float32), factors, random_avail(rng, N, A))


def random_loopy(rng, N, A, orders=(2, 3), avail_p=0.8, unary_scale=0.5) -> Spec:
    """Random factors on random distinct agents: many cycles."""
    factors = []
    for d in orders:
        for _ in range(rng.integers(max(1, N // 2), N + 1) if d < 4 else 2):
            agents = tuple(int(i) for i in rng.choice(N, d, replace=False))
            factors.append((agents, rng.normal(size=(A,) * d).astype(np.float32)))
    order = rng.permutation(len(factors))
    return Spec(
        (unary_scale * rng.normal(size=(N, A))).astype(np.float32),
        [factors[i] for i in order],
        random_avail(rng, N, A, avail_p),
    )


def batch(specs: list[Spec], pad_rng=None, extra_pad=0) -> FactorGraph:
    """Batch specs of equal N, A; shorter factor lists are padded with all-zero tables (at
    random positions on random distinct agents when ``pad_rng`` is given)."""
    N, A = specs[0].unary.shape
    orders = sorted({len(ag) for s in specs for ag, _ in s.factors})
    agents, tables = {}, {}
    for d in orders:
        rows = [[(ag, t) for ag, t in s.factors if len(ag) == d] for s in specs]
        F = max(len(r) for r in rows) + extra_pad
        ag_b, tb_b = [], []
        for r in rows:
            r = list(r)
            while len(r) < F:
                ag = (
                    tuple(range(d))
                    if pad_rng is None
                    else tuple(int(i) for i in pad_rng.choice(N, d, replace=False))
                )
                pos = len(r) if pad_rng is None else int(pad_rng.integers(0, len(r) + 1))
                r.insert(pos, (ag, np.zeros((A,) * d, np.float32)))
            ag_b.append([ag for ag, _ in r])
            tb_b.append(np.stack([t for _, t in r]))
        agents[d] = torch.tensor(ag_b, dtype=torch.long)
        tables[d] = torch.from_numpy(np.stack(tb_b))
    return FactorGraph(
        unary=torch.from_numpy(np.stack([s.unary for s in specs])),
        agents=agents,
        tables=tables,
        avail=torch.from_numpy(np.stack([s.avail for s in specs])),
    )


def joint_values(spec: Spec):
    """All available joint actions ``[K, N]`` and their values (float64)."""
    N, A = spec.unary.shape
    U = np.indices((A,) * N).reshape(N, -1).T
    U = U[spec.avail[np.arange(N), U].all(1)]
    v = spec.unary.astype(np.float64)[np.arange(N), U].sum(1)
    for ag, t in spec.factors:
        v += t.astype(np.float64)[tuple(U[:, i] for i in ag)]
    return U, v


def python_value(spec: Spec, u) -> float:
    total = sum(float(spec.unary[i, u[i]]) for i in range(len(u)))
    return total + sum(float(t[tuple(u[i] for i in ag)]) for ag, t in spec.factors)


def is_exact(value: float, best: float) -> bool:
    return abs(value - best) <= 1e-4 * max(1.0, abs(best))


# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("backend", BACKENDS)
def test_acyclic_graphs_are_solved_exactly(backend):
    rng = np.random.default_rng(0)
    for _ in range(220):
        N, A = int(rng.integers(2, 7)), int(rng.integers(2, 5))
        spec = random_forest(rng, N, A)
        graph = batch([spec])
        best = joint_values(spec)[1].max()
        for anytime in (True, False):  # converged messages stay exact, not only the best
            actions, value = max_plus(graph, iterations=N + 1, anytime=anytime, backend=backend)
            assert is_exact(float(value[0]), best), (spec, anytime)
            assert is_exact(python_value(spec, actions[0].tolist()), best)


@pytest.mark.parametrize("backend", BACKENDS)
def test_no_factors_or_no_iterations_is_the_masked_unary_argmax(backend):
    rng = np.random.default_rng(1)
    specs = [random_loopy(rng, 6, 4, avail_p=0.5) for _ in range(16)]
    graph = batch(specs)
    expected = torch.where(graph.avail, graph.unary, -torch.inf).argmax(-1)
    bare = FactorGraph(graph.unary, {}, {}, graph.avail)
    empty = FactorGraph(
        graph.unary,
        {2: torch.zeros(16, 0, 2, dtype=torch.long)},
        {2: torch.zeros(16, 0, 4, 4)},
        graph.avail,
    )
    for g, iterations in [(bare, 4), (empty, 4), (graph, 0)]:
        actions, value = max_plus(g, iterations=iterations, backend=backend)
        assert torch.equal(actions, expected)
        assert torch.allclose(value, evaluate(g, expected))
    assert not torch.equal(max_plus(graph, iterations=4, backend=backend)[0], expected)


@pytest.mark.parametrize("backend", BACKENDS)
def test_anytime_value_never_below_earlier_iterations(backend):
    rng = np.random.default_rng(2)
    specs = [random_loopy(rng, 7, 4) for _ in range(64)]
    graph = batch(specs, pad_rng=rng)
    unary_argmax = torch.where(graph.avail, graph.unary, -torch.inf).argmax(-1)
    base = evaluate(graph, unary_argmax)
    first = max_plus(graph, iterations=1, backend=backend)[1]
    improved = 0
    for k in (2, 4, 8, 16):
        value = max_plus(graph, iterations=k, backend=backend)[1]
        last = max_plus(graph, iterations=k, anytime=False, backend=backend)[1]
        assert (value >= first).all() and (value >= base).all() and (value >= last).all()
        improved += int((value > first).sum())
    assert improved > 0  # more iterations do help somewhere


def test_evaluate_matches_a_python_sum_and_is_differentiable():
    rng = np.random.default_rng(3)
    specs = [random_loopy(rng, 6, 3, orders=(2, 3, 4)) for _ in range(8)]
    graph = batch(specs, pad_rng=rng)
    actions = torch.from_numpy(rng.integers(0, 3, (8, 6)))
    value = evaluate(graph, actions)
    for b, spec in enumerate(specs):
        assert value[b].item() == pytest.approx(python_value(spec, actions[b].tolist()), abs=1e-5)
    # gradients: one-hot at the selected entries
    unary = graph.unary.clone().requires_grad_()
    tables = {d: t.clone().requires_grad_() for d, t in graph.tables.items()}
    evaluate(FactorGraph(unary, graph.agents, tables), actions).sum().backward()
    assert torch.equal(unary.grad, torch.nn.functional.one_hot(actions, 3).float())
    for d, t in tables.items():
        assert t.grad.sum().item() == t.shape[0] * t.shape[1]
        lin = torch.zeros(t.shape[:2], dtype=torch.long)
        for k in range(d):
            lin = lin * 3 + actions.gather(1, graph.agents[d][..., k])
        assert (t.grad.flatten(2).gather(2, lin.unsqueeze(-1)) == 1).all()
    with pytest.raises(ValueError, match="actions"):
        evaluate(graph, actions[:, :5])


@pytest.mark.parametrize("backend", BACKENDS)
def test_unavailable_actions_are_never_chosen(backend):
    rng = np.random.default_rng(4)
    for _ in range(4):
        specs = [random_loopy(rng, 7, 5, avail_p=0.4) for _ in range(32)]
        for s in specs:  # make unavailable actions very tempting
            s.unary[~s.avail] = 50.0
            for ag, t in s.factors:  # any slot unavailable -> a large table entry
                shape = [1] * len(ag)
                bad = (
                    sum(
                        (~s.avail[i]).reshape(shape[:k] + [-1] + shape[k + 1 :])
                        for k, i in enumerate(ag)
                    )
                    > 0
                )
                t[bad] = 100.0
        graph = batch(specs, pad_rng=rng)
        for iterations, damping, normalize in [(1, 0.0, True), (6, 0.3, True), (6, 0.0, False)]:
            actions, value = max_plus(
                graph, iterations=iterations, damping=damping, normalize=normalize, backend=backend
            )
            assert graph.avail.gather(2, actions.unsqueeze(-1)).all()
            assert torch.isfinite(value).all()


@pytest.mark.parametrize("backend", BACKENDS)
def test_zero_padded_factors_change_nothing(backend):
    rng = np.random.default_rng(5)
    for orders in [(2,), (3,), (2, 3)]:
        specs = [random_loopy(rng, 6, 4, orders=orders) for _ in range(24)]
        for s in specs[::3]:  # uneven factor counts, some graphs with no factors at all
            s.factors = s.factors[: int(rng.integers(0, len(s.factors)))]
        single = [max_plus(batch([s]), backend=backend) for s in specs]
        for kw in [dict(), dict(extra_pad=3), dict(pad_rng=rng, extra_pad=2)]:
            actions, value = max_plus(batch(specs, **kw), backend=backend)
            for b in range(len(specs)):
                assert torch.equal(actions[b], single[b][0][0]), (orders, kw, b)
                assert value[b].item() == pytest.approx(single[b][1][0].item(), abs=1e-5)
    # a whole order of padding, absent from the graph itself
    spec = random_loopy(rng, 6, 4, orders=(2,))
    graph = batch([spec])
    padded = FactorGraph(
        graph.unary,
        {**graph.agents, 3: torch.tensor([[[5, 1, 3]]])},
        {**graph.tables, 3: torch.zeros(1, 1, 4, 4, 4)},
        graph.avail,
    )
    assert torch.equal(max_plus(padded, backend=backend)[0], max_plus(graph)[0])


def test_backends_agree():
    rng = np.random.default_rng(6)
    cases = [
        dict(),
        dict(damping=0.5),
        dict(normalize=False),
        dict(anytime=False),
        dict(iterations=12, damping=0.2, normalize=False),
        dict(iterations=1),
    ]
    n, mismatched = 0, 0
    for N, A, orders in [(5, 3, (2, 3, 4)), (8, 5, (2, 3)), (9, 6, (3,)), (4, 2, (2,))]:
        specs = [random_loopy(rng, N, A, orders=orders, avail_p=0.75) for _ in range(48)]
        graph = batch(specs, pad_rng=rng)
        for kw in cases:
            a_t, v_t = max_plus(graph, backend="torch", **kw)
            a_n, v_n = max_plus(graph, backend="numba", **kw)
            n += len(specs)
            mismatched += int((a_t != a_n).any(-1).sum())
            assert torch.allclose(v_t, v_n, atol=1e-5)
    assert mismatched == 0, f"{mismatched} of {n} graphs differ"
    assert torch.equal(max_plus(graph, backend="auto")[0], max_plus(graph, backend="torch")[0])


def test_parallel_kernel_matches_serial():
    rng = np.random.default_rng(7)
    B, N, A, F = 37, 9, 6, 10
    unary = rng.normal(size=(B, N, A)).astype(np.float32)
    avail = np.stack([random_avail(rng, N, A) for _ in range(B)])
    agents = np.stack(
        [np.concatenate([rng.choice(N, 3, replace=False) for _ in range(F)]) for _ in range(B)]
    )
    tables = rng.normal(size=(B, F * A**3)).astype(np.float32)
    order = np.full(F, 3)
    serial = _maxplus_kernel.max_plus_arrays(unary, avail, agents, tables, order, A)
    parallel = _maxplus_kernel.max_plus_arrays(
        unary, avail, agents, tables, order, A, parallel=True
    )
    assert np.array_equal(serial, parallel)


def random_cyclic(rng, N, A) -> Spec:
    """N factors (each of order 2 or 3, on random distinct agents): several cycles each."""
    factors = []
    for _ in range(N):
        agents = tuple(int(i) for i in rng.choice(N, int(rng.choice([2, 3])), replace=False))
        factors.append((agents, rng.normal(size=(A,) * len(agents)).astype(np.float32)))
    return Spec(rng.normal(size=(N, A)).astype(np.float32), factors, random_avail(rng, N, A))


def test_loopy_graphs_are_mostly_solved(record_property, capsys):
    """Fraction of random loopy graphs where max-plus finds the optimum (printed, recorded).

    "cyclic": N factors per graph; asserted > 0.5 with anytime. "dense": about 1.5 N factors
    and a weaker unary (``random_loopy``), reported only: max-plus is far from exact there.
    """
    for kind, make in [("cyclic", random_cyclic), ("dense", random_loopy)]:
        rng = np.random.default_rng(8)
        specs = [make(rng, int(rng.integers(5, 9)), int(rng.integers(3, 6))) for _ in range(100)]
        best = [joint_values(s)[1].max() for s in specs]
        for iterations in (4, 8):
            for anytime in (True, False):
                exact = float(
                    np.mean(
                        [
                            is_exact(
                                float(
                                    max_plus(batch([s]), iterations=iterations, anytime=anytime)[1][
                                        0
                                    ]
                                ),
                                b,
                            )
                            for s, b in zip(specs, best)
                        ]
                    )
                )
                name = f"loopy_{kind}_exact_it{iterations}_{'anytime' if anytime else 'last'}"
                record_property(name, exact)
                with capsys.disabled():  # shown in the test output even under -q
                    print(f"\n[max-plus exactness] {name} = {exact:.2f}", end="")
                if kind == "cyclic" and anytime:
                    assert exact > 0.5, name


@pytest.mark.parametrize("backend", BACKENDS)
def test_damping_stays_finite(backend):
    rng = np.random.default_rng(9)
    graph = batch([random_loopy(rng, 8, 5) for _ in range(16)], pad_rng=rng)
    for damping in (0.1, 0.5, 0.9):
        for normalize in (True, False):
            actions, value = max_plus(
                graph, iterations=40, damping=damping, normalize=normalize, backend=backend
            )
            assert torch.isfinite(value).all()
            assert graph.avail.gather(2, actions.unsqueeze(-1)).all()


def _graph(**over):
    B, N, A = 2, 4, 3
    kw = dict(
        unary=torch.zeros(B, N, A),
        agents={2: torch.tensor([[[0, 1]], [[2, 3]]])},
        tables={2: torch.zeros(B, 1, A, A)},
        avail=None,
    )
    kw.update(over)
    return kw


@pytest.mark.parametrize(
    "over, field",
    [
        (dict(unary=torch.zeros(2, 4)), "unary"),
        (dict(unary=torch.zeros(2, 4, 3, dtype=torch.long)), "unary"),
        (dict(tables={3: torch.zeros(2, 1, 3, 3, 3)}), "agents / FactorGraph.tables"),
        (
            dict(
                agents={1: torch.zeros(2, 1, 1, dtype=torch.long)}, tables={1: torch.zeros(2, 1, 3)}
            ),
            "agents",
        ),
        (dict(agents={2: torch.tensor([[[0, 1]], [[2, 3]]], dtype=torch.int32)}), r"agents\[2\]"),
        (dict(agents={2: torch.tensor([[[0, 1, 2]], [[2, 3, 1]]])}), r"agents\[2\]"),
        (dict(agents={2: torch.tensor([[[0, 1]]])}), r"agents\[2\]"),
        (dict(agents={2: torch.tensor([[[0, 4]], [[2, 3]]])}), r"agents\[2\]"),
        (dict(agents={2: torch.tensor([[[1, 1]], [[2, 3]]])}), r"agents\[2\]"),
        (dict(tables={2: torch.zeros(2, 1, 3, 4)}), r"tables\[2\]"),
        (dict(tables={2: torch.zeros(2, 2, 3, 3)}), r"tables\[2\]"),
        (dict(avail=torch.ones(2, 4, 2, dtype=torch.bool)), "avail"),
        (dict(avail=torch.ones(2, 4, 3)), "avail"),
        (
            dict(
                avail=torch.ones(2, 4, 3, dtype=torch.bool).index_fill(
                    2, torch.tensor([0, 1, 2]), False
                )
            ),
            "avail",
        ),
    ],
)
def test_validation_names_the_field(over, field):
    with pytest.raises(ValueError, match=f"FactorGraph.{field}"):
        FactorGraph(**_graph(**over))


def test_max_plus_argument_validation():
    graph = FactorGraph(**_graph())
    for kw, field in [
        (dict(iterations=-1), "iterations"),
        (dict(iterations=2.0), "iterations"),
        (dict(damping=1.0), "damping"),
        (dict(damping=-0.1), "damping"),
        (dict(backend="cuda"), "backend"),
    ]:
        with pytest.raises(ValueError, match=field):
            max_plus(graph, **kw)


def test_value_is_the_exact_detached_joint_value():
    rng = np.random.default_rng(10)
    specs = [random_loopy(rng, 6, 4) for _ in range(8)]
    graph = batch(specs)
    tables = {d: t.clone().requires_grad_() for d, t in graph.tables.items()}
    graph = FactorGraph(graph.unary, graph.agents, tables, graph.avail)
    actions, value = max_plus(graph)
    assert actions.dtype == torch.long and actions.shape == (8, 6)
    assert not value.requires_grad
    assert torch.equal(value, evaluate(graph, actions).detach())
