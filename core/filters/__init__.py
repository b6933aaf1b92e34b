"""Per-car particle filters over the hidden behaviour parameters (SPEC §6)."""

from lanechange.core.filters.belief import (
    AggressivenessBelief,
    Belief,
    BeliefKind,
    CarStats,
    FilterSettings,
    JointBelief,
    make_belief,
)

__all__ = [
    "AggressivenessBelief",
    "Belief",
    "BeliefKind",
    "CarStats",
    "FilterSettings",
    "JointBelief",
    "make_belief",
]
