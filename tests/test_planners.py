"""Planners and beliefs (SPEC §6–7): reference problems, widening, tree records, planner variants, episodes."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from lanechange.core import params as P
from lanechange.core import pcg64
from lanechange.core.copula import aggressiveness, draw_theta
from lanechange.core.episode import Episode, EpisodeConfig
from lanechange.core.filters import make_belief
from lanechange.core.filters.belief import AGGRESSIVENESS, JOINT
from lanechange.core.model import FreewayModel, LaneChangeModel
from lanechange.core.planners import PLANNER_NAMES, PlannerSettings, make_planner
from lanechange.core.planners.common import redraw_all
from lanechange.core.planners.registry import VARIANTS, BeliefRule, Search, planning_settings
from lanechange.core.planners.tree import CLEAN_CHUNK, KIND_ACTION, KIND_STATE, tree_to_json
from lanechange.core.rng import EpisodeStreams
from lanechange.core.settings import ModelSettings
from lanechange.core.state import State
from lanechange.core.testing import toy
from lanechange.core.testing.toy import ChainMDP, TigerPOMDP

SEARCH = ("omniscient", "assume-normal", "naive-mdp", "naive-mdp-terminal", "mean-state-mdp", "qmdp", "pomcpow")
SMALL = dict(iterations=60, depth=12)


def test_dpw_finds_optimal_first_action_of_chain_mdp() -> None:
    """Greedy reward says action 0 (0.5); lookahead through the stochastic branch says action 1 (0.722)."""
    problem = ChainMDP()
    planner = make_planner("omniscient", problem, PlannerSettings(iterations=3000, depth=3, c=0.5))
    for seed in range(3):
        rng = np.random.default_rng(seed)
        d = planner.plan(problem.initial_state(rng), None, rng)
        assert d.action == 1
        assert d.q[0] == pytest.approx(toy.CHAIN_QUIT_REWARD)
        assert 0.5 < d.q[1] <= 0.95 * 1.0 + 1e-9, "UCB exploration below the root only biases Q(A, 1) down"
        assert np.isnan(d.q[toy.CHAIN_ACTIONS :]).all(), "only the chain's two actions are expanded"


def test_chain_mdp_episodes_through_the_model_interface() -> None:
    """Planning and stepping through the same interface as the freeway: the planner's action 1 earns 0.7 x 1.0 on
    average (B, then action 0) or 0.2 (C, then action 1), so a mean two-step return near 0.76 (n = 40)."""
    problem = ChainMDP()
    planner = make_planner("omniscient", problem, PlannerSettings(iterations=3000, depth=3, c=0.5))
    rng = np.random.default_rng(7)
    returns = []
    for _ in range(40):
        s = problem.initial_state(rng)
        total = 0.0
        for _ in range(3):
            r = problem.step(s, planner.plan(s, None, rng).action, rng)
            total += r.reward
            s = r.state
            if r.terminal:
                break
        assert r.terminal == "lane"
        returns.append(total)
    assert 0.6 < np.mean(returns) <= 1.0
    with pytest.raises(ValueError, match="not legal"):
        problem.step(problem.initial_state(rng), 2, rng)


@pytest.mark.parametrize("confident", [False, True])
def test_pomcpow_tiger(confident: bool) -> None:
    """Uniform belief: listen; tiger surely behind the left door: open the right one."""
    problem = TigerPOMDP()
    planner = make_planner("pomcpow", problem, PlannerSettings(iterations=3000, depth=5, c=10.0))
    rng = np.random.default_rng(1)
    obs = problem.initial_state(rng).observation()
    d = planner.plan(obs, toy.TigerBelief(p_left=1.0 if confident else 0.5), rng)
    assert d.action == (toy.TIGER_OPEN_RIGHT if confident else toy.TIGER_LISTEN)


def test_tiger_listens_until_sure_then_escapes() -> None:
    """Plan, step, update the belief with the action and the next observation (the episode loop): POMCPOW listens
    until its belief is firm and then opens the other door, escaping far more often than the 50 % of guessing."""
    problem = TigerPOMDP()
    planner = make_planner("pomcpow", problem, PlannerSettings(iterations=1000, depth=5, c=10.0))
    rng = np.random.default_rng(2)
    escaped = 0
    n = 12
    for _ in range(n):
        s = problem.initial_state(rng)
        belief = toy.TigerBelief()
        for _ in range(10):
            obs = s.observation()
            p_left = belief.p_left
            a = planner.plan(obs, belief, rng).action
            r = problem.step(s, a, rng)
            belief.update(obs, a, r.state.observation(), rng)
            if a != toy.TIGER_LISTEN:
                assert abs(p_left - 0.5) > 0.3, "a door is opened only on a firm belief"
                assert a == (toy.TIGER_OPEN_RIGHT if p_left > 0.5 else toy.TIGER_OPEN_LEFT)
                assert belief.p_left == 0.5, "an opened door starts over"
                escaped += r.reward == toy.TIGER_ESCAPE_REWARD
                break
            s = r.state
    assert escaped >= 10


def busy_state(seed: int = 5, rho: float = 0.0):
    model = LaneChangeModel(ModelSettings(rho=rho))
    streams = EpisodeStreams.from_seed(seed)
    return model, model.initial_state(streams.scene), streams


def plan_tree(name: str, rho: float = 0.0, iterations: int = 300, seed: int = 5, rollouts: bool = False):
    model, s, streams = busy_state(seed, rho)
    planner = make_planner(name, model, PlannerSettings(iterations=iterations, depth=15, collect_rollouts=rollouts))
    belief = None
    if planner.belief_kind is not None:
        belief = make_belief(planner.belief_kind, model.settings, s, streams.filter)
    view = s if planner.needs_true_state else s.observation()
    return planner.plan(view, belief, np.random.default_rng(seed)), s, belief, model


@pytest.mark.parametrize("name", ["omniscient", "pomcpow"])
def test_tree_record_consistent_and_widening_bounded(name: str) -> None:
    d, s, _, model = plan_tree(name, rollouts=True)
    t = d.tree
    n = len(t["kind"])
    parent = t["parent"].astype(int)
    assert parent[0] == -1 and (parent[1:] >= 0).all() and (parent < n).all()
    kids = parent[1:]
    assert (t["kind"][kids] != t["kind"][1:]).all(), "state and action nodes alternate"
    child_sum = np.zeros(n)
    np.add.at(child_sum, parent[1:], t["visits"][1:])
    is_a = t["kind"] == KIND_ACTION
    assert np.array_equal(child_sum[is_a], t["visits"][is_a]), "an action's visits equal its children's"
    assert child_sum[0] == t["visits"][0], "the root's visits equal its actions'"
    is_s = t["kind"] == KIND_STATE
    assert (child_sum[is_s] <= t["visits"][is_s]).all()
    nchild = np.zeros(n)
    np.add.at(nchild, parent[1:], 1)
    st = PlannerSettings()
    assert (nchild[is_a] <= st.k * t["visits"][is_a] ** st.alpha + 1).all()
    assert d.n.sum() == t["visits"][0] == 300
    mask, _, _ = model.actions(s)
    assert mask[d.action]
    assert set(np.flatnonzero(d.n > 0)) <= set(np.flatnonzero(mask)), "only legal actions are expanded"
    j = tree_to_json(t, max_nodes=50)
    assert j["n_nodes"] == 50 and len(j["parent"]) == 50
    assert t["rollout_x"].shape[0] == len(t["rollout_node"]) > 0


def test_tree_json_of_large_arrays_is_exact_when_converted_in_pieces() -> None:
    """tree_to_json converts rollouts CLEAN_CHUNK scalars at a time (issue 19, item 2); the lists are the same as one
    conversion's, with every NaN / inf as None, across chunk edges and for a ragged last chunk."""
    rng = np.random.default_rng(0)
    rollouts = rng.normal(size=(3 * CLEAN_CHUNK // 41 + 7, 41))
    rollouts.flat[::13] = np.nan
    rollouts.flat[5::17] = -np.inf
    tree = {
        "kind": np.zeros(2, np.int8),
        "depth": np.zeros(2, np.int16),
        "value": np.array([1.5, np.nan]),
        "rollout_node": np.arange(len(rollouts), dtype=np.int32) % 2,
        "rollout_x": rollouts,
    }
    out = tree_to_json(tree)
    assert out["value"] == [1.5, None]
    assert out["rollout_node"] == [i % 2 for i in range(len(rollouts))]
    assert out["rollout_x"] == [[float(v) if np.isfinite(v) else None for v in row] for row in rollouts]


def test_unvisited_actions_tried_before_any_repeat() -> None:
    model, s, _ = busy_state()
    mask, _, _ = model.actions(s)
    k = int(mask.sum())
    d = make_planner("omniscient", model, PlannerSettings(iterations=k, depth=10)).plan(
        s, None, np.random.default_rng(0)
    )
    assert (d.n[mask] == 1).all()


def test_qmdp_draws_a_fresh_state_per_iteration_and_omniscient_uses_truth() -> None:
    dq, s, _, model = plan_tree("qmdp")
    do, _, _, _ = plan_tree("omniscient")
    c = int(s.others()[0])
    true_agg = aggressiveness(s.theta[c], model.settings)
    for d, fresh in ((dq, True), (do, False)):
        t = d.tree
        first = (t["kind"] == KIND_STATE) & (t["depth"] == 1) & (t["ids"][:, c] == s.ids[c])
        vals = t["agg"][first, c]
        assert len(vals) > 5
        if fresh:
            assert np.std(vals) > 0.02
        else:
            assert np.allclose(vals, true_agg)


def test_naive_mdp_redraws_behaviour_every_step() -> None:
    d, s, _, _ = plan_tree("naive-mdp")
    t = d.tree
    c = int(s.others()[0])
    deep = np.flatnonzero((t["kind"] == KIND_STATE) & (t["depth"] == 2) & (t["ids"][:, c] == s.ids[c]))
    assert len(deep) > 0
    grand = t["parent"][t["parent"][deep]]
    assert (t["agg"][deep, c] != t["agg"][grand, c]).mean() > 0.9


def test_assume_normal_and_mean_state_roots() -> None:
    d, s, _, model = plan_tree("assume-normal")
    t = d.tree
    normal = aggressiveness(P.ASSUMED_NORMAL, model.settings)  # the original's normal driver, p = 0.6 (SPEC §7)
    assert P.ASSUMED_NORMAL[P.POLITE] == 0.6
    np.testing.assert_array_equal(np.delete(P.ASSUMED_NORMAL, P.POLITE), np.delete(P.NORMAL, P.POLITE))
    vals = t["agg"][t["kind"] == KIND_STATE][:, 1:]
    assert np.allclose(vals[np.isfinite(vals)], normal)
    d, s, belief, _ = plan_tree("mean-state-mdp")
    assert belief.kind == AGGRESSIVENESS
    mu = belief.mean_u()
    for c in s.others():
        assert d.tree["agg"][0, c] == pytest.approx(mu[c], abs=1e-9)


def one_step_from_the_lane() -> tuple[LaneChangeModel, State]:
    """The ego half-way into the target lane on an empty road: continuing ends the episode on `lane`."""
    settings = ModelSettings(rho=1.0)
    st = State.empty(settings)
    st.y[0] = 3.5
    st.ydot[0] = settings.ydot_lc
    st.v[0] = 30.0
    return LaneChangeModel(settings), st


@pytest.mark.parametrize("name", ["naive-mdp", "naive-mdp-terminal"])
def test_naive_mdp_plans_past_the_lane_only_without_terminal_states(name: str) -> None:
    """SPEC §7: the Naive MDP's tree and rollouts run on through lane entry; its terminal variant stops there."""
    model, st = one_step_from_the_lane()
    planner = make_planner(name, model, PlannerSettings(iterations=200, depth=10))
    t = planner.plan(st, None, np.random.default_rng(0)).tree
    states = np.flatnonzero(t["kind"] == KIND_STATE)
    in_lane = states[t["y"][states, 0] == 4.0]
    assert len(in_lane) > 0
    below = np.isin(t["parent"][t["parent"]], in_lane)  # grandchildren: states after a state in the lane
    assert below.any() == (name == "naive-mdp")


def test_assume_normal_prunes_for_its_single_driver_and_the_world_follows() -> None:
    """SPEC §7: Assume normal prunes lane-change starts with 1.5 x 1.4 = 2.1; its episodes' world uses the same."""
    assert planning_settings("assume-normal", ModelSettings()).lc_follow_acc == pytest.approx(2.1)
    assert planning_settings("qmdp", ModelSettings()).lc_follow_acc == pytest.approx(3.0)
    ep = Episode(EpisodeConfig(planner="assume-normal", seed=3, **SMALL))
    assert ep.world.settings.lc_follow_acc == pytest.approx(2.1)
    rec = ep.run()
    assert rec["terminal"] in ("lane", "distance", "steps")


@pytest.mark.parametrize("rho", [0.0, 0.75, 1.0])
@pytest.mark.parametrize("name", SEARCH)
def test_every_planner_completes_episodes(name: str, rho: float) -> None:
    cfg = EpisodeConfig(planner=name, rho=rho, seed=11, **SMALL)
    ep = Episode(cfg)
    rec = ep.run()
    assert rec["terminal"] in ("lane", "distance", "steps")
    assert rec["steps"] == len(ep.history) >= 1
    assert rec["iterations"] == SMALL["iterations"]


@pytest.mark.parametrize("name", ["pomcpow", "qmdp", "naive-mdp"])
def test_same_seed_same_actions(name: str) -> None:
    runs = []
    for _ in range(2):
        ep = Episode(EpisodeConfig(planner=name, rho=0.5, seed=4, **SMALL))
        ep.run()
        runs.append([h.action for h in ep.history])
    assert runs[0] == runs[1]
    other = Episode(EpisodeConfig(planner=name, rho=0.5, seed=5, **SMALL))
    other.run()
    assert other.state.distance != ep.state.distance


def test_registry_and_belief_kinds() -> None:
    assert set(SEARCH) | {"heuristic"} == set(PLANNER_NAMES)
    m0 = LaneChangeModel(ModelSettings(rho=0.0))
    m1 = LaneChangeModel(ModelSettings(rho=1.0))
    st = PlannerSettings(iterations=10)
    assert make_planner("qmdp", m0, st).belief_kind == JOINT
    assert make_planner("pomcpow", m1, st).belief_kind == AGGRESSIVENESS
    assert make_planner("mean-state-mdp", m0, st).belief_kind == AGGRESSIVENESS
    with pytest.raises(ValueError, match="unknown planner"):
        make_planner("nope", m0, st)
    with pytest.raises(ValueError, match="iterations"):
        PlannerSettings(iterations=0)


@pytest.mark.parametrize("rho", [0.0, 1.0])
def test_planners_are_built_from_their_table_rows(rho: float) -> None:
    """make_planner reads the table: belief kind, true-state access and the planning model come from the row."""
    model = LaneChangeModel(ModelSettings(rho=rho))
    for spec in VARIANTS:
        p = make_planner(spec.name, model, PlannerSettings(iterations=10))
        assert p.name == spec.name and p.needs_true_state == spec.needs_true_state
        assert p.belief_kind == spec.belief.kind(model.settings)
        assert (p.belief_kind is None) == (spec.belief is BeliefRule.NONE)
        if spec.search is not Search.NONE:
            assert p.search_model == FreewayModel(redraw=spec.model.redraw)
    assert [v.name for v in VARIANTS if v.needs_true_state] == ["omniscient"]
    assert {v.name for v in VARIANTS if v.model.redraw} == {"naive-mdp", "naive-mdp-terminal"}


@pytest.mark.parametrize("rho", [0.0, 0.5, 1.0])
def test_planner_prior_draws_follow_theta(rho: float) -> None:
    """draw_theta (the planners' prior draws) has uniform marginals and, at ρ = 1, one common aggressiveness."""
    from scipy.stats import kstest

    from lanechange.core.copula import theta_to_u

    st = ModelSettings(rho=rho)
    pv = st.vector()
    rng = np.random.default_rng(3)
    out = np.empty((4000, 8))
    with pcg64.kernel_state(rng) as rs:
        for i in range(len(out)):
            draw_theta(rs, pv, out[i])
    u = theta_to_u(out, st)
    for k in range(8):
        assert kstest(u[:, k], "uniform").pvalue > 1e-3
    if rho == 1.0:
        assert np.allclose(u, u[:, :1])
    elif rho == 0.0:
        assert abs(np.corrcoef(u[:, 0], u[:, 1])[0, 1]) < 0.05
    else:
        assert np.corrcoef(u[:, 0], u[:, 1])[0, 1] > 0.3


def test_fast_heuristic_matches_pruned_heuristic() -> None:
    """The rollout's heuristic_pick equals heuristic_choice over the full legal mask, state after state."""
    from lanechange.core.actions import heuristic_pick

    checked = 0
    for seed in range(6):
        model, s, streams = busy_state(seed, rho=0.5)
        for _ in range(60):
            mask, acc, lat = model.actions(s)
            k = model.heuristic(s)
            kp, ap, lp = heuristic_pick(s.data, model.pv)
            assert (kp, ap, lp) == (k, acc[k], lat[k])
            checked += 1
            a = int(np.flatnonzero(mask)[streams.planner.integers(mask.sum())])
            r = model.step(s, a, streams.world)
            if r.terminal:
                break
            s = r.state
    assert checked > 100


def test_world_and_planner_prune_alike_under_expansion() -> None:
    """Domain-robustness runs plan with f = 1 in a world with another f: both must allow the same actions."""
    for f in (0.2, 2.0, 9.13):
        rec = Episode(EpisodeConfig(planner="heuristic", expansion=f, terminate_unsafe=True, seed=0)).run()
        assert rec["steps"] >= 1
    assert ModelSettings(expansion=2.0).vector()[P.P_LC_FOLLOW_ACC] == ModelSettings().vector()[P.P_LC_FOLLOW_ACC]


@njit
def _redraw(s: np.ndarray, pv: np.ndarray, rs: np.ndarray, th: np.ndarray) -> None:
    redraw_all(s, pv, rs, th)


@njit
def _redraw_car_by_car(s: np.ndarray, pv: np.ndarray, rs: np.ndarray, th: np.ndarray) -> None:
    for c in range(1, s.shape[1]):
        if s[P.PRES, c] > 0.5:
            draw_theta(rs, pv, th)
            for k in range(P.N_THETA):
                s[P.TH0 + k, c] = th[k]


@pytest.mark.parametrize("rho", [0.0, 1.0, 0.6])
def test_naive_redraw_draws_what_draw_theta_draws(rho: float) -> None:
    """redraw_all (the Naive MDP's every step) gives each present car the behaviour a draw_theta call per car would,
    and leaves the generator where those calls would: at ρ = 0 and 1 it draws all the cars' uniforms in one pass."""
    pv = ModelSettings(rho=rho).vector()
    st = LaneChangeModel(ModelSettings(rho=rho)).initial_state(np.random.default_rng(4))
    assert 0 < int((st.data[P.PRES, 1:] > 0.5).sum()) < st.capacity - 1  # present and absent slots
    ours, theirs = st.data.copy(), st.data.copy()
    r_ours, r_theirs = np.random.default_rng(9), np.random.default_rng(9)
    th = np.empty(P.N_THETA)
    for _ in range(5):
        with pcg64.kernel_state(r_ours) as rs:
            _redraw(ours, pv, rs, th)
        with pcg64.kernel_state(r_theirs) as rs:
            _redraw_car_by_car(theirs, pv, rs, th)
    np.testing.assert_array_equal(ours, theirs)
    assert not np.array_equal(ours, st.data)
    assert r_ours.random() == r_theirs.random()
