"""The Gymnasium environment's two observation types (core.gym_env's ``observation`` argument, issue 18 item 2).

- ``"absolute"`` (the default): the physical state as the planners see it (SPEC §6), one row per slot (slot 0 the
  ego), columns ``x, y, v, ydot, present`` in the world's units; an empty slot is all zeros.
- ``"kinematics"``: highway-env's "Kinematics" convention (``absolute=False, normalize=True, clip=True``): columns
  ``presence, x, y, vx, vy``, presence first; row 0 the ego, then the other cars sorted by distance to the ego
  (``|Δx|``, ties by ``|Δy|``), then empty rows of zeros.  The other cars' features are relative to the ego and
  scaled: ``Δx / scene_length``, ``Δy / (n_lanes - 1)``, ``Δv / SPEED_SCALE``, ``ydot / ydot_lc``.  The ego's row
  is its own: ``x = 0`` (the origin), ``y = (y - 1) / (n_lanes - 1)`` (0 in lane 1, 1 in lane ``n_lanes``; the
  target lane is the last), ``vx = v / SPEED_SCALE``, ``vy = ydot / ydot_lc``.  Every feature is clipped into the
  Box, whose bounds are true: presence in [0, 1], the others in [-1, 1].

Both are functions of the physical state only: the hidden behaviour parameters never enter an observation.

The ``observation`` argument also takes highway-env's form, a dict with a ``"type"`` (issue 30 item 4):
``{"type": "Kinematics"}`` is ``"kinematics"`` and ``{"type": "Absolute"}`` is ``"absolute"`` (the type's case is
ignored).  Of highway-env's other Kinematics keys, those that describe this observation are accepted when they say
what it is (``features``, ``vehicles_count``, ``absolute``, ``order``, ``normalize``, ``clip``: KINEMATICS_CONFIG);
any other key or value is refused naming it, since this env does not offer it.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from lanechange.core import params as P
from lanechange.core.bounds import ConfigError, short_repr
from lanechange.core.settings import ModelSettings
from lanechange.core.state import State

OBSERVATIONS = ("absolute", "kinematics")
ABSOLUTE_FIELDS = ("x", "y", "v", "ydot", "present")
KINEMATICS_FIELDS = ("presence", "x", "y", "vx", "vy")  # highway-env's default Kinematics features, in its order
SPEED_SCALE = 2.0 * float(P.AGGRESSIVE[P.V0])
"""m/s mapped to 1 in the kinematics observation: twice the nominal Θ's largest desired speed (highway-env scales
vx by twice its largest speed).  A constant, not the world's expanded Θ, so the same scene gives the same
observation in every world of a domain-robustness study (SPEC §8)."""


TYPE_KEY = "type"
"""The key of highway-env's observation dict that names the observation type."""


def kinematics_config(capacity: int) -> dict[str, object]:
    """highway-env's Kinematics keys (besides ``type``) with the value this env's kinematics observation has."""
    return {
        "features": list(KINEMATICS_FIELDS),
        "vehicles_count": capacity,
        "absolute": False,
        "order": "sorted",
        "normalize": True,
        "clip": True,
    }


def observation_kind(value: object, capacity: int) -> str:
    """The observation type (one of OBSERVATIONS) that the ``observation`` argument `value` names: a name, or
    highway-env's ``{"type": ...}`` dict (module docstring); ConfigError naming ``observation`` (or its key)."""
    if isinstance(value, str) and value in OBSERVATIONS:
        return value
    if not isinstance(value, dict):
        choices = ", ".join(map(repr, OBSERVATIONS))
        raise ConfigError(
            "observation", f"must be one of {choices} or a dict like {{'type': 'Kinematics'}}, got {short_repr(value)}"
        )
    kind = value.get(TYPE_KEY)
    if not isinstance(kind, str) or kind.lower() not in OBSERVATIONS:
        names = ", ".join(repr(k.capitalize()) for k in OBSERVATIONS)
        raise ConfigError(f"observation.{TYPE_KEY}", f"must be one of {names}, got {short_repr(kind)}")
    kind = kind.lower()
    known = kinematics_config(capacity) if kind == "kinematics" else {}
    for key, given in value.items():
        if key == TYPE_KEY:
            continue
        if key not in known:
            offered = ", ".join((TYPE_KEY, *known))
            raise ConfigError(f"observation.{key}", f"not offered by this env's {kind} observation; keys: {offered}")
        if given != known[key]:
            raise ConfigError(
                f"observation.{key}", f"this env's observation has {short_repr(known[key])}, got {short_repr(given)}"
            )
    return kind


def observation_space(kind: str, settings: ModelSettings) -> spaces.Box:
    """The Box of observation `kind` (one of OBSERVATIONS) for a world with these settings."""
    c = settings.capacity
    if kind == "kinematics":
        lo = np.full((c, len(KINEMATICS_FIELDS)), -1.0, dtype=np.float32)
        lo[:, 0] = 0.0
        return spaces.Box(lo, np.ones_like(lo), dtype=np.float32)
    lo = np.zeros((c, len(ABSOLUTE_FIELDS)), dtype=np.float32)
    hi = np.empty_like(lo)
    hi[:, 0] = settings.scene_length
    hi[:, 1] = settings.n_lanes
    hi[:, 2] = np.inf
    hi[:, 3] = settings.ydot_lc
    hi[:, 4] = 1.0
    lo[:, 3] = -settings.ydot_lc
    return spaces.Box(lo, hi, dtype=np.float32)


def observe(kind: str, state: State, settings: ModelSettings) -> np.ndarray:
    """Observation `kind` of `state` (float32, the shape of observation_space(kind, settings))."""
    if kind == "kinematics":
        return kinematics(state, settings)
    return absolute(state)


def absolute(state: State) -> np.ndarray:
    """The physical state in the world's units, one row per slot (see the module docstring)."""
    out = np.zeros((state.capacity, len(ABSOLUTE_FIELDS)), dtype=np.float32)
    p = state.present
    out[p, 0] = state.x[p]
    out[p, 1] = state.y[p]
    out[p, 2] = state.v[p]
    out[p, 3] = state.ydot[p]
    out[p, 4] = 1.0
    return out


def kinematics(state: State, settings: ModelSettings) -> np.ndarray:
    """The ego-relative, normalised observation, rows sorted by distance to the ego (see the module docstring)."""
    out = np.zeros((state.capacity, len(KINEMATICS_FIELDS)), dtype=np.float32)
    lanes_span = settings.n_lanes - 1.0
    x0, y0, v0 = state.x[0], state.y[0], state.v[0]
    out[0] = (1.0, 0.0, (y0 - 1.0) / lanes_span, v0 / SPEED_SCALE, state.ydot[0] / settings.ydot_lc)
    others = state.others()
    dx = state.x[others] - x0
    dy = state.y[others] - y0
    order = others[np.lexsort((np.abs(dy), np.abs(dx)))]
    rows = slice(1, 1 + len(order))
    out[rows, 0] = 1.0
    out[rows, 1] = (state.x[order] - x0) / settings.scene_length
    out[rows, 2] = (state.y[order] - y0) / lanes_span
    out[rows, 3] = (state.v[order] - v0) / SPEED_SCALE
    out[rows, 4] = state.ydot[order] / settings.ydot_lc
    np.clip(out, -1.0, 1.0, out=out)
    return out
