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


def test_undeclared_methods_are_405_before_the_key_and_bad_utf8_is_400(tmp_path):
    """Issue 28: a method no route declares answered 401 (schemathesis ST204) where the router's 405 says more and
    needs no key; a body that is not UTF-8, sent without a JSON Content-Type, was a 422 instead of the 400 naming
    `body` that the same body gets with one."""
    with TestClient(create_app(make_settings(tmp_path, api_key="k"))) as c:
        for method, path in (("PUT", "/api/jobs"), ("PATCH", "/api/episodes"), ("DELETE", "/api/planners")):
            r = c.request(method, path)
            assert r.status_code == 405 and "allow" in r.headers, (method, path, r.status_code)
        assert c.post("/api/jobs").status_code == 401  # a declared method still needs the key first
        for headers in ({}, {"Content-Type": "application/json"}):
            r = c.post("/api/episodes", content=b'{"planner": "\xff\xfe"}', headers={"X-API-Key": "k", **headers})
            assert r.status_code == 400 and r.json()["errors"][0]["field"] == "body", (headers, r.text)
