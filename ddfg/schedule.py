"""Schedules by global env steps: pure functions of the step count."""

from __future__ import annotations

import math
from collections.abc import Callable


def linear(
    start: float, finish: float, anneal_steps: int, begin: int = 0
) -> Callable[[int], float]:
    """``start`` until env step ``begin``, then linear to ``finish`` over ``anneal_steps``
    env steps, then ``finish`` (``anneal_steps = 0``: a step at ``begin``)."""

    def value(env_steps: int) -> float:
        if env_steps < begin:
            return start
        if env_steps >= begin + anneal_steps:
            return finish
        return start + (env_steps - begin) / anneal_steps * (finish - start)

    return value


def as_schedule(x: Callable[[int], float] | float) -> Callable[[int], float]:
    """``x`` itself when it is a schedule, else the constant schedule ``x``."""
    if callable(x):
        return x
    value = float(x)
    return lambda _env_steps: value


class LateSwitch:
    """When a run's late phase begins (``algo.late_switch_return``): the fixed schedules that
    start at ``floor`` (explore_bias's anneal, DDFG's late TD weight) move by ``shift`` env
    steps. Without a threshold they do not move (shift 0). With one they wait (shift inf)
    for the first evaluation at or after ``floor`` at which the mean greedy test return of
    the last ``evals`` evaluations is at least ``threshold``; from then on the phase counts
    from that evaluation's env step (shift = start - floor). The learner owns it and
    publishes ``start`` with its weights; actors apply the same shift (``shift_for``)."""

    def __init__(self, threshold: float | None, evals: int, floor: int):
        self.threshold, self.evals, self.floor = threshold, int(evals), int(floor)
        self.start: int | None = None
        self.recent: list[float] = []

    def observe(self, env_steps: int, test_return: float) -> bool:
        """Note one evaluation (at ``env_steps``); True when it starts the late phase."""
        if self.threshold is None or self.start is not None:
            return False
        self.recent = (self.recent + [float(test_return)])[-self.evals :]
        full = len(self.recent) == self.evals
        if env_steps >= self.floor and full and sum(self.recent) / self.evals >= self.threshold:
            self.start = int(env_steps)
            return True
        return False

    @property
    def shift(self) -> float:
        return shift_for(self.threshold is not None, self.start, self.floor)

    def state_dict(self) -> dict:
        return {"start": -1 if self.start is None else self.start, "recent": list(self.recent)}

    def load_state_dict(self, s: dict) -> None:
        self.start = None if int(s["start"]) < 0 else int(s["start"])
        self.recent = [float(x) for x in s["recent"]]


def shift_for(switched: bool, start: int | None, floor: int) -> float:
    """``LateSwitch.shift`` from its published parts: 0 without a switch, inf until it
    fires (``start`` None or < 0), then ``start - floor``."""
    if not switched:
        return 0.0
    if start is None or start < 0:
        return math.inf
    return float(start - floor)
