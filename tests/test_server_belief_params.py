"""The server's belief payloads are the belief protocol's own summaries (issue 12 item 2): for a live episode, the
per-parameter histograms and means, the belief endpoint and the scene's particles equal what ``Belief.histogram``,
``car_stats`` and ``shown_aggressiveness`` return for the episode's belief."""

from __future__ import annotations

import numpy as np
import pytest
from fastapi.testclient import TestClient
from server_helpers import make_settings

from lanechange.core import params as P
from lanechange.core.copula import aggressiveness
from lanechange.core.episode import Episode, EpisodeConfig
from lanechange.core.filters.belief import HISTOGRAM_PARAMS
from lanechange.server.app import create_app
from lanechange.server.belief_params import car_parameters
from lanechange.server.views.scene import belief_particles

STEPS = 3
BINS = 20  # server.history.BELIEF_BINS: what a step's summaries keep
CASES = {
    "joint": {"planner": "pomcpow", "seed": 4, "rho": 0.0},
    "aggressiveness": {"planner": "mean-state-mdp", "seed": 4, "rho": 0.0},
}


@pytest.fixture(scope="module", params=list(CASES))
def live(request, tmp_path_factory):
    """A live episode stepped STEPS times, its payloads and the server's own Episode object."""
    settings = make_settings(tmp_path_factory.mktemp("bp"), history_full_steps=1)
    body = {**CASES[request.param], "settings": {"iterations": 20, "depth": 8}}
    with TestClient(create_app(settings)) as c:
        eid = c.post("/api/episodes", json=body).json()["id"]
        for _ in range(STEPS):
            r = c.post(f"/api/episodes/{eid}/step", json={"n": 1})
            assert r.status_code == 200, r.text
        held = c.app.state.episodes.get(eid)
        yield {
            "kind": request.param,
            "episode": held.episode,
            "particles": held.history.get(STEPS).particles,
            "parameters": c.get(f"/api/episodes/{eid}/history/{STEPS}/parameters").json(),
            "belief": c.get(f"/api/episodes/{eid}/belief", params={"bins": BINS}).json(),
        }


def test_parameters_payload_is_the_belief_s_histograms_and_stats(live):
    ep, out = live["episode"], live["parameters"]
    belief, state = ep.belief, ep.state
    assert not ep.done and out["kind"] == live["kind"] == str(belief.kind)
    tracked = 0
    for car in out["cars"]:
        c = car["slot"]
        assert car["id"] == int(state.ids[c])
        stats = belief.car_stats(c) if belief.tracks(c, car["id"]) else None
        assert car["tracked"] == (stats is not None)
        if stats is None:
            assert car["parameters"] == [] and car["reason"]
            continue
        tracked += 1
        assert [p["name"] for p in car["parameters"]] == list(HISTOGRAM_PARAMS)
        means = [*stats.mean_theta, stats.mean_aggressiveness]
        trues = [*state.theta[c], aggressiveness(state.theta[c], belief.settings)]
        for p, mean, true in zip(car["parameters"], means, trues, strict=True):
            counts, edges = belief.histogram(c, p["name"], BINS)
            assert p["weights"] == counts.tolist() and p["edges"] == edges.tolist(), p["name"]
            assert p["mean"] == float(mean) and p["true"] == float(true), p["name"]
    assert tracked, "the episode should track some car after a few steps"


def test_belief_endpoint_and_scene_particles_are_the_belief_s_summaries(live):
    ep, out, ps = live["episode"], live["belief"], live["particles"]
    belief = ep.belief
    shown = 0
    for car in out["cars"]:
        c = car["slot"]
        stats = belief.car_stats(c) if belief.tracks(c, car["id"]) else None
        if stats is None:
            assert "mean_aggressiveness" not in car
            continue
        shown += 1
        counts, edges = belief.histogram(c, "aggressiveness", BINS)
        assert car["histogram"] == {"edges": edges.tolist(), "weights": counts.tolist()}
        assert car["n_particles"] == stats.n_particles
        assert car["mean_aggressiveness"] == stats.mean_aggressiveness
        assert car["std_aggressiveness"] == stats.std_aggressiveness
        assert car["mean_theta"] == dict(zip(P.THETA_NAMES, stats.mean_theta.tolist(), strict=True))
        # The scene's particles of this car: its summary, and particles the belief shows.
        k = list(ps.car_slot).index(c)
        assert ps.car_mean[k] == stats.mean_aggressiveness and ps.car_std[k] == stats.std_aggressiveness
        assert np.isin(ps.agg[ps.slot == c], belief.shown_aggressiveness(c)).all()
    assert shown and sorted(ps.car_slot.tolist()) == sorted(
        car["slot"] for car in out["cars"] if "mean_aggressiveness" in car
    )


def test_views_and_summaries_read_a_broken_particle_alike():
    """A NaN or out-of-range particle reads as core's shown aggressiveness (NaN as 0.5, clipped to [0, 1]) in the
    summaries, the per-parameter payload and the scene's particles alike: nothing non-finite reaches a view."""
    ep = Episode(EpisodeConfig(planner="qmdp", seed=4, iterations=20, depth=8))
    ep.step_n(2)
    belief, state = ep.belief, ep.state
    c = next(int(c) for c in state.others() if belief.tracks(int(c), int(state.ids[c])))
    belief.theta[c, 0] = np.nan
    lo, hi = belief.settings.theta_bounds()
    belief.theta[c, 1] = hi + 10.0 * (hi - lo)  # far beyond Θ on the aggressive side: aggressiveness 11
    belief.weights[c] = 1.0 / belief.weights.shape[1]
    shown = belief.shown_aggressiveness(c)
    assert shown[0] == 0.5 and shown[1] == 1.0 and ((shown >= 0) & (shown <= 1)).all()
    stats = belief.car_stats(c)
    assert stats is not None and stats.mean_aggressiveness == pytest.approx(float(belief.weights[c] @ shown))
    agg = next(p for p in car_parameters(belief, state, c, BINS)["parameters"] if p["name"] == "aggressiveness")
    assert agg["mean"] == stats.mean_aggressiveness and sum(agg["weights"]) == pytest.approx(1.0)
    ps = belief_particles(belief, state, ep.world.settings, per_car=belief.weights.shape[1])
    mine = ps.slot == c
    assert np.isfinite(ps.agg).all() and np.array_equal(ps.agg[mine], shown)
    assert ps.car_mean[list(ps.car_slot).index(c)] == stats.mean_aggressiveness
