"""bench_update's stage trace is DDFG.update re-traced: it must train the same step, or its
stage times describe some other update (it once read a setting the algorithm had renamed,
and `make bench` failed)."""

from __future__ import annotations

import copy

import pytest
import torch

from bench.bench_update import UPDATE_STAGES, staged_update
from ddfg import config as C
from tests.algos.helpers import TINY, tiny_batch


@pytest.mark.parametrize("extra", [[], ["algo.td_over_weight=0.5"]])
def test_the_stage_trace_takes_the_same_step_as_update(extra):
    cfg = C.load_config(None, [*TINY, "algo.name=ddfg", *extra])
    torch.manual_seed(0)
    algo, batch = tiny_batch(cfg)
    batch.mask[0, 5:] = 0  # a short episode: max-plus runs on the bootstrapped rows only
    twin, before = copy.deepcopy(algo), copy.deepcopy(algo.net.state_dict())
    algo.update(batch)
    times = staged_update(twin, batch)
    assert list(times) == [name for name, _ in UPDATE_STAGES]
    assert all(t >= 0 for t in times.values())
    after = algo.net.state_dict()
    assert any(not torch.equal(after[k], before[k]) for k in after)  # a step was taken
    for name, q in twin.net.state_dict().items():
        torch.testing.assert_close(q, after[name], msg=name)
    for p, q in zip(algo.vheads.parameters(), twin.vheads.parameters(), strict=True):
        torch.testing.assert_close(q, p)


def test_a_changed_loss_weight_changes_the_step():
    """The comparison above can fail: the same trace under another TD weight lands elsewhere."""
    base = C.load_config(None, [*TINY, "algo.name=ddfg"])
    other = C.load_config(None, [*TINY, "algo.name=ddfg", "algo.td_over_weight=0.2"])
    torch.manual_seed(0)
    algo, batch = tiny_batch(base)
    twin = copy.deepcopy(algo)
    twin.cfg = other
    algo.update(batch)
    staged_update(twin, batch)
    diff = [
        not torch.allclose(p, q)
        for p, q in zip(algo.net.parameters(), twin.net.parameters(), strict=True)
    ]
    assert any(diff)
