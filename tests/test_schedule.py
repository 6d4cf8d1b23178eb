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


def test_late_switch_waits_for_the_floor_and_a_full_window_above_the_threshold():
    import math

    from ddfg.schedule import LateSwitch

    sw = LateSwitch(20.0, 3, floor=700)
    assert sw.shift == math.inf  # the late phase has not begun: the schedules wait
    assert not sw.observe(100, 30.0)  # the window is not full yet
    # above the threshold before the floor: counted in the window, no switch
    assert not any(sw.observe(s, 30.0) for s in (200, 300, 400))
    assert sw.start is None
    # the first evaluation past the floor: the window (30, 30, 0) averages exactly 20
    assert sw.observe(800, 0.0)
    assert sw.start == 800 and sw.shift == 100.0
    assert not sw.observe(900, 50.0) and sw.start == 800  # it fires once
    late = LateSwitch(20.0, 2, floor=700)
    for s, r in [(700, 5.0), (800, 19.0), (900, 20.0), (1000, 16.0), (1100, 30.0)]:
        late.observe(s, r)
    assert late.start == 1100 and late.shift == 400.0  # (16 + 30) / 2 >= 20 first there
    back = LateSwitch(20.0, 2, floor=700)
    back.load_state_dict(late.state_dict())
    assert (back.start, back.recent, back.shift) == (1100, late.recent, 400.0)
    off = LateSwitch(None, 3, floor=700)
    assert not off.observe(800, 1e9) and off.shift == 0.0 and off.start is None


def test_shift_for_is_what_the_actors_apply():
    import math

    from ddfg.schedule import shift_for

    assert shift_for(False, 900, 700) == 0.0  # no switch: fixed schedules
    assert shift_for(True, None, 700) == shift_for(True, -1, 700) == math.inf
    assert shift_for(True, 900, 700) == 200.0


def test_every_schedule_is_a_function_of_env_steps_and_the_published_state():
    import math

    from ddfg import config as C
    from ddfg import schedule as S

    keys = ["algo.explore_bias_std=2", "algo.explore_bias_anneal_start=1000"]
    keys += ["algo.explore_bias_anneal_steps=100", "algo.td_over_late_weight=3"]
    keys += ["algo.td_over_late_start=1000", "algo.late_switch_return=20"]
    a = C.load_config(None, keys).algo
    before, fired = {"late_start": -1.0}, {"late_start": 5000.0}
    assert S.late_shift(a, before) == S.late_shift(a, None) == math.inf
    assert S.late_shift(a, fired) == 4000.0
    assert S.epsilon(a, 0) == 1.0 and S.epsilon(a, 10**6) == 0.05
    assert S.explore_bias(a, 5000, before) == 2.0  # waits for the switch
    assert S.explore_bias(a, 5050, fired) == pytest.approx(1.0)  # halfway down from 5000
    assert S.explore_bias(a, 5100, fired) == 0.0
    assert S.td_over_weight(a, 10**6, before) != 3.0
    assert S.td_over_weight(a, 5000, fired) == 3.0
    assert S.learner_values(a, 5000, fired) == {"td_over_weight": 3.0}
    assert S.acting_values(a, 5050, fired) == pytest.approx(
        {"epsilon": S.epsilon(a, 5050), "explore_bias": 1.0}
    )
    fixed = C.load_config(None, keys[:-1]).algo  # no switch: the fixed steps
    assert S.explore_bias(fixed, 1050, before) == pytest.approx(1.0)
    assert S.td_over_weight(fixed, 1000) == 3.0
    assert S.learner_values(C.load_config(None, ["algo.name=vdn"]).algo, 0) == {}
    sw = S.LateSwitch(20.0, 1, floor=1000)
    assert sw.state == before and sw.observe(5000, 25.0) and sw.state == fired
