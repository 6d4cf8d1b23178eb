"""Settings that several coordination-graph families share (the YAML keys under ``algo``).

Each family's own settings subclass one of these, or ``ddfg.settings.AlgoConfig`` directly,
in the family's module.
"""

from __future__ import annotations

from dataclasses import dataclass

from ddfg.settings import AlgoConfig


@dataclass
class CoordinationSettings(AlgoConfig):
    """Families with payoff heads over factors of agents (ddfg, dcg, sopcg, casec)."""

    cp_rank: int = 1
    """K: rank of the CP-decomposed factor heads."""

    def validate(self) -> None:
        super().validate()
        self.need(self.cp_rank >= 1, "cp_rank", "must be >= 1")


@dataclass
class MaxPlusSettings(CoordinationSettings):
    """Coordination-graph families that choose the joint action by max-plus."""

    maxplus_iterations: int = 4
    maxplus_damping: float = 0.0

    def validate(self) -> None:
        super().validate()
        self.need(self.maxplus_iterations >= 0, "maxplus_iterations", "must be >= 0")
        self.need(0 <= self.maxplus_damping < 1, "maxplus_damping", "must be in [0, 1)")
