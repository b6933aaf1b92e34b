"""The server accepts what its OpenAPI schema says (issue 19, D9): integral numbers written as floats are integers,
empty grid lists are refused by the schema itself, the seed's bound reads the same as a double (2⁶³ − 1 in, 2⁶³ out),
planner names are enums, and a wrong method on an API path is 405 with every method of the path in Allow."""

from __future__ import annotations

from fastapi.testclient import TestClient
from server_helpers import FAST, make_settings

from lanechange.core.bounds import EPISODE_BOUNDS, SEED_MAX
from lanechange.server.app import create_app


def test_the_contract_and_the_server_agree(tmp_path):
    (tmp_path / "static").mkdir()
    (tmp_path / "static" / "index.html").write_text("<p>ui</p>")
    with TestClient(create_app(make_settings(tmp_path))) as c:
        created = c.post("/api/episodes", json={"planner": "heuristic", "seed": 3.0, "settings": FAST})
        assert created.status_code == 201, created.text
        eid = created.json()["id"]
        stepped = c.post(f"/api/episodes/{eid}/step", json={"n": 2.0})
        assert stepped.status_code == 200 and len(stepped.json()["steps"]) == 2, stepped.text
        half = c.post(f"/api/episodes/{eid}/step", json={"n": 2.5})
        assert half.status_code == 422 and half.json()["errors"][0]["field"] == "n"
        assert c.post(f"/api/episodes/{eid}/step", json={"n": True}).status_code == 422
        schemas = c.get("/openapi.json").json()["components"]["schemas"]
        job = schemas["JobCreate"]["properties"]
        assert all(job[k]["anyOf"][0]["minItems"] == 1 for k in ("planners", "lams", "rhos", "expansions"))
        names = schemas["EpisodeCreate"]["properties"]["planner"]["enum"]
        assert names == [p["name"] for p in c.get("/api/planners").json()["planners"]]
        assert c.post("/api/episodes", json={"planner": "nosuch"}).status_code == 422
        listed = job["planners"]["anyOf"]
        assert listed[0]["items"]["enum"] == names and listed[0]["uniqueItems"] and listed[1]["items"]["const"] == "all"
        for planners in (["nosuch"], ["qmdp", "qmdp"]):
            refused = c.post("/api/jobs", json={"planners": planners})
            assert refused.status_code == 422 and refused.json()["errors"][0]["field"] == "planners", refused.text
        for seed in (schemas["EpisodeCreate"]["properties"]["seed"], job["seed"]["anyOf"][0]):
            assert seed["maximum"] == SEED_MAX and float(SEED_MAX) == SEED_MAX  # exact as a double (issue 28)
        for grid, bound in (("lams", "lam"), ("rhos", "rho"), ("plan_rhos", "plan_rho"), ("expansions", "expansion")):
            items = next(b for b in job[grid]["anyOf"] if b.get("type") == "array")["items"]
            assert (items["minimum"], items["maximum"]) == (EPISODE_BOUNDS[bound].lo, EPISODE_BOUNDS[bound].hi)
        top = c.post("/api/episodes", json={"planner": "heuristic", "seed": SEED_MAX, "settings": FAST})
        assert top.status_code == 201, top.text
        for path, body in (("/api/episodes", {"planner": "heuristic"}), ("/api/jobs", {"planners": ["qmdp"]})):
            over = c.post(path, json={**body, "seed": SEED_MAX + 1})
            assert over.status_code == 422 and over.json()["errors"][0]["field"] == "seed", over.text
        wrong = c.get(f"/api/episodes/{eid}/step")
        assert wrong.status_code == 405 and wrong.headers["allow"] == "POST"
        assert c.put("/api/jobs").headers["allow"] == "GET, POST"
        assert c.get("/").text == "<p>ui</p>" and c.post("/").status_code in (404, 405)
