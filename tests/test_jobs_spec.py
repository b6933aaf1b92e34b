"""Job specs: presets (SPEC §8 grids), cells and seeds, hashing, validation errors naming the field."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from lanechange.cli.main import main
from lanechange.core.bounds import SEED_MAX
from lanechange.jobs.spec import PAPER_PLANNERS, JobSpec, parse_spec, spec_error_message

PAPER = {"known_planners": PAPER_PLANNERS}  # presets name the paper planners; validate them without running any


def test_presets_have_the_spec_grids():
    pareto = parse_spec({"study": "pareto"}, context=PAPER)
    assert pareto.planners == list(PAPER_PLANNERS)
    assert pareto.lams == [0.5, 1, 2, 4, 8] and pareto.rhos == [0, 1, 0.75] and pareto.expansions == [1.0]
    assert pareto.n_cells == 6 * 5 * 3
    assert all(c.rho_plan == c.rho_sim and not c.terminate_unsafe for c in pareto.cells())

    corr = parse_spec({"study": "correlation"}, context=PAPER)
    assert corr.lams == [0.0] and corr.rhos == pytest.approx([0, 0.2, 0.4, 0.6, 0.8, 1.0])
    assert all(c.terminate_unsafe for c in corr.cells())

    rob = parse_spec({"study": "correlation-robustness"}, context=PAPER)
    assert set(rob.planners) == {"pomcpow", "qmdp"} and rob.plan_rhos == [0.0, 1.0]
    assert rob.n_cells == 2 * 6 * 2
    assert {(c.rho_sim, c.rho_plan) for c in rob.cells() if c.planner == "qmdp"} == {
        (r, p) for r in rob.rhos for p in (0.0, 1.0)
    }

    dom = parse_spec({"study": "domain-robustness"}, context=PAPER)
    assert dom.rhos == [0.75] and dom.expansions == pytest.approx([0.2 * i for i in range(1, 11)])
    cfg = dom.episode_config(dom.cells()[3], 0)
    assert cfg.expansion == pytest.approx(0.8) and cfg.plan_expansion == 1.0 and cfg.rho == cfg.plan_rho == 0.75


def test_flags_override_a_preset_and_all_means_the_paper_planners():
    spec = parse_spec({"study": "pareto", "rhos": "0,1", "planners": "all", "episodes": 7}, context=PAPER)
    assert spec.rhos == [0.0, 1.0] and spec.lams == [0.5, 1, 2, 4, 8] and spec.planners == list(PAPER_PLANNERS)
    assert spec.total_episodes == 6 * 5 * 2 * 7


def test_cells_and_common_random_numbers():
    spec = parse_spec({"planners": "heuristic", "lams": [1, 2], "rhos": [0, 1], "episodes": 4, "seed": 100})
    cells = spec.cells()
    assert [c.index for c in cells] == [0, 1, 2, 3]
    assert [c.key() for c in cells] == [
        ("heuristic", 1.0, 0.0, 0.0, 1.0),
        ("heuristic", 1.0, 1.0, 1.0, 1.0),
        ("heuristic", 2.0, 0.0, 0.0, 1.0),
        ("heuristic", 2.0, 1.0, 1.0, 1.0),
    ]
    # Episode k of every cell uses seed base + k.
    assert {spec.episode_config(c, 3).seed for c in cells} == {103}
    cfg = spec.episode_config(cells[1], 0)
    assert (cfg.planner, cfg.lam, cfg.rho, cfg.plan_rho, cfg.seed) == ("heuristic", 1.0, 1.0, 1.0, 100)
    assert not cfg.collect_tree and not cfg.collect_rollouts


def test_hash_is_stable_and_distinguishes_specs():
    a = parse_spec({"planners": ["heuristic"], "lams": "1,2", "episodes": 3})
    b = parse_spec({"study": "custom", "planners": "heuristic", "lams": [1.0, 2.0], "episodes": 3, "seed": 0})
    c = parse_spec({"planners": ["heuristic"], "lams": "1,2", "episodes": 4})
    assert a.spec_hash() == b.spec_hash() != c.spec_hash()
    assert JobSpec.model_validate_json(a.canonical_json()) == a


def test_negative_zero_is_the_same_grid_value():
    """Issue 28: `lams: [-0.0]` and `[0.0]` made two jobs of one grid (two canonical JSONs, two hashes)."""
    for field in ("lams", "rhos", "plan_rhos"):
        neg = parse_spec({"planners": ["heuristic"], field: [-0.0]})
        pos = parse_spec({"planners": ["heuristic"], field: [0.0]})
        assert neg.spec_hash() == pos.spec_hash() and "-0.0" not in neg.canonical_json(), field


def test_unvisited_setting_reaches_the_episodes_and_leaves_default_hashes_alone():
    """Issue 22 item 6: the default ("inf") is not in the canonical JSON, so specs stored before the setting existed
    keep their hash; "original" is a different job and reaches every episode's configuration."""
    plain = parse_spec({"planners": ["heuristic"]})
    assert "unvisited" not in plain.canonical_json()
    assert parse_spec({"planners": ["heuristic"], "unvisited": "inf"}).spec_hash() == plain.spec_hash()
    orig = parse_spec({"planners": ["heuristic"], "unvisited": "original"})
    assert orig.spec_hash() != plain.spec_hash()
    assert JobSpec.model_validate_json(orig.canonical_json()) == orig
    assert orig.episode_config(orig.cells()[0], 0).unvisited == "original"
    assert plain.episode_config(plain.cells()[0], 0).unvisited == "inf"


@pytest.mark.parametrize(
    ("data", "field", "text"),
    [
        ({"planners": []}, "planners", "must not be empty"),
        ({"planners": "heuristic,nosuch"}, "planners", "unknown planner 'nosuch'"),
        ({"lams": []}, "lams", "must not be empty"),
        ({"lams": [-1]}, "lams", "must be in [0, 1e+06], got -1"),
        ({"lams": [1e308]}, "lams", "must be in [0, 1e+06]"),
        ({"rhos": [0, 1.5]}, "rhos", "[0, 1]"),
        ({"plan_rhos": [-0.1]}, "plan_rhos", "[0, 1]"),
        ({"expansions": [0]}, "expansions", "must be in [0.01, 10], got 0"),
        ({"expansions": [1e308]}, "expansions", "must be in [0.01, 10], got 1e+308"),
        ({"rhos": [0, 0]}, "rhos", "duplicate"),
        ({"episodes": 0}, "episodes", ">= 1"),
        ({"episodes": 10**7}, "episodes", "exceeds the maximum"),
        ({"iterations": 0}, "iterations", "must be in [1, 1000000]"),
        ({"depth": 10**6}, "depth", "must be in [1, 1000]"),
        ({"seed": -1}, "seed", "must be in [0, "),
        ({"seed": SEED_MAX, "episodes": 2}, "seed", "exceeds"),
        ({"study": "nope"}, "study", "Input should be"),
        ({"lams": "a,b"}, "lams", "valid number"),
        ({"bogus": 1}, "bogus", "Extra inputs"),
        ({"unvisited": "zero"}, "unvisited", "must be one of inf, original"),
    ],
)
def test_validation_errors_name_the_field(data, field, text):
    with pytest.raises(ValidationError) as err:
        parse_spec({"planners": ["heuristic"], **data})
    msg = spec_error_message(err.value)
    assert msg.startswith(field) and text in msg, msg


def test_max_episodes_is_configurable(monkeypatch):
    spec = {"planners": "heuristic", "lams": [1, 2], "episodes": 50}
    parse_spec(spec)
    with pytest.raises(ValidationError, match="50 per cell × 2 cells = 100 exceeds the maximum of 99"):
        parse_spec(spec, context={"max_episodes": 99})
    monkeypatch.setenv("LANECHANGE_MAX_EPISODES", "10")
    with pytest.raises(ValidationError, match="maximum of 10"):
        parse_spec(spec)


def test_cli_rejects_bad_values_with_exit_2(tmp_path, capsys):
    db = str(tmp_path / "j.sqlite")
    assert main(["sweep", "--planners", "heuristic", "--rhos", "0,2", "--db", db]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "rhos" in err[0] and "[0, 1]" in err[0]
    assert main(["sweep", "--planners", "heuristic", "--workers", "0", "--db", db]) == 2
    assert "--workers" in capsys.readouterr().err
    assert main(["jobs", "show", "5", "--db", db]) == 2
    assert "no job 5" in capsys.readouterr().err
    assert main(["report", "--job", "x", "--out", str(tmp_path), "--db", db]) == 2
