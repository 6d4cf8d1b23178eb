"""experiments.probes.graph_preferences: which agents stand next to a live prey or another
agent."""

from __future__ import annotations

import numpy as np

from experiments.probes import graph_preferences


def test_neighbours_against_a_scene():
    # agents at (0,0), (1,1) (diagonal neighbours), (5,5), (9,9); prey at (5,6) live and
    # (9,8) captured: agent 2 is next to a live prey, agent 3 only to a captured one
    agents = np.array([[[0, 0], [1, 1], [5, 5], [9, 9]]])
    prey = np.array([[[5, 6], [9, 8]]])
    alive = np.array([[True, False]])
    by_prey, by_agent = graph_preferences.neighbours(agents, prey, alive)
    assert by_prey.tolist() == [[False, False, True, False]]
    assert by_agent.tolist() == [[True, True, False, False]]
