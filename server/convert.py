"""Core objects (Episode, State, Decision, Belief, tree records) to the plain dicts of the response schemas."""

from __future__ import annotations

import math
from dataclasses import asdict
from typing import Any

import numpy as np

from lanechange.core import params as P
from lanechange.core.copula import aggressiveness
from lanechange.core.episode import Episode, EpisodeConfig, StepRecord
from lanechange.core.filters import Belief
from lanechange.core.planners.tree import tree_to_json
from lanechange.core.settings import ModelSettings
from lanechange.core.state import State


def finite(x: Any) -> float | None:
    """A float, or None for NaN / infinity (valid JSON)."""
    f = float(x)
    return f if math.isfinite(f) else None


def state_out(state: State, settings: ModelSettings) -> dict[str, Any]:
    """StateOut: the present cars with their true aggressiveness."""
    d = state.to_dict()
    agg = aggressiveness(state.theta, settings)
    for car in d["cars"]:
        car["aggressiveness"] = finite(agg[car["slot"]])
    return {"distance": d["distance"], "time": d["time"], "steps": d["steps"], "cars": d["cars"]}


def config_out(cfg: EpisodeConfig) -> dict[str, Any]:
    """EpisodeConfigOut."""
    return asdict(cfg)


def record_out(ep: Episode) -> dict[str, Any]:
    """EpisodeRecordOut with non-finite numbers made JSON-safe."""
    rec = ep.record()
    return {k: (finite(v) if isinstance(v, float) else v) for k, v in rec.items()}


def step_out(rec: StepRecord, ep: Episode) -> dict[str, Any]:
    """StepOut: one step's action, reward and flags with the state it led to."""
    d = rec.to_dict()
    d["reward"] = float(d["reward"])
    d["plan_ms"] = float(d["plan_ms"])
    d["done"] = ep.done
    d["state"] = state_out(ep.state, ep.world.settings)
    return d


def decision_summary(ep: Episode) -> dict[str, Any] | None:
    """DecisionSummaryOut of the last decision, or None before the first step."""
    dec = ep.last_decision
    if dec is None:
        return None
    tree = dec.tree
    return {
        "step": ep.steps,
        "action": int(dec.action),
        "action_name": P.ACTION_NAMES[int(dec.action)],
        "plan_ms": float(dec.plan_ms),
        "iterations": int(dec.iterations),
        "q": [finite(v) for v in np.asarray(dec.q, dtype=float)],
        "n": [int(v) for v in np.asarray(dec.n)],
        "n_nodes": 0 if not tree else len(tree.get("kind", ())),
    }


def tree_out(tree: dict[str, np.ndarray] | None, max_nodes: int, max_depth: int | None) -> dict[str, Any] | None:
    """TreeOut: the tree cut to max_nodes / max_depth, with [parent, child] edges between kept nodes."""
    if not tree or "kind" not in tree:
        return None
    out = tree_to_json(tree, max_nodes=max_nodes, max_depth=max_depth)
    kept = set(out["node_id"])
    out["edges"] = [[int(p), int(i)] for i, p in zip(out["node_id"], out["parent"], strict=True) if p in kept]
    return out


def belief_out(ep: Episode, bins: int, particles: int, rng: np.random.Generator) -> dict[str, Any]:
    """BeliefOut: per car the true parameters and, when the planner keeps a belief, its histogram and means."""
    state = ep.state
    world = ep.world.settings
    belief = ep.belief
    kind = "none" if belief is None else str(belief.kind)
    true_agg = aggressiveness(state.theta, world)
    cars = []
    for c in state.others():
        c = int(c)
        car: dict[str, Any] = {
            "slot": c,
            "id": int(state.ids[c]),
            "true_theta": {n: float(v) for n, v in zip(P.THETA_NAMES, state.theta[c], strict=True)},
            "true_aggressiveness": float(true_agg[c]),
        }
        if belief is not None and belief.tracks(c, int(state.ids[c])):
            car.update(_car_belief(belief, c, bins, particles, rng))
        cars.append(car)
    return {"id": "", "steps": ep.steps, "kind": kind, "parameters": list(P.THETA_NAMES), "cars": cars}


def _car_belief(belief: Belief, c: int, bins: int, n_sample: int, rng: np.random.Generator) -> dict:
    """Histogram, means and a particle sample of tracked slot c (empty when it has no usable weights)."""
    stats = belief.car_stats(c)
    if stats is None:
        return {}
    hist, edges = belief.histogram(c, "aggressiveness", bins)
    out: dict[str, Any] = {
        "n_particles": stats.n_particles,
        "mean_theta": {n: float(v) for n, v in zip(P.THETA_NAMES, stats.mean_theta, strict=True)},
        "mean_aggressiveness": stats.mean_aggressiveness,
        "std_aggressiveness": stats.std_aggressiveness,
        "histogram": {"edges": edges.tolist(), "weights": hist.tolist()},
    }
    if n_sample > 0:
        out["particles"] = belief.shown_aggressiveness(c)[belief.sample(c, n_sample, rng)].tolist()
    return out
