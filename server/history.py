"""What a live episode has been through, kept on the server so the inspector can travel back without re-planning.

Step ``k`` of the history is the episode after ``k`` steps (step 0: the initial scene): the state ``s_k``, the step
that led to it (action, reward, hard brakes, terminal), the decision that chose that action (root values and visits,
planned in ``s_{k-1}``), the belief after the update, drawn as particles and as per-car summaries. Every step keeps
these small summaries; the full scene with the search tree is kept for the last ``full_steps`` steps only (a
setting, ``ServerSettings.history_full_steps``), because a 1000-iteration tree with its rollouts is large.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import numpy as np

from lanechange.core.episode import Episode
from lanechange.core.state import State
from lanechange.server import convert
from lanechange.server.belief_params import car_parameters
from lanechange.server.views.scene import (
    DEFAULT_PARTICLES_PER_CAR,
    ParticleSet,
    Scene,
    belief_particles,
    build_scene,
    car_label,
)

BELIEF_BINS = 20  # the histogram bins a step's belief summary keeps (the inspector's default)
SCENE_SEGMENTS = 12_000  # tree and rollout segments of a kept full scene


@dataclass
class HistoryStep:
    """One step's summaries (always kept)."""

    step: int
    state: State
    particles: ParticleSet
    summary: dict[str, Any]  # HistoryStepOut: the step record, the decision summary, the ego's speed and lane
    belief: dict[str, Any]  # BeliefOut of the belief after the step
    parameters: list[dict[str, Any]]  # per car: each parameter's histogram and true value (server.belief_params)


class EpisodeHistory:
    """Per-step summaries of one live episode, with full scenes (trees) for the last `full_steps` steps."""

    def __init__(self, full_steps: int) -> None:
        self.full_steps = max(0, int(full_steps))
        self.steps: list[HistoryStep] = []
        self._scenes: OrderedDict[int, Scene] = OrderedDict()
        self._trees: OrderedDict[int, dict[str, np.ndarray]] = OrderedDict()

    def __len__(self) -> int:
        return len(self.steps)

    def record(self, ep: Episode, step_record: Any = None) -> None:
        """Keep the episode's current step (call it once at creation and after every step)."""
        k = ep.steps
        if self.steps and self.steps[-1].step >= k:
            return
        settings = ep.world.settings
        ps = belief_particles(ep.belief, ep.state, settings, DEFAULT_PARTICLES_PER_CAR)
        summary: dict[str, Any] = {
            "step": k,
            "action": None,
            "action_name": None,
            "reward": 0.0,
            "hard_brakes": 0,
            "unsafe": False,
            "terminal": ep.terminal,
            "distance": float(ep.state.distance),
            "ego_speed": float(ep.state.v[0]),
            "ego_lane": float(ep.state.y[0]),
            "decision": None,
            "hard_brake_cars": [],
            "slow_cars": [],
        }
        if step_record is not None:
            d = convert.step_out(step_record, ep)
            summary.update({key: d[key] for key in ("action", "action_name", "reward", "hard_brakes", "unsafe")})
            summary["decision"] = convert.decision_summary(ep)
            if self.steps:
                summary.update(unsafe_cars(self.steps[-1].state, ep.state, settings))
        belief = convert.belief_out(ep, BELIEF_BINS, 0, np.random.default_rng(k))
        params = [car_parameters(ep.belief, ep.state, int(c), BELIEF_BINS) for c in ep.state.others()]
        self.steps.append(HistoryStep(k, ep.state.copy(), ps, summary, belief, params))
        if self.full_steps:
            self._scenes[k] = build_scene(ep.state, ep.last_decision, ps, settings, step=k, max_segments=SCENE_SEGMENTS)
            tree = getattr(ep.last_decision, "tree", None) if step_record is not None else None
            if tree:
                self._trees[k] = _lean_tree(tree)
            while len(self._scenes) > self.full_steps:
                self._scenes.popitem(last=False)
            while len(self._trees) > self.full_steps:
                self._trees.popitem(last=False)

    def get(self, step: int) -> HistoryStep:
        """Step `step` (IndexError when it has not been taken)."""
        if not 0 <= step < len(self.steps):
            raise IndexError(step)
        return self.steps[step]

    def has_tree(self, step: int) -> bool:
        """Whether the full scene (with the tree) of `step` is still kept."""
        return step in self._scenes

    def scene(self, step: int, settings: Any) -> Scene:
        """The scene of `step`: the kept full scene, else the cars and particles without the tree."""
        full = self._scenes.get(step)
        if full is not None:
            return full
        h = self.get(step)
        return build_scene(h.state, None, h.particles, settings, step=step)

    def tree(self, step: int) -> dict[str, np.ndarray] | None:
        """The search tree (without rollouts) of the decision that led to `step`, while it is kept."""
        return self._trees.get(step)

    def summaries(self) -> list[dict[str, Any]]:
        """Every step's summary, with whether its tree is still kept."""
        return [{**h.summary, "has_tree": h.step in self._scenes} for h in self.steps]


def unsafe_cars(before: State, after: State, settings: Any) -> dict[str, list[str]]:
    """The cars that made a step unsafe (SPEC §5), named as on the scene ("ego", "#3"): `hard_brake_cars` slowed
    harder than b_hard over the step (the same car in the same slot, present before and after), `slow_cars` end it
    below v_slow.  The step record keeps only their counts; the inspector's time-series names the cars (issue 21
    item 4)."""
    same = before.present & after.present & (before.ids == after.ids)
    braked = same & ((after.v - before.v) / settings.dt < -settings.b_hard)
    slow = after.present & (after.v < settings.v_slow)
    ids = after.ids
    return {
        "hard_brake_cars": [car_label(int(i), int(ids[i])) for i in np.flatnonzero(braked)],
        "slow_cars": [car_label(int(i), int(ids[i])) for i in np.flatnonzero(slow)],
    }


def _lean_tree(tree: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """A tree record without its rollouts, floats as float32: what the tree explorer reads, at half the memory."""
    out = {}
    for key, arr in tree.items():
        if key.startswith("rollout"):
            continue
        a = np.asarray(arr)
        out[key] = a.astype(np.float32) if a.dtype.kind == "f" else a.copy()
    return out
