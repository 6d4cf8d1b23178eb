"""ddfg.schedule: linear schedules by env steps."""

from __future__ import annotations

import pytest

from ddfg.schedule import linear


def test_linear_holds_then_ramps_then_holds():
    f = linear(0.1, 1.0, 700_000, begin=300_000)
    assert f(0) == f(299_999) == 0.1
    assert f(650_000) == pytest.approx(0.55)
    assert f(1_000_000) == f(5_000_000) == 1.0
    g = linear(1.0, 0.05, 0)  # no anneal window: the finish from the start
    assert g(0) == g(10) == 0.05
