"""Beliefs over each car's behaviour (SPEC §6): the joint 8-parameter filter and the aggressiveness filter, two types
behind one protocol (`Belief`), updated with the ego's action like a POMDPs.jl updater's ``update(up, b, a, o)``.

Both keep, per state slot c, ``theta[c]`` (M, 8) particles and normalised ``weights[c]`` (M,); ``ids[c]`` is the
car id the slot's filter tracks (-1: none).  Slots follow the state's slots, which a car keeps from entry to exit.
The aggressiveness filter also keeps each particle's aggressiveness ``u[c]`` (M,), from which its theta follows.
Consumers (planners, server converters, views) call the protocol's methods rather than reading the arrays' meaning
from a kind string.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import Protocol

import numba
import numpy as np

from lanechange.core import params as P
from lanechange.core import pcg64
from lanechange.core.actions import legal_actions
from lanechange.core.batch import step_particles
from lanechange.core.copula import aggressiveness, aggressiveness_to_theta, sample_u, u_to_theta
from lanechange.core.filters.kernels import resample_cars, resample_cars_parallel
from lanechange.core.settings import ModelSettings
from lanechange.core.state import State


class BeliefKind(StrEnum):
    """The two filters of SPEC §6, by the name the API and the planners' table use."""

    JOINT = "joint"
    AGGRESSIVENESS = "aggressiveness"


JOINT = BeliefKind.JOINT
AGGRESSIVENESS = BeliefKind.AGGRESSIVENESS
HISTOGRAM_PARAMS: tuple[str, ...] = (*P.THETA_NAMES, "aggressiveness")
"""What `Belief.histogram` bins: one of the 8 behaviour parameters or the aggressiveness."""


@dataclass(frozen=True)
class FilterSettings:
    """Particle counts and the aggressiveness filter's jitter (SPEC §6), and where the propagation runs."""

    m_joint: int = 5000
    m_aggressiveness: int = 2000
    jitter_prob: float = 0.05
    jitter_min_std: float = 0.01
    # Resample, propagate and weigh on numba's threads (the same numbers either way).  Off by default: sweeps already
    # run one episode per core, and where other processes share the cores the threads' spin-waiting costs more than
    # the second thread saves (`lanechange bench plan` measures both; README, "`lanechange bench plan`").
    parallel: bool = False


@dataclass(frozen=True)
class CarStats:
    """One tracked car's posterior summary: weighted means and standard deviations."""

    car_id: int
    n_particles: int
    mean_theta: np.ndarray  # (8,)
    std_theta: np.ndarray  # (8,)
    mean_aggressiveness: float
    std_aggressiveness: float


class Belief(Protocol):
    """What planners, the episode loop and the views use of a belief (SPEC §6)."""

    kind: BeliefKind
    settings: ModelSettings
    ids: np.ndarray  # (C,) tracked car id per slot, -1: none
    theta: np.ndarray  # (C, M, 8) particles
    weights: np.ndarray  # (C, M) normalised weights

    def update(self, obs: State, action: int, next_obs: State, rng: np.random.Generator) -> None: ...

    def tracks(self, c: int, car_id: int | None = None) -> bool: ...

    def car_aggressiveness(self, c: int) -> np.ndarray: ...

    def shown_aggressiveness(self, c: int) -> np.ndarray: ...

    def car_stats(self, c: int) -> CarStats | None: ...

    def histogram(self, c: int, param: str, bins: int) -> tuple[np.ndarray, np.ndarray]: ...

    def histograms(
        self, c: int, bins: int, params: tuple[str, ...] = HISTOGRAM_PARAMS
    ) -> dict[str, tuple[np.ndarray, np.ndarray]]: ...

    def sample(self, c: int, n: int, rng: np.random.Generator) -> np.ndarray: ...

    def cdf(self) -> np.ndarray: ...

    def mean_u(self) -> np.ndarray: ...


class ParticleBelief:
    """Weighted behaviour particles for every car in the scene, updated after each observed step (SPEC §6).

    The two filters differ in their prior draw, in what they do after resampling (the aggressiveness filter
    jitters) and in how a particle's aggressiveness is read; subclasses supply those three.
    """

    kind: BeliefKind

    def __init__(self, settings: ModelSettings, capacity: int, m: int, fs: FilterSettings) -> None:
        self.settings = settings
        self.fs = fs
        self.m = m
        self.pv = settings.vector()
        self.pv[P.P_ENTRY] = 0.0
        self.theta = np.zeros((capacity, m, P.N_THETA))
        self._theta_spare = np.zeros_like(self.theta)  # resampling writes here, then the two arrays trade places
        self.weights = np.zeros((capacity, m))
        self.ids = np.full(capacity, -1, dtype=np.int64)
        self._scratch: dict[str, np.ndarray] = {}

    # -- what the two filters do differently
    def _draw_prior(self, c: int, rng: np.random.Generator) -> None:
        raise NotImplementedError

    jitters = False
    """Whether the filter jitters particles after resampling (SPEC §6: the aggressiveness filter), with numbers drawn
    between one car's resampling numbers and the next car's (_draw_jitter) and applied after it (_jitter)."""

    def _draw_jitter(self, rng: np.random.Generator) -> object:
        """The random numbers _jitter will use for one car."""
        raise NotImplementedError

    def _jitter(self, c: int, pick: np.ndarray, drawn: object) -> None:
        """Jitter slot c's particles, just resampled to `pick` (theta already moved), with what _draw_jitter drew."""
        raise NotImplementedError

    def car_aggressiveness(self, c: int) -> np.ndarray:
        """Aggressiveness in [0, 1] of each of slot c's particles (M,)."""
        return aggressiveness(self.theta[c], self.settings)

    # -- shared
    def init_car(self, c: int, car_id: int, rng: np.random.Generator) -> None:
        """(Re-)initialise slot c from the prior Θ."""
        self._draw_prior(c, rng)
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

    def action_inputs(self, obs: State, action: int) -> tuple[float, int]:
        """The ego's acceleration and lateral direction of `action` in `obs` (SPEC §5), as the world executes it."""
        mask = np.empty(P.N_ACTIONS, dtype=np.bool_)
        acc = np.empty(P.N_ACTIONS)
        lat = np.empty(P.N_ACTIONS, dtype=np.int64)
        legal_actions(obs.data, self.pv, mask, acc, lat)
        return float(acc[action]), int(lat[action])

    def update(self, obs: State, action: int, next_obs: State, rng: np.random.Generator) -> None:
        """Resample, propagate jointly through the simulator, weigh by the observed step (SPEC §6).

        The M particle scenes step and are weighed in one core.batch.step_particles pass, on numba's threads with
        FilterSettings.parallel (the result does not depend on their number).

        Every car of `obs` with a filter moves with its particles; a car without one (none in normal use) moves as
        the normal driver.  Cars still in `next_obs` are weighed; departed cars are dropped and new ones get the
        prior.
        """
        ego_acc, ego_lat = self.action_inputs(obs, action)
        C = obs.capacity
        present = obs.present
        tracked = np.zeros(C, dtype=np.bool_)
        tracked[1:] = present[1:] & (self.ids[1:] == obs.ids[1:])
        weigh = tracked & next_obs.present & (next_obs.ids == obs.ids)
        base = obs.copy()
        loose = np.flatnonzero(present & ~tracked)
        base.theta[loose[loose > 0]] = P.NORMAL
        parallel = self.fs.parallel and numba.get_num_threads() > 1
        self._resample(np.flatnonzero(tracked), rng, parallel)
        w = step_particles(
            base.data,
            base.meta,
            self.theta,
            tracked,
            weigh,
            ego_acc,
            ego_lat,
            self.scene_randoms(C, rng),
            self.pv,
            next_obs.data,
            parallel=parallel,
            w_out=self._buffer("w", (C, self.m)),  # rows of cars not weighed are neither written nor read
        )
        for c in np.flatnonzero(weigh):
            total = w[c].sum()  # numpy's pairwise sum: the normalised weights keep their bits
            if not np.isfinite(total) or total <= 0.0:
                self.init_car(c, int(next_obs.ids[c]), rng)
            else:
                np.divide(w[c], total, out=self.weights[c])
        self.sync(next_obs, rng)

    def _resample(self, cars: np.ndarray, rng: np.random.Generator, parallel: bool) -> None:
        """Low-variance resampling of the slots `cars`, then a random shuffle of each (SPEC §6), then the jitter of a
        jittering filter.  The particles are resampled into the spare array (car by car: one car's particles fit in a
        core's cache, where the random reads of the gather are cheap), which then becomes theta.

        The numbers are drawn car by car as the filter always drew them with numpy (u0, the permutation, then the
        jitter's numbers), so a belief keeps its bits; without draws in between (the joint filter) they are drawn
        in one core.pcg64 kernel, the same numbers at a third of the cost.
        """
        C, m = self.theta.shape[:2]
        u0 = self._buffer("u0", (C,))
        perms = self._buffer("perms", (C, m), np.int64)
        drawn = {}
        if not self.jitters and pcg64.supports(rng):
            with pcg64.kernel_state(rng) as st:
                pcg64.random_and_permutations(st, cars, u0, perms)
        else:
            for c in cars:
                u0[c] = rng.random()
                perms[c] = rng.permutation(m)
                if self.jitters:
                    drawn[c] = self._draw_jitter(rng)
        pick = self._buffer("pick", (C, m), np.int64)
        resample = resample_cars_parallel if parallel else resample_cars
        resample(
            self.weights, u0, perms, cars, self.theta, self._theta_spare, pick, self._buffer("idx", (C, m), np.int64)
        )
        kept = self.ids >= 0
        kept[cars] = False  # tracked slots this step did not resample (none when updates chain) keep their particles
        if kept.any():
            self._theta_spare[kept] = self.theta[kept]
        self.theta, self._theta_spare = self._theta_spare, self.theta
        for c in drawn:
            self._jitter(c, pick[c], drawn[c])

    def scene_randoms(self, capacity: int, rng: np.random.Generator) -> np.ndarray:
        """The M scenes' noise uniforms (M, C), drawn scene by scene (the filter's scenes have no entries)."""
        rnd = self._buffer("rnd", (self.m, capacity))
        if pcg64.supports(rng):
            with pcg64.kernel_state(rng) as st:
                pcg64.random_fill(st, rnd)
        else:
            rng.random(out=rnd)
        return rnd

    def _buffer(self, name: str, shape: tuple[int, ...], dtype: type = np.float64) -> np.ndarray:
        """A scratch array kept between updates (the M-scene arrays are megabytes: fresh pages cost each time)."""
        buf = self._scratch.get(name)
        if buf is None or buf.shape != shape or buf.dtype != dtype:
            buf = self._scratch[name] = np.empty(shape, dtype=dtype)
        return buf

    def cdf(self) -> np.ndarray:
        """Per-slot cumulative weights (C, M), for drawing particles in the planners."""
        return np.cumsum(self.weights, axis=1)

    def tracks(self, c: int, car_id: int | None = None) -> bool:
        """Whether slot c has a filter (tracking car `car_id`, when given)."""
        if not 0 <= c < len(self.ids) or self.ids[c] < 0:
            return False
        return car_id is None or int(self.ids[c]) == int(car_id)

    def tracked_slots(self) -> np.ndarray:
        return np.nonzero(self.ids >= 0)[0]

    def mean_u(self) -> np.ndarray:
        """Per-slot posterior mean aggressiveness (C,); NaN for untracked slots."""
        out = np.full(len(self.ids), np.nan)
        for c in self.tracked_slots():
            out[c] = float(self.weights[c] @ self.car_aggressiveness(c))
        return out

    def mean_theta(self) -> np.ndarray:
        """Per-slot weighted mean parameter vector (C, 8)."""
        return np.einsum("cm,cmk->ck", self.weights, self.theta)

    def std_theta(self) -> np.ndarray:
        """Per-slot weighted standard deviation of each parameter (C, 8)."""
        mu = self.mean_theta()
        var = np.einsum("cm,cmk->ck", self.weights, (self.theta - mu[:, None, :]) ** 2)
        return np.sqrt(np.maximum(var, 0.0))

    def _normalised(self, c: int) -> np.ndarray | None:
        """Slot c's weights summing to one, or None when it has no usable weights."""
        if not self.tracks(c):
            return None
        w = self.weights[c]
        total = w.sum()
        if not np.isfinite(total) or total <= 0:
            return None
        return w / total

    def car_stats(self, c: int) -> CarStats | None:
        """Slot c's weighted means and standard deviations (None when the slot is not tracked)."""
        w = self._normalised(c)
        if w is None:
            return None
        th = self.theta[c]
        mean = w @ th
        std = np.sqrt(np.maximum(w @ (th - mean) ** 2, 0.0))
        agg = self.shown_aggressiveness(c)
        mean_agg = float(w @ agg)
        std_agg = float(np.sqrt(max(float(w @ (agg - mean_agg) ** 2), 0.0)))
        return CarStats(int(self.ids[c]), len(w), mean, std, mean_agg, std_agg)

    def shown_aggressiveness(self, c: int) -> np.ndarray:
        """Slot c's particle aggressiveness (M,) clipped to [0, 1], NaN read as 0.5: what `car_stats`, `histogram`
        and the views (particle columns, samples) show, so a summary and the particles drawn beside it agree."""
        return np.clip(np.nan_to_num(self.car_aggressiveness(c), nan=0.5), 0.0, 1.0)

    def histogram(self, c: int, param: str, bins: int) -> tuple[np.ndarray, np.ndarray]:
        """Weighted histogram (counts summing to 1, edges) of slot c's particles for `param`.

        `param` is one of core.params.THETA_NAMES (binned over its range of Θ) or "aggressiveness" (over [0, 1]).
        An untracked slot gives all-zero counts.
        """
        return self.histograms(c, bins, (param,))[param]

    def histograms(
        self, c: int, bins: int, params: tuple[str, ...] = HISTOGRAM_PARAMS
    ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """`histogram` of each of `params` (default: all of HISTOGRAM_PARAMS) of slot c, in one pass: the weights
        are normalised and the aggressiveness read once, and every parameter is binned by one weighted bincount
        (the counts are numpy.histogram's to the bit: test_filters).  The inspector records all of them at every
        step (server.belief_params), where one numpy.histogram per parameter per car cost more than the step's
        scene."""
        unknown = [p for p in params if p not in HISTOGRAM_PARAMS]
        if unknown:
            raise ValueError(f"unknown parameter {unknown[0]!r}; choose from {', '.join(HISTOGRAM_PARAMS)}")
        lo_theta, hi_theta = self.settings.theta_bounds()
        ranges = []
        for param in params:
            if param == "aggressiveness":
                ranges.append((0.0, 1.0))
            else:
                k = P.THETA_NAMES.index(param)
                a, b = float(lo_theta[k]), float(hi_theta[k])
                ranges.append((min(a, b), max(a, b)))
        w = self._normalised(c)
        if w is None:
            return {p: (np.zeros(bins), _bin_edges(lo, hi, bins)) for p, (lo, hi) in zip(params, ranges, strict=True)}
        agg = self.shown_aggressiveness(c) if "aggressiveness" in params else None
        values = [
            agg if p == "aggressiveness" else np.clip(self.theta[c, :, P.THETA_NAMES.index(p)], lo, hi)
            for p, (lo, hi) in zip(params, ranges, strict=True)
        ]
        edges = [_bin_edges(lo, hi, bins) for lo, hi in ranges]
        inside = np.stack([(v >= e[0]) & (v <= e[-1]) for v, e in zip(values, edges, strict=True)])  # not NaN
        index = np.stack([_bin_index(np.where(k, v, e[0]), e) for v, e, k in zip(values, edges, inside, strict=True)])
        index += (np.arange(len(params)) * bins)[:, None]
        # a value outside the range (only NaN: the values are clipped) counts nothing, as in numpy.histogram
        weights = np.where(inside, w[None, :], 0.0)
        counts = np.bincount(index.ravel(), weights=weights.ravel(), minlength=len(params) * bins)
        return {p: (counts[i * bins : (i + 1) * bins], edges[i]) for i, p in enumerate(params)}

    def sample(self, c: int, n: int, rng: np.random.Generator) -> np.ndarray:
        """n particle indices of slot c drawn by weight, with replacement (empty when the slot is not tracked)."""
        w = self._normalised(c)
        if w is None or n <= 0:
            return np.zeros(0, dtype=np.int64)
        return rng.choice(len(w), size=min(n, len(w)), replace=True, p=w)


class JointBelief(ParticleBelief):
    """The joint filter: particles over all 8 behaviour parameters, drawn from the copula prior Θ (SPEC §6)."""

    kind = BeliefKind.JOINT

    def _draw_prior(self, c: int, rng: np.random.Generator) -> None:
        self.theta[c] = u_to_theta(sample_u(self.settings, self.m, rng), self.settings)


class AggressivenessBelief(ParticleBelief):
    """The aggressiveness filter: one scalar u per particle (theta follows from it), jittered after resampling."""

    kind = BeliefKind.AGGRESSIVENESS

    def __init__(self, settings: ModelSettings, capacity: int, m: int, fs: FilterSettings) -> None:
        super().__init__(settings, capacity, m, fs)
        self.u = np.zeros((capacity, m))

    def _draw_prior(self, c: int, rng: np.random.Generator) -> None:
        self.u[c] = rng.random(self.m)
        self.theta[c] = aggressiveness_to_theta(self.u[c], self.settings)

    jitters = True

    def _draw_jitter(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Which particles jitter (each with jitter_prob) and their standard normal steps."""
        hit = rng.random(self.m) < self.fs.jitter_prob
        n = int(hit.sum())
        return hit, (rng.standard_normal(n) if n else np.zeros(0))

    def _jitter(self, c: int, pick: np.ndarray, drawn: tuple[np.ndarray, np.ndarray]) -> None:
        """Carry u along, then jitter 5% of the resampled particles by the particles' standard deviation."""
        hit, steps = drawn
        self.u[c] = self.u[c][pick]
        u = self.u[c]
        std = max(float(u.std()), self.fs.jitter_min_std)
        if steps.size:
            u[hit] = np.clip(u[hit] + std * steps, 0.0, 1.0)
            self.theta[c][hit] = aggressiveness_to_theta(u[hit], self.settings)

    def car_aggressiveness(self, c: int) -> np.ndarray:
        return self.u[c]


def _bin_edges(lo: float, hi: float, bins: int) -> np.ndarray:
    """numpy.histogram's edges of `bins` equal bins over [lo, hi] (lo < hi: Θ's ranges have width, SPEC §3)."""
    return np.linspace(lo, hi, bins + 1)


def _bin_index(values: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """The bin of each value in [edges[0], edges[-1]], as numpy.histogram finds it for equal bins: the scaled offset,
    the last edge into the last bin, then one bin down or up where rounding put a value beside its edges."""
    bins = len(edges) - 1
    index = ((values - edges[0]) / (edges[-1] - edges[0]) * bins).astype(np.intp)
    index[index == bins] -= 1
    index[values < edges[index]] -= 1
    index[(values >= edges[index + 1]) & (index != bins - 1)] += 1
    return index


BELIEF_TYPES: dict[BeliefKind, type[ParticleBelief]] = {JOINT: JointBelief, AGGRESSIVENESS: AggressivenessBelief}


def make_belief(
    kind: str, settings: ModelSettings, state: State, rng: np.random.Generator, fs: FilterSettings | None = None
) -> Belief:
    """A belief of the given kind over the cars of `state`, initialised from the prior."""
    fs = fs or FilterSettings()
    try:
        bk = BeliefKind(kind)
    except ValueError:
        raise ValueError(f"unknown filter kind {kind!r}") from None
    m = fs.m_joint if bk == JOINT else fs.m_aggressiveness
    b = BELIEF_TYPES[bk](settings, state.capacity, m, fs)
    b.sync(state, rng)
    return b
