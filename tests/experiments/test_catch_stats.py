"""scripts/catch_stats.py: a step's team reward split into captures and failed catches."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

spec = importlib.util.spec_from_file_location(
    "catch_stats", Path(__file__).resolve().parent.parent / "scripts" / "catch_stats.py"
)
catch_stats = importlib.util.module_from_spec(spec)
spec.loader.exec_module(catch_stats)


def test_split_reward_recovers_captures_and_failed_catches():
    caps = np.array([0, 1, 1, 0, 2, 2, 0])
    for penalty in (-1.0, -0.5, -1.5):
        fails = np.array([0, 0, 3, 2, 0, 3, 6])
        r = 10.0 * caps + penalty * fails
        c, f = catch_stats.split_reward(r, penalty)
        assert c.tolist() == caps.tolist() and f.tolist() == fails.tolist(), penalty
    c, f = catch_stats.split_reward(np.array([10.0, 0.0]), 0.0)  # p = 0: no failed catches
    assert c.tolist() == [1, 0] and f.tolist() == [0, 0]
