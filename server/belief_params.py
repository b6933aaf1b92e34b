"""Belief per parameter (SPEC §6): each car's weighted particle histogram of every one of the 8 IDM/MOBIL parameters
(and of the aggressiveness), over that parameter's range of the planner's Θ, next to the true value.

:func:`histogram` is the belief protocol's ``histogram(c, param, bins)`` (core.filters, issue 12 item 2) with the
API's errors; the particle values come from the protocol too (``car_aggressiveness``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from core import params as P
from core.copula import theta_to_u
from core.state import State

AGGRESSIVENESS = "aggressiveness"
PARAMETERS = (*P.THETA_NAMES, AGGRESSIVENESS)


def _weights(belief: Any, c: int) -> np.ndarray | None:
    """Car slot c's normalised particle weights, None when the filter holds nothing usable for it."""
    w = np.asarray(belief.weights[c], dtype=np.float64)
    total = float(w.sum())
    if not np.isfinite(total) or total <= 0.0:
        return None
    return w / total


def _values(belief: Any, c: int, param: str) -> np.ndarray:
    """Each particle's value of `param` for car slot c."""
    if param == AGGRESSIVENESS:
        return np.asarray(belief.car_aggressiveness(c), dtype=np.float64)
    return np.asarray(belief.theta[c][:, P.THETA_NAMES.index(param)], dtype=np.float64)


def histogram(belief: Any, c: int, param: str, bins: int) -> tuple[np.ndarray, np.ndarray]:
    """(counts, edges): the weighted histogram of `param` over car slot c's particles (weights sum to 1).

    ValueError for an unknown parameter; LookupError when the filter does not track slot c."""
    if param not in PARAMETERS:
        raise ValueError(f"param: unknown parameter {param!r}; choose from {', '.join(PARAMETERS)}")
    if _weights(belief, c) is None or not belief.tracks(c):
        raise LookupError(c)
    return belief.histogram(c, param, bins)


def car_parameters(belief: Any, state: State, c: int, bins: int) -> dict[str, Any]:
    """Per parameter of car slot c: the histogram, the posterior mean and the true value; `tracked` is False (and
    `reason` says why) for a car the filter has no particles for yet, e.g. one that just entered."""
    true_theta = state.theta[c]
    true_u = theta_to_u(true_theta, belief.settings) if belief is not None else None
    out: dict[str, Any] = {"slot": int(c), "id": int(state.ids[c]), "tracked": False, "parameters": []}
    ids = None if belief is None else getattr(belief, "ids", None)
    if ids is None or c >= len(ids) or int(ids[c]) != int(state.ids[c]) or _weights(belief, c) is None:
        out["reason"] = (
            "no particles yet: the car just entered (its belief is the prior)"
            if belief is not None
            else ("this planner keeps no belief")
        )
        return out
    out["tracked"] = True
    w = _weights(belief, c)
    for param in PARAMETERS:
        counts, edges = histogram(belief, c, param, bins)
        if param == AGGRESSIVENESS:
            true = float(np.mean(true_u))
        else:
            true = float(true_theta[P.THETA_NAMES.index(param)])
        out["parameters"].append(
            {
                "name": param,
                "edges": edges.tolist(),
                "weights": counts.tolist(),
                "mean": float(w @ _values(belief, c, param)),
                "true": true,
            }
        )
    return out
