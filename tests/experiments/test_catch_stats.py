"""experiments.probes.common.split_reward (what catch_stats and catch_persistence count
with): a step's team reward split into captures and failed catches."""

from __future__ import annotations

import numpy as np

from experiments.probes.common import split_reward


def test_split_reward_recovers_captures_and_failed_catches():
    caps = np.array([0, 1, 1, 0, 2, 2, 0])
    for penalty in (-1.0, -0.5, -1.5):
        fails = np.array([0, 0, 3, 2, 0, 3, 6])
        r = 10.0 * caps + penalty * fails
        c, f = split_reward(r, penalty)
        assert c.tolist() == caps.tolist() and f.tolist() == fails.tolist(), penalty
    c, f = split_reward(np.array([10.0, 0.0]), 0.0)  # p = 0: no failed catches
    assert c.tolist() == [1, 0] and f.tolist() == [0, 0]
