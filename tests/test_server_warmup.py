"""Cold start without silence (issue 21 item 6), against a real uvicorn on loopback: while the warm-up compiles,
the page loads, GET /api/warmup says what is compiling with progress and an ETA, the UI's banner shows it and keeps
the planner controls disabled until the planner is warm, and an episode create waits for its planner's kernels
(503 + Retry-After naming the warm-up past the wait).  The warm-up's groups here are stand-ins that wait for the
test, so the states are reached deterministically; the real groups are tested in tests/test_jit_cache.py."""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
import uvicorn
from server_helpers import FAST, REPO, free_port, make_settings

from lanechange.server import warmup_routes
from lanechange.server.app import create_app
from lanechange.server.warmup import SIMULATOR, WarmUp

CHROMIUM = "/usr/bin/chromium"


@contextlib.contextmanager
def serving(app) -> Iterator[str]:
    """The app on a free loopback port in a uvicorn thread."""
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=free_port(), log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    started = threading.Event()
    while not started.wait(0.05):
        if server.started:
            started.set()
    try:
        yield f"http://127.0.0.1:{server.config.port}"
    finally:
        server.should_exit = True
        thread.join()


class Gates:
    """A warm-up of two stand-in groups (simulator, then pomcpow), each finishing when the test opens its gate."""

    def __init__(self) -> None:
        self.gates = {SIMULATOR: threading.Event(), "pomcpow": threading.Event()}
        self.warmup = WarmUp([(name, gate.wait) for name, gate in self.gates.items()])

    def open(self, name: str) -> None:
        self.gates[name].set()

    def wait_running(self, client: httpx.Client, name: str) -> dict:
        """Poll /api/warmup until group `name` is the one running (the groups before it done)."""
        while True:
            st = client.get("/api/warmup").json()
            if st["current"] == name:
                return st


@pytest.fixture
def app(tmp_path: Path):
    return create_app(make_settings(tmp_path, static_dir=str(REPO / "static")))


def test_warmup_progress_and_episode_gating(app, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(warmup_routes, "WAIT_S", 0.0)  # answer 503 at once instead of waiting
    g = Gates()
    body = {"planner": "pomcpow", "seed": 1, "settings": FAST}
    with serving(app) as url, httpx.Client(base_url=url, timeout=60) as c:
        app.state.warmup = g.warmup.start()
        assert "js/warmup.js" in c.get("/").text  # the page loads at once
        st = g.wait_running(c, SIMULATOR)
        assert st["ready"] is False and st["total"] == 2 and st["current"] == SIMULATOR
        assert st["eta_s"] is not None and st["eta_s"] > 0
        assert "pomcpow" not in st["planners_ready"] and c.get("/health").json()["warming"] is True

        r = c.post("/api/episodes", json=body)
        assert r.status_code == 503 and int(r.headers["Retry-After"]) >= 1
        assert "warm-up" in r.json()["detail"] and "/api/warmup" in r.json()["detail"]

        g.open(SIMULATOR)
        st = g.wait_running(c, "pomcpow")
        assert st["done"] == 1 and "heuristic" in st["planners_ready"]
        assert "pomcpow" not in st["planners_ready"] and st["groups"][0]["state"] == "done"
        assert c.post("/api/episodes", json={**body, "planner": "heuristic"}).status_code == 201
        assert c.post("/api/episodes", json=body).status_code == 503

        g.open("pomcpow")
        g.warmup.wait()
        st = c.get("/api/warmup").json()
        assert st["ready"] is True and st["eta_s"] == 0 and "pomcpow" in st["planners_ready"]
        assert c.get("/health").json()["warming"] is False
        assert c.post("/api/episodes", json=body).status_code == 201


def test_a_create_waits_for_its_planner_while_warming(app) -> None:
    """Within WAIT_S the create simply waits for the planner's kernels, then succeeds."""
    g = Gates()
    with serving(app) as url, httpx.Client(base_url=url, timeout=60) as c:
        app.state.warmup = g.warmup.start()
        result: dict[str, int] = {}
        body = {"planner": "pomcpow", "seed": 1, "settings": FAST}
        t = threading.Thread(target=lambda: result.update(code=c.post("/api/episodes", json=body).status_code))
        t.start()
        g.open(SIMULATOR)
        g.open("pomcpow")
        t.join()
        assert result["code"] == 201


@pytest.mark.skipif(not Path(CHROMIUM).exists(), reason=f"{CHROMIUM} is missing (apt-get install chromium)")
def test_the_page_shows_the_warm_up_and_enables_the_planner_when_ready(app) -> None:
    sync_api = pytest.importorskip("playwright.sync_api")
    g = Gates()
    with serving(app) as url, sync_api.sync_playwright() as p:
        app.state.warmup = g.warmup.start()
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--headless", "--no-sandbox", "--disable-gpu"])
        page = browser.new_page()
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(url + "/#/inspector")
        page.wait_for_selector("select[name=planner] option[value=pomcpow]", state="attached")
        page.select_option("select[name=planner]", "pomcpow")
        banner = page.locator("#warmup-banner")
        banner.wait_for(state="visible")
        page.wait_for_function("document.querySelector('#warmup-banner').textContent.includes('compiling simulator')")
        assert "0/2 groups done" in banner.text_content() and "left" in banner.text_content()
        assert page.is_disabled("#create-episode")

        g.open(SIMULATOR)
        page.wait_for_function("document.querySelector('#warmup-banner').textContent.includes('1/2 groups done')")
        assert page.is_disabled("#create-episode")  # pomcpow is still compiling
        page.select_option("select[name=planner]", "heuristic")
        page.wait_for_function("!document.querySelector('#create-episode').disabled")  # heuristic is warm
        page.select_option("select[name=planner]", "pomcpow")
        page.wait_for_function("document.querySelector('#create-episode').disabled")

        g.open("pomcpow")
        page.wait_for_function("document.querySelector('#warmup-banner').textContent.includes('kernels ready')")
        page.wait_for_function("!document.querySelector('#create-episode').disabled")
        browser.close()
        assert errors == []
