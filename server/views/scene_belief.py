"""Belief particles a scene draws: each tracked car's weighted particles subsampled, placed over and along the car."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lanechange.core.copula import aggressiveness
from lanechange.core.filters import Belief
from lanechange.core.settings import ModelSettings
from lanechange.core.state import State
from lanechange.server.views.scene_colors import agg_colors
from lanechange.server.views.scene_road import CAR_WIDTH, lane_to_m

PARTICLE_BASE_Z = 2.5  # particle columns start this high above a car (metres) ...
PARTICLE_HEIGHT = 6.0  # ... and aggressiveness 1 sits this much higher
PARTICLE_STRIP_OFFSET = 0.75  # the 2-D strip runs this many car widths beside the car's centre line
DEFAULT_PARTICLES_PER_CAR = 64


@dataclass
class ParticleSet:
    """Per-car belief particles, subsampled for drawing: aggressiveness samples and the true value per car."""

    slot: np.ndarray  # (P,) int: state slot of each particle
    agg: np.ndarray  # (P,) aggressiveness of the particle in [0, 1]
    weight: np.ndarray  # (P,) weight within its car (each car's weights sum to 1)
    car_slot: np.ndarray  # (K,) slots with a belief
    car_mean: np.ndarray  # (K,) posterior mean aggressiveness
    car_std: np.ndarray  # (K,) posterior standard deviation
    car_true: np.ndarray  # (K,) true aggressiveness (NaN when unknown)
    kind: str = ""

    @classmethod
    def empty(cls) -> ParticleSet:
        z = np.zeros(0)
        zi = np.zeros(0, dtype=np.int64)
        return cls(zi, z, z, zi, z, z, z)

    def __len__(self) -> int:
        return len(self.slot)


def belief_particles(
    belief: Belief | None, state: State, settings: ModelSettings, per_car: int = DEFAULT_PARTICLES_PER_CAR
) -> ParticleSet:
    """Subsample each tracked car's weighted particles (systematic resampling with a fixed offset: deterministic).

    Everything comes from the belief protocol: which slots track the state's car (``tracks``), the posterior mean
    and spread (``car_stats``), the cumulative weights (``cdf``) and the particles' aggressiveness as views show
    it (``shown_aggressiveness``); `belief` may be None (no particles).  Cars whose filter tracks another id than
    the state's are skipped.
    """
    if belief is None:
        return ParticleSet.empty()
    slots, aggs, ws = [], [], []
    car_slot, car_mean, car_std, car_true = [], [], [], []
    state_ids = state.ids
    present = state.present
    true_agg = aggressiveness(state.theta, settings)
    targets = (np.arange(per_car) + 0.5) / per_car
    cdfs: np.ndarray | None = None
    for c in range(1, state.capacity):
        if not present[c] or not belief.tracks(c, int(state_ids[c])):
            continue
        stats = belief.car_stats(c)
        if stats is None:
            continue
        if cdfs is None:
            cdfs = belief.cdf()
        cdf = cdfs[c] / cdfs[c, -1]
        cdf[-1] = 1.0
        pick = np.searchsorted(cdf, targets)
        slots.append(np.full(per_car, c, dtype=np.int64))
        aggs.append(belief.shown_aggressiveness(c)[pick])
        ws.append(np.full(per_car, 1.0 / per_car))
        car_slot.append(c)
        car_mean.append(stats.mean_aggressiveness)
        car_std.append(stats.std_aggressiveness)
        t = float(true_agg[c])
        car_true.append(t if np.isfinite(t) else np.nan)
    if not slots:
        return ParticleSet.empty()
    return ParticleSet(
        np.concatenate(slots),
        np.concatenate(aggs),
        np.concatenate(ws),
        np.array(car_slot, dtype=np.int64),
        np.array(car_mean),
        np.array(car_std),
        np.array(car_true),
        str(belief.kind),
    )


@dataclass
class ParticleDrawing:
    """Where the particles of a :class:`ParticleSet` are drawn: 3-D columns above the cars and a 2-D strip along
    each car (x = aggressiveness over the car's length), with the true value of each car beside them."""

    points3: np.ndarray  # (P, 3)
    points2: np.ndarray  # (P, 2)
    color: np.ndarray  # (P, 3) uint8
    true_points3: np.ndarray  # (K, 3)
    true_points2: np.ndarray  # (K, 2)
    true_color: np.ndarray  # (K, 3) uint8


def place_particles(ps: ParticleSet, state: State, settings: ModelSettings) -> ParticleDrawing:
    """Positions and colours of the particles of `ps` over the present cars of `state`."""
    if not len(ps):
        e2, e3, c = np.zeros((0, 2)), np.zeros((0, 3)), np.zeros((0, 3), dtype=np.uint8)
        return ParticleDrawing(e3, e2, c, e3, e2, c)
    idx = np.nonzero(state.present)[0]
    slot_pos = {int(s): (float(state.x[s]), float(lane_to_m(state.y[s]))) for s in idx}
    base = np.array([slot_pos.get(int(s), (np.nan, np.nan)) for s in ps.slot]).reshape(-1, 2)
    side = PARTICLE_STRIP_OFFSET * CAR_WIDTH
    p3 = np.column_stack([base, PARTICLE_BASE_Z + PARTICLE_HEIGHT * ps.agg])
    p2 = np.column_stack([base[:, 0] + settings.l_car * (ps.agg - 0.5), base[:, 1] + side])
    cbase = np.array([slot_pos.get(int(s), (np.nan, np.nan)) for s in ps.car_slot]).reshape(-1, 2)
    true = np.nan_to_num(ps.car_true, nan=0.5)
    t3 = np.column_stack([cbase, PARTICLE_BASE_Z + PARTICLE_HEIGHT * true])
    t2 = np.column_stack([cbase[:, 0] + settings.l_car * (true - 0.5), cbase[:, 1] + side])
    tcol = np.full((len(ps.car_slot), 3), 255, dtype=np.uint8)
    return ParticleDrawing(p3, p2, agg_colors(ps.agg), t3, t2, tcol)
