"""The API key is checked before the body is parsed (issue 19, D8): without the key every mutating request is 401,
whatever its body; with it, a malformed body is the usual 422 naming the body."""

from __future__ import annotations

from fastapi.testclient import TestClient
from server_helpers import make_settings

from lanechange.server.app import create_app


def test_key_is_checked_before_the_body(tmp_path):
    app = create_app(make_settings(tmp_path, api_key="k"))
    with TestClient(app) as c:
        for method, path in (("POST", "/api/jobs"), ("POST", "/api/episodes"), ("POST", "/api/episodes/x/step")):
            for body in (b"{bad", b'{"planner": "qmdp"}', b"\\xff" * 10):
                r = c.request(method, path, content=body, headers={"Content-Type": "application/json"})
                assert r.status_code == 401 and r.headers["www-authenticate"] == "ApiKey", (path, body, r.text)
                assert r.json()["detail"] == "missing or wrong X-API-Key header"
        wrong = c.post("/api/jobs", content=b"{bad", headers={"X-API-Key": "nope"})
        assert wrong.status_code == 401
        bad = c.post("/api/jobs", content=b"{bad", headers={"X-API-Key": "k", "Content-Type": "application/json"})
        assert bad.status_code == 422 and bad.json()["errors"][0]["field"] == "body"
        assert c.get("/health").status_code == 200  # reads need no key
