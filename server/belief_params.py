"""Belief per parameter (SPEC §6): each car's weighted particle histogram of every one of the 8 IDM/MOBIL parameters
(and of the aggressiveness), over that parameter's range of the planner's Θ, next to the true value.

Everything about the particles comes from the belief protocol (core.filters.Belief, issue 12 item 2): whether the
slot tracks the car (``tracks``), the histograms (``histogram`` over ``HISTOGRAM_PARAMS``) and the posterior means
(``car_stats``), so this payload and the belief's own summaries cannot disagree.
"""

from __future__ import annotations

from typing import Any

from lanechange.core import params as P
from lanechange.core.copula import aggressiveness
from lanechange.core.filters import Belief
from lanechange.core.filters.belief import HISTOGRAM_PARAMS
from lanechange.core.state import State

NO_BELIEF = "this planner keeps no belief"
NOT_TRACKED = "no particles yet: the car just entered (its belief is the prior)"


def car_parameters(belief: Belief | None, state: State, c: int, bins: int) -> dict[str, Any]:
    """Per parameter of car slot c: the histogram, the posterior mean and the true value; `tracked` is False (and
    `reason` says why) for a car the filter has no particles for yet, e.g. one that just entered."""
    out: dict[str, Any] = {"slot": int(c), "id": int(state.ids[c]), "tracked": False, "parameters": []}
    if belief is None:
        out["reason"] = NO_BELIEF
        return out
    stats = belief.car_stats(c) if belief.tracks(c, int(state.ids[c])) else None
    if stats is None:
        out["reason"] = NOT_TRACKED
        return out
    out["tracked"] = True
    true_theta = state.theta[c]
    # Means and true values on the scale of the histograms: the aggressiveness over the planner's Θ.
    mean = {**dict(zip(P.THETA_NAMES, stats.mean_theta, strict=True)), "aggressiveness": stats.mean_aggressiveness}
    true = {
        **dict(zip(P.THETA_NAMES, true_theta, strict=True)),
        "aggressiveness": aggressiveness(true_theta, belief.settings),
    }
    for param, (counts, edges) in belief.histograms(c, bins, HISTOGRAM_PARAMS).items():
        out["parameters"].append(
            {
                "name": param,
                "edges": edges.tolist(),
                "weights": counts.tolist(),
                "mean": float(mean[param]),
                "true": float(true[param]),
            }
        )
    return out
