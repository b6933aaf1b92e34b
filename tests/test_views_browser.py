"""Browser end-to-end tests: Playwright (sync API) driving Debian's chromium against a real `lanechange serve`.

Screenshots go to artifacts/ (gitignored).  Skipped, with the reason, when /usr/bin/chromium is absent (`.ci/run`
installs it).
"""

from __future__ import annotations

import os
from pathlib import Path

import httpx
import pytest
from server_helpers import REPO, LiveServer

CHROMIUM = os.environ.get("LANECHANGE_CHROMIUM", "/usr/bin/chromium")
ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
ARTIFACTS = REPO / "artifacts"

pytestmark = [
    pytest.mark.skipif(not Path(CHROMIUM).exists(), reason=f"{CHROMIUM} is missing (apt-get install chromium)"),
]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    db = tmp_path_factory.mktemp("e2e") / "jobs.sqlite"
    with LiveServer(db, env={"LANECHANGE_START_VIEWS": "1"}) as srv:
        yield srv


@pytest.fixture(scope="module")
def browser():
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


@pytest.fixture
def page(browser):
    ctx = browser.new_context(viewport={"width": 1440, "height": 960})
    pg = ctx.new_page()
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    pg.errors = errors
    yield pg
    ctx.close()
    assert errors == [], errors


def shot(page, name: str) -> None:
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / name), full_page=True)


def test_inspector_steps_and_draws_the_tree(server, page):
    page.goto(server.url + "/#/inspector")
    page.wait_for_selector("select[name=planner] option[value=omniscient]", state="attached")
    page.select_option("select[name=planner]", "omniscient")
    page.fill("input[name=iterations]", "60")
    page.fill("input[name=seed]", "3")
    page.click("#create-episode")
    page.wait_for_function("document.querySelector('#episode-id').textContent.length > 0")
    for k in range(1, 4):
        page.click("#step-btn")
        page.wait_for_function(f"document.querySelector('#scene').dataset.step === '{k}'", timeout=60_000)
    segments = int(page.get_attribute("#scene", "data-segments"))
    values = int(page.get_attribute("#scene", "data-values"))
    assert segments > 0 and values > 0
    assert page.get_attribute("#metrics", "data-steps") == "3"
    assert page.locator("#qtable tr.chosen").count() == 1
    assert page.locator("#beliefs .belief").count() >= 1
    # The recording link serves a .rrd; the rerun viewer link points at it on the same origin.
    href = page.get_attribute("#rrd-link", "href")
    r = httpx.get(server.url + href, timeout=120)
    assert r.status_code == 200 and len(r.content) > 1000
    assert "/rerun/?url=" in page.get_attribute("#rerun-link", "href")
    shot(page, "inspector.png")


def test_bad_lambda_shows_the_api_message_by_the_field(server, page):
    page.goto(server.url + "/#/inspector")
    page.wait_for_selector("select[name=planner] option", state="attached")
    page.fill("input[name=lam]", "-1")
    page.click("#create-episode")
    page.wait_for_function("document.querySelector('[data-error-for=lam]').textContent.length > 0")
    msg = page.text_content("[data-error-for=lam]")
    assert "greater than or equal to 0" in msg
    assert "invalid" in page.get_attribute("input[name=lam]", "class")
    assert page.text_content("[data-error-for=rho]") == ""
    shot(page, "inspector-error.png")


def test_tiny_job_reaches_done_and_shows_its_plot(server, page):
    page.goto(server.url + "/#/jobs")
    page.select_option("select[name=study]", "custom")
    page.fill("input[name=planners]", "heuristic")
    page.fill("input[name=lams]", "1, 2")  # two cells of one episode: 2 episodes, and a Pareto plot
    page.fill("input[name=episodes]", "1")
    page.click("#submit-job")
    page.wait_for_function("/^#\\/jobs\\/\\d+$/.test(location.hash)")
    job_id = page.evaluate("location.hash.split('/')[2]")
    page.wait_for_function("document.querySelector('#job-status').dataset.status === 'done'", timeout=90_000)
    page.wait_for_selector("#plots figure img")
    page.wait_for_function(
        "Array.from(document.querySelectorAll('#plots img')).every(i => i.complete && i.naturalWidth > 0)"
    )
    assert page.locator("#cells-table tr").count() == 3  # header and two cells
    shot(page, "job-results.png")
    # Open the plot.
    src = page.get_attribute("#plots figure a", "href")
    page.goto(server.url + src)
    assert page.locator("svg").count() >= 1
    # Back on the list, the job is there and done.
    page.goto(server.url + "/#/jobs")
    page.wait_for_selector(f"#jobs-table tr[data-job='{job_id}'] .status-done")
    csv = httpx.get(f"{server.url}/api/jobs/{job_id}/episodes?format=csv", timeout=30)
    assert csv.status_code == 200 and csv.text.count("\n") == 3
    shot(page, "jobs.png")


def test_job_form_errors_by_field(server, page):
    page.goto(server.url + "/#/jobs")
    page.fill("input[name=episodes]", "0")
    page.click("#submit-job")
    page.wait_for_function("document.querySelector('[data-error-for=episodes]').textContent.length > 0")
    assert "greater than or equal to 1" in page.text_content("[data-error-for=episodes]")
