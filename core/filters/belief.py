"""Beliefs over each car's behaviour: the joint 8-parameter filter and the aggressiveness filter (SPEC §6).

A Belief keeps, per state slot c, ``theta[c]`` (M, 8) particles, ``weights[c]`` (M,) and, for the aggressiveness
filter, ``u[c]`` (M,); ``ids[c]`` is the car id the slot's filter tracks (-1: none).  Slots follow the state's slots,
which a car keeps from entry to exit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core import params as P
from core.copula import aggressiveness, aggressiveness_to_theta, sample_u, theta_to_u, u_to_theta
from core.filters.kernels import low_variance_indices, propagate_and_weigh
from core.settings import ModelSettings
from core.state import State

JOINT = "joint"
AGGRESSIVENESS = "aggressiveness"


@dataclass(frozen=True)
class FilterSettings:
    """Particle counts and the aggressiveness filter's jitter (SPEC §6)."""

    m_joint: int = 5000
    m_aggressiveness: int = 2000
    jitter_prob: float = 0.05
    jitter_min_std: float = 0.01


class Belief:
    """Weighted behaviour particles for every car in the scene, updated after each observed step."""

    def __init__(self, kind: str, settings: ModelSettings, capacity: int, m: int, fs: FilterSettings) -> None:
        if kind not in (JOINT, AGGRESSIVENESS):
            raise ValueError(f"unknown filter kind {kind!r}")
        self.kind = kind
        self.settings = settings
        self.fs = fs
        self.m = m
        self.pv = settings.vector()
        self.pv[P.P_ENTRY] = 0.0
        self.theta = np.zeros((capacity, m, P.N_THETA))
        self.weights = np.zeros((capacity, m))
        self.u = np.zeros((capacity, m))
        self.ids = np.full(capacity, -1, dtype=np.int64)

    def init_car(self, c: int, car_id: int, rng: np.random.Generator) -> None:
        """(Re-)initialise slot c from the prior Θ."""
        if self.kind == JOINT:
            self.theta[c] = u_to_theta(sample_u(self.settings, self.m, rng), self.settings)
        else:
            self.u[c] = rng.random(self.m)
            self.theta[c] = aggressiveness_to_theta(self.u[c], self.settings)
        self.weights[c] = 1.0 / self.m
        self.ids[c] = car_id

    def sync(self, state: State, rng: np.random.Generator) -> None:
        """Track exactly the cars present in `state`: new cars get the prior, departed cars are dropped."""
        ids = state.ids
        for c in range(1, state.capacity):
            if not state.present[c]:
                self.ids[c] = -1
            elif self.ids[c] != ids[c]:
                self.init_car(c, int(ids[c]), rng)

    def update(self, prev: State, action_acc: float, action_lat: int, obs: State, rng: np.random.Generator) -> None:
        """Resample, propagate jointly through the simulator, weigh by the observed step (SPEC §6).

        Every car of `prev` with a filter moves with its particles; a car without one (none in normal use) moves as
        the normal driver.  Cars still in `obs` are weighed; departed cars are dropped and new ones get the prior.
        """
        C = prev.capacity
        present = prev.present
        tracked = np.zeros(C, dtype=np.bool_)
        tracked[1:] = present[1:] & (self.ids[1:] == prev.ids[1:])
        weigh = tracked & obs.present & (obs.ids == prev.ids)
        base = prev.copy()
        loose = np.flatnonzero(present & ~tracked)
        base.theta[loose[loose > 0]] = P.NORMAL
        idx = np.empty(self.m, dtype=np.int64)
        for c in np.flatnonzero(tracked):
            low_variance_indices(self.weights[c], self.m, rng.random(), idx)
            pick = idx[rng.permutation(self.m)]
            self.theta[c] = self.theta[c][pick]
            if self.kind == AGGRESSIVENESS:
                self.u[c] = self.u[c][pick]
                self._jitter(c, rng)
        w = np.zeros((C, self.m))
        propagate_and_weigh(
            base.data,
            base.meta,
            self.theta,
            tracked,
            weigh,
            float(action_acc),
            int(action_lat),
            obs.data,
            self.pv,
            rng,
            w,
        )
        for c in np.flatnonzero(weigh):
            total = w[c].sum()
            if not np.isfinite(total) or total <= 0.0:
                self.init_car(c, int(obs.ids[c]), rng)
            else:
                self.weights[c] = w[c] / total
        self.sync(obs, rng)

    def _jitter(self, c: int, rng: np.random.Generator) -> None:
        """Aggressiveness filter: jitter 5% of the resampled particles by the particles' standard deviation."""
        u = self.u[c]
        std = max(float(u.std()), self.fs.jitter_min_std)
        hit = rng.random(self.m) < self.fs.jitter_prob
        n = int(hit.sum())
        if n:
            u[hit] = np.clip(u[hit] + std * rng.standard_normal(n), 0.0, 1.0)
            self.theta[c][hit] = aggressiveness_to_theta(u[hit], self.settings)

    def cdf(self) -> np.ndarray:
        """Per-slot cumulative weights (C, M), for drawing particles in the planners."""
        return np.cumsum(self.weights, axis=1)

    def tracked_slots(self) -> np.ndarray:
        return np.nonzero(self.ids >= 0)[0]

    def mean_u(self) -> np.ndarray:
        """Per-slot posterior mean aggressiveness (C,); NaN for untracked slots."""
        out = np.full(len(self.ids), np.nan)
        for c in self.tracked_slots():
            if self.kind == AGGRESSIVENESS:
                out[c] = float(self.weights[c] @ self.u[c])
            else:
                out[c] = float(self.weights[c] @ aggressiveness(self.theta[c], self.settings))
        return out

    def mean_theta(self) -> np.ndarray:
        """Per-slot weighted mean parameter vector (C, 8)."""
        return np.einsum("cm,cmk->ck", self.weights, self.theta)

    def std_theta(self) -> np.ndarray:
        """Per-slot weighted standard deviation of each parameter (C, 8)."""
        mu = self.mean_theta()
        var = np.einsum("cm,cmk->ck", self.weights, (self.theta - mu[:, None, :]) ** 2)
        return np.sqrt(np.maximum(var, 0.0))

    def summary(self, bins: int = 20) -> list[dict]:
        """Per-car histograms of aggressiveness and per-parameter means and standard deviations."""
        out = []
        mu = self.mean_theta()
        sd = self.std_theta()
        mean_u = self.mean_u()
        for c in self.tracked_slots():
            agg = self.u[c] if self.kind == AGGRESSIVENESS else theta_to_u(self.theta[c], self.settings).mean(axis=1)
            hist, edges = np.histogram(np.clip(agg, 0, 1), bins=bins, range=(0.0, 1.0), weights=self.weights[c])
            out.append(
                {
                    "slot": int(c),
                    "id": int(self.ids[c]),
                    "mean_aggressiveness": float(mean_u[c]),
                    "hist": hist.tolist(),
                    "edges": edges.tolist(),
                    "mean": dict(zip(P.THETA_NAMES, mu[c].tolist(), strict=True)),
                    "std": dict(zip(P.THETA_NAMES, sd[c].tolist(), strict=True)),
                }
            )
        return out


def make_belief(
    kind: str, settings: ModelSettings, state: State, rng: np.random.Generator, fs: FilterSettings | None = None
) -> Belief:
    """A belief of the given kind over the cars of `state`, initialised from the prior."""
    fs = fs or FilterSettings()
    m = fs.m_joint if kind == JOINT else fs.m_aggressiveness
    b = Belief(kind, settings, state.capacity, m, fs)
    b.sync(state, rng)
    return b
