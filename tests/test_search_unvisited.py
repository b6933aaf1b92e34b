"""The original's UCB for unvisited actions (issue 22 item 6): the selection rule on a hand-built node, and the
setting through the planners' public interface and the episode configuration."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lanechange.core import params as P
from lanechange.core.bounds import ConfigError
from lanechange.core.episode import EpisodeConfig, run_episode
from lanechange.core.model import LaneChangeModel
from lanechange.core.planners import PlannerSettings, make_planner
from lanechange.core.planners.search import alloc_actions, alloc_nodes, ucb_select
from lanechange.core.rng import EpisodeStreams
from lanechange.core.settings import ModelSettings

C_UCB = 8.0


def test_original_order_is_acceleration_fastest_then_brake() -> None:
    """Multilane.jl's product(accels, lane_changes): right lane changes first (acc -1, 0, +1), then keep, then left."""
    names = [P.ACTION_NAMES[k] for k in P.ORIGINAL_ACTION_ORDER]
    assert names[:4] == ["acc-1/right", "acc+0/right", "acc+1/right", "acc-1/keep"]
    assert names[-1] == "brake"
    assert sorted(P.ORIGINAL_ACTION_ORDER) == list(range(P.N_ACTIONS))
    assert all(P.ORIGINAL_ACTION_ORDER[P.ORIGINAL_RANK[k]] == k for k in range(P.N_ACTIONS))


def _node(actions: list[int], visits: list[int], q: list[float]):
    """Node 0 expanded with action children `actions` (our indices, ascending as expand() stores them)."""
    nodes, acts = alloc_nodes(2, P.NF, 2), alloc_actions(P.N_ACTIONS)
    nodes.first_action[0] = 0
    nodes.n_actions[0] = len(actions)
    nodes.visits[0] = sum(visits) + 1  # the default rule reads the node's count; the original sums its actions'
    for i, (k, n, v) in enumerate(zip(actions, visits, q, strict=True)):
        acts.action[i], acts.visits[i], acts.q[i], acts.parent[i] = k, n, v, 0
    return nodes, acts


def _pick(actions: list[int], visits: list[int], q: list[float], original: bool, c: float = C_UCB) -> int:
    nodes, acts = _node(actions, visits, q)
    return int(acts.action[ucb_select(0, nodes, acts, c, original)])


def test_first_selection_takes_the_first_action_in_the_original_order() -> None:
    """No visits yet: every action scores q = 0, the tie keeps the first in the original's order."""
    legal = [1, 3, 4, 9]  # acc-1/keep, acc+0/right, acc+0/keep, brake
    assert _pick(legal, [0, 0, 0, 0], [0.0] * 4, original=False) == 1  # SPEC: the first unvisited, our order
    assert _pick(legal, [0, 0, 0, 0], [0.0] * 4, original=True) == 3  # acc+0/right comes before acc-1/keep


def test_second_selection_scores_unvisited_actions_zero() -> None:
    """After one visit log(1) = 0: the visited action scores its q, an unvisited one 0 (not +inf)."""
    legal = [1, 3, 4, 9]
    # The visited action's q is positive: it is chosen again (the default would try another).
    assert _pick(legal, [0, 1, 0, 0], [0.0, 2.5, 0.0, 0.0], original=True) == 3
    assert _pick(legal, [0, 1, 0, 0], [0.0, 2.5, 0.0, 0.0], original=False) == 1
    # Negative: the first unvisited action in the original order (acc-1/keep) beats it.
    assert _pick(legal, [0, 1, 0, 0], [0.0, -2.5, 0.0, 0.0], original=True) == 1


def test_from_the_third_selection_unvisited_actions_score_inf() -> None:
    legal = [1, 3, 4, 9]
    visits, q = [1, 1, 0, 0], [5.0, 7.0, 0.0, 0.0]
    assert _pick(legal, visits, q, original=True) == 4  # log(2) > 0: the first unvisited in the original order
    # Everything visited: plain UCB1 with log(total action visits); a tie keeps the first in the original order.
    assert _pick(legal, [2, 2, 2, 2], [1.0, 1.0, 0.5, 1.0], original=True) == 3
    assert _pick(legal, [2, 2, 2, 2], [1.0, 1.0, 0.5, 1.0], original=False) == 1
    # c = 0 (MCTS.jl): every action scores its q, unvisited ones their 0.
    assert _pick(legal, [3, 1, 0, 0], [-1.0, -2.0, 0.0, 0.0], original=True, c=0.0) == 4


def _root():
    model = LaneChangeModel(ModelSettings())
    streams = EpisodeStreams.from_seed(5)
    return model, model.initial_state(streams.scene)


def test_planner_setting_changes_the_root_visits() -> None:
    """Two iterations from the root: the default visits two legal actions once each (the first two in our order);
    the original's rule visits the first action of its own order, then again unless its value is negative."""
    model, s = _root()
    mask, _, _ = model.actions(s)
    legal = np.flatnonzero(mask)
    first = next(int(k) for k in P.ORIGINAL_ACTION_ORDER if mask[k])
    second = next(int(k) for k in P.ORIGINAL_ACTION_ORDER if mask[k] and k != first)
    d_inf = make_planner("omniscient", model, PlannerSettings(iterations=2, depth=10)).plan(
        s, None, np.random.default_rng(0)
    )
    assert list(np.flatnonzero(d_inf.n)) == list(legal[:2])
    d = make_planner("omniscient", model, PlannerSettings(iterations=2, depth=10, unvisited="original")).plan(
        s, None, np.random.default_rng(0)
    )
    if d.n[first] == 2:
        assert d.q[first] >= 0.0
    else:
        assert d.n[first] == 1 and d.n[second] == 1 and d.q[first] < 0.0
    assert d.n.sum() == 2


def test_episode_configuration_accepts_the_setting() -> None:
    """Through EpisodeConfig (what the CLI, the sweep spec and the API build): a POMCPOW episode runs with it, and a
    bad value is a ConfigError naming the field."""
    rec = run_episode(EpisodeConfig(planner="pomcpow", seed=3, iterations=20, depth=8, unvisited="original"))
    assert rec["steps"] > 0
    with pytest.raises(ConfigError, match="unvisited"):
        EpisodeConfig(unvisited="zero")
    with pytest.raises(ValueError, match="unvisited"):
        PlannerSettings(unvisited="zero")


def test_the_cli_accepts_the_setting(tmp_path, capsys) -> None:
    """`lanechange episode --unvisited original` plans with it; `sweep --unvisited original` stores it in the job's
    spec (a job of its own: another hash than the default's); a bad value exits 2."""
    from lanechange.cli.main import main
    from lanechange.jobs.store import Store

    argv = ["episode", "--planner", "omniscient", "--iterations", "5", "--depth", "5", "--seed", "2", "--json"]
    assert main([*argv, "--unvisited", "original"]) == 0
    assert json.loads(capsys.readouterr().out)["steps"] > 0
    db = str(tmp_path / "j.sqlite")
    sweep = ["sweep", "--planners", "heuristic", "--episodes", "1", "--workers", "1", "--quiet", "--json", "--db", db]
    assert main([*sweep, "--unvisited", "original"]) == 0
    job_id = json.loads(capsys.readouterr().out)["job_id"]
    assert Store(db).job_spec(job_id).unvisited == "original"
    assert main(sweep) == 0 and json.loads(capsys.readouterr().out)["job_id"] != job_id
    with pytest.raises(SystemExit) as exc:
        main([*argv, "--unvisited", "zero"])
    assert exc.value.code == 2
