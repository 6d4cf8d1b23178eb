"""Schedules by global env steps: pure functions of the step count."""

from __future__ import annotations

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
