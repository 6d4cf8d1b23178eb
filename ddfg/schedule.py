"""Every schedule of a run, by global env steps: epsilon, the action-bias anneal
(``algo.explore_bias_*``), DDFG's TD weight (``algo.td_over_*``) and the late switch that
moves the late phase (``algo.late_switch_*``).

Each is a pure function of the settings (``cfg.algo``), the env steps and the run's
schedule state: a map of floats (today ``{"late_start": step, or -1 before it fires}``,
``LateSwitch.state``) that the learner owns and publishes with its weights. The learner
evaluates ``learner_values`` before each round and passes them to ``Algorithm.update``;
actors evaluate ``acting_values`` at their own count of the learner's env steps.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping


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

    @property
    def state(self) -> dict[str, float]:
        """The schedule state the learner publishes with its weights."""
        return {"late_start": -1.0 if self.start is None else float(self.start)}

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


# --- the schedules themselves: pure functions of (settings, env steps, schedule state) ---


def late_shift(a, state: Mapping[str, float] | None = None) -> float:
    """How far the late phase's fixed schedules move (``LateSwitch.shift``) for the
    settings ``a`` and the published schedule state."""
    start = None if not state else state.get("late_start")
    start = None if start is None or start < 0 else int(start)
    return shift_for(a.late_switch_return is not None, start, a.explore_bias_anneal_start)


def epsilon(a, env_steps: int) -> float:
    """Epsilon-greedy's epsilon: linear from epsilon_start to epsilon_finish."""
    return linear(a.epsilon_start, a.epsilon_finish, a.epsilon_anneal_steps)(env_steps)


def explore_bias(a, env_steps: float, state: Mapping[str, float] | None = None) -> float:
    """The action bias's std (``algo.explore_bias_std``): constant, or falling linearly to
    0 over explore_bias_anneal_steps from explore_bias_anneal_start, moved by the late
    switch (full until it fires)."""
    finish = 0.0 if a.explore_bias_anneal_steps > 0 else a.explore_bias_std
    f = linear(a.explore_bias_std, finish, a.explore_bias_anneal_steps, a.explore_bias_anneal_start)
    return f(env_steps - late_shift(a, state))


def td_over_weight(a, env_steps: int, state: Mapping[str, float] | None = None) -> float:
    """DDFG's weight of the TD errors where Q_tot lies above its target: td_over_weight
    annealed to td_over_weight_finish, then td_over_late_weight from td_over_late_start
    (moved by the late switch)."""
    late_steps = env_steps - late_shift(a, state)
    if a.td_over_late_weight is not None and late_steps >= a.td_over_late_start:
        return a.td_over_late_weight
    w1 = a.td_over_weight if a.td_over_weight_finish is None else a.td_over_weight_finish
    return linear(a.td_over_weight, w1, a.td_over_anneal_steps, a.td_over_anneal_start)(env_steps)


def learner_values(a, env_steps: int, state: Mapping[str, float] | None = None) -> dict:
    """The schedules an update reads, by name (those the family's settings have)."""
    out = {}
    if hasattr(a, "td_over_weight"):
        out["td_over_weight"] = td_over_weight(a, env_steps, state)
    return out


def acting_values(a, env_steps: int, state: Mapping[str, float] | None = None) -> dict:
    """The schedules exploration reads: ``epsilon`` and ``explore_bias`` (the bias std)."""
    return {"epsilon": epsilon(a, env_steps), "explore_bias": explore_bias(a, env_steps, state)}
