"""Per-car particle filters over the hidden behaviour parameters (SPEC §6)."""

from core.filters.belief import Belief, FilterSettings, make_belief

__all__ = ["Belief", "FilterSettings", "make_belief"]
