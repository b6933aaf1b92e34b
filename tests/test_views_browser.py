"""Browser end-to-end tests: Playwright (sync API) driving Debian's chromium against a real `lanechange serve`.

Screenshots go to artifacts/ (gitignored).  Skipped, with the reason, when /usr/bin/chromium is absent (`.ci/run`
installs it).
"""

from __future__ import annotations

import json
from pathlib import Path

import httpx
import pytest
from browser_helpers import ARGS, ARTIFACTS, CHROMIUM, click_ready, local_only, shot
from server_helpers import LiveServer

FAST_UI = {"iterations": 20, "depth": 10}

pytestmark = [
    pytest.mark.skipif(not Path(CHROMIUM).exists(), reason=f"{CHROMIUM} is missing (apt-get install chromium)"),
]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    db = tmp_path_factory.mktemp("e2e") / "jobs.sqlite"
    with LiveServer(db, env={"LANECHANGE_START_VIEWS": "1"}) as srv:
        yield srv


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


def test_inspector_steps_and_draws_the_tree(server, page):
    page.goto(server.url + "/#/inspector")
    page.wait_for_selector("select[name=planner] option[value=omniscient]", state="attached")
    page.select_option("select[name=planner]", "omniscient")
    page.fill("input[name=iterations]", "60")
    page.fill("input[name=seed]", "3")
    click_ready(page, "#create-episode")
    page.wait_for_function("document.querySelector('#episode-id').textContent.length > 0")
    for k in range(1, 4):
        page.click("#step-btn")
        page.wait_for_function(f"document.querySelector('#scene').dataset.step === '{k}'", timeout=60_000)
    segments = int(page.get_attribute("#scene", "data-segments"))
    values = int(page.get_attribute("#scene", "data-values"))
    assert segments > 0 and values > 0
    assert page.get_attribute("#metrics", "data-steps") == "3"
    assert page.locator("#qtable tr.chosen").count() == 1
    # The belief panel draws when it is on screen (a step off screen skips it: issue 29 item 3).
    page.locator("#beliefs").scroll_into_view_if_needed()
    page.wait_for_function("document.querySelectorAll('#beliefs .belief').length >= 1")
    page.evaluate("window.scrollTo(0, 0)")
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
    click_ready(page, "#create-episode")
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
    # The interactive plot has both cells as points; the paper-style figures stay as SVG / PNG downloads.
    page.wait_for_function("document.querySelector('#plot-box').dataset.points === '2'")
    assert page.locator("#cells-table tr").count() == 3  # header and two cells
    assert "kernels " in page.text_content("#job-status")  # the code that ran the job (issue 22 item 5)
    # Each cell's per-episode hard brakes per km (issue 32 item 4): one cell's bars, the zero bar first; a cells row
    # shows its own cell.
    page.wait_for_selector("#brake-hist-svg rect.hist-zero")
    hist = httpx.get(f"{server.url}/api/jobs/{job_id}/brake-histograms", timeout=30).json()["cells"]
    assert page.locator("#brake-hist-svg rect.hist-bar").count() == 1 + len(hist[0]["counts"])
    assert page.get_attribute("#brake-hist-svg rect.hist-zero", "data-count") == str(hist[0]["zero"])
    assert f"of {hist[0]['n']} episodes" in page.text_content("#brake-hist-note")
    page.click("#cells-table tr[data-cell='1'] td")
    assert page.input_value("#hist-cell") == "1"
    shot(page, "job-results.png")
    src = page.get_attribute("#plots li a[href$='.svg']", "href")
    png = page.get_attribute("#plots li a[href$='.png']", "href")
    assert httpx.get(server.url + png, timeout=60).headers["content-type"] == "image/png"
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


def test_sweep_to_episode_to_time_travel(server, local_page):
    """The researcher's loop: a tiny job, its unsafe episodes, one opened in the inspector with the job's exact
    configuration (same steps and terminal), scrubbed back and forth, a tree node picked, and found after a reload."""
    page = local_page
    page.goto(server.url + "/#/jobs")
    page.select_option("select[name=study]", "custom")
    # λ = 0: the omniscient planner drives unsafe episodes often (SPEC §8), so the unsafe filter has rows.
    page.fill("#job-form input[name=planners]", "omniscient")
    page.fill("#job-form input[name=lams]", "0")
    page.fill("#job-form input[name=episodes]", "4")
    page.fill("#job-form input[name=iterations]", "20")
    page.click("#submit-job")
    page.wait_for_function("/^#\\/jobs\\/\\d+$/.test(location.hash)")
    page.wait_for_function("document.querySelector('#job-status').dataset.status === 'done'", timeout=120_000)
    page.wait_for_selector("#episodes-table tr[data-episode]")
    page.select_option("#ep-unsafe", "true")
    page.wait_for_function(
        "(() => { const r = document.querySelectorAll('#episodes-table tr[data-episode]');"
        " return r.length > 0 && Array.from(r).every(x => x.dataset.unsafe === 'true'); })()"
    )
    shot(page, "job-episodes-unsafe.png")
    row = page.locator("#episodes-table tr[data-episode]").first
    steps, terminal = row.get_attribute("data-steps"), row.get_attribute("data-terminal")
    row.locator("a.inspect").click()
    page.wait_for_function("/^#\\/episode\\/[0-9a-f]+$/.test(location.hash)")
    episode_hash = page.evaluate("location.hash")
    page.wait_for_function("document.querySelector('#metrics').dataset.view === '0'", timeout=60_000)
    assert (
        page.input_value("#episode-form input[name=iterations]") == "20"
        and page.input_value("#episode-form input[name=lam]") == "0"
    )
    page.click("#jump-end")
    page.wait_for_function("document.querySelector('#metrics').dataset.terminal !== ''", timeout=120_000)
    page.wait_for_function(f"document.querySelector('#metrics').dataset.view === '{steps}'")
    assert page.get_attribute("#metrics", "data-steps") == steps
    assert page.get_attribute("#metrics", "data-terminal") == terminal
    # Time travel: Home, → and ← over the steps taken, without planning (the step count stays).
    page.locator("body").press("Home")
    page.wait_for_function("document.querySelector('#scene').dataset.step === '0'")
    page.locator("body").press("ArrowRight")
    page.wait_for_function("document.querySelector('#scene').dataset.step === '1'")
    page.locator("body").press("End")
    page.wait_for_function(f"document.querySelector('#scene').dataset.step === '{steps}'")
    page.locator("body").press("ArrowLeft")
    page.wait_for_function(f"document.querySelector('#scene').dataset.step === '{int(steps) - 1}'")
    assert page.get_attribute("#metrics", "data-steps") == steps
    # A tree node: click the first value circle of a kept step.
    page.wait_for_function("Number(document.querySelector('#scene').dataset.values) > 0")
    box = page.locator("#scene").bounding_box()
    hit = page.evaluate("(() => { const s = window.__inspector.hits[0]; return [s[0], s[1]]; })()")
    page.mouse.click(box["x"] + hit[0], box["y"] + hit[1])
    page.wait_for_function("document.querySelector('#node-detail').dataset.node !== ''")
    assert "visits" in page.text_content("#node-detail") and "depth" in page.text_content("#node-detail")
    page.wait_for_function("document.querySelector('#tree-detail').dataset.node !== ''")
    assert "cars at this node" in page.text_content("#tree-detail")
    # The picked node (one of the root's children, the scene's default) is highlighted in the opened tree browser.
    picked = page.get_attribute("#node-detail", "data-node")
    page.wait_for_selector(f"#tree-browser li[data-node='0'] > ul > li[data-node='{picked}'] > .node.selected")
    # The tree browser: close and open the root (its children are fetched), then pick a child.
    page.click("#tree-browser li[data-node='0'] > .toggle")
    page.wait_for_selector("#tree-browser li[data-node='0'] > ul", state="detached")
    page.click("#tree-browser li[data-node='0'] > .toggle")
    page.wait_for_selector("#tree-browser li[data-node='0'] > ul > li")
    page.click("#tree-browser li[data-node='0'] > ul > li > .node")
    page.wait_for_selector("#tree-browser .node.selected")
    assert "action" in page.text_content("#tree-detail")
    shot(page, "inspector-time-travel.png")
    # A reload finds the same episode, and the live list links to it.
    page.reload()
    assert page.evaluate("location.hash") == episode_hash
    page.wait_for_function(f"document.querySelector('#metrics').dataset.steps === '{steps}'", timeout=60_000)
    assert page.locator(f"#live-episodes li[data-episode='{episode_hash.split('/')[2]}']").count() == 1


def test_docs_render_offline(server, browser):
    ctx = browser.new_context()
    outside: list[str] = []
    local_only(ctx, outside)
    page = ctx.new_page()
    page.goto(server.url + "/docs")
    page.wait_for_selector(".opblock", timeout=30_000)
    assert page.locator(".opblock").count() > 10
    shot(page, "docs-offline.png")
    ctx.close()
    assert outside == [], outside


def test_click_to_redraw_at_1000_iterations(server, browser):
    """Measures (does not assert) going back and forth one step on a 1000-iteration episode: the time from the key
    press to the redrawn canvas, in the browser; written to artifacts/redraw.json."""
    ctx = browser.new_context(viewport={"width": 1440, "height": 960})
    page = ctx.new_page()
    page.goto(server.url + "/#/inspector")
    page.wait_for_selector("select[name=planner] option[value=pomcpow]", state="attached")
    page.select_option("select[name=planner]", "pomcpow")
    page.fill("input[name=iterations]", "1000")
    click_ready(page, "#create-episode")
    page.wait_for_function(
        "document.querySelector('#metrics') && document.querySelector('#metrics').dataset.view === '0'", timeout=120_000
    )
    for k in (1, 2):
        page.click("#step-btn")
        page.wait_for_function(f"document.querySelector('#scene').dataset.step === '{k}'", timeout=120_000)
    times, fetch_draw = [], []  # key press to redrawn canvas; inside the page: requests sent to all panels drawn
    for i in range(10):
        key, want = ("ArrowLeft", "1") if i % 2 == 0 else ("ArrowRight", "2")
        t0 = page.evaluate("performance.now()")
        page.locator("body").press(key)
        page.wait_for_function(f"document.querySelector('#scene').dataset.step === '{want}'")
        times.append(page.evaluate("performance.now()") - t0)
        fetch_draw.append(float(page.get_attribute("#scene", "data-redraw-ms")))
    sizes = {}
    eid = page.evaluate("location.hash.split('/')[2]")
    for name, path in (
        ("scene", f"/api/episodes/{eid}/history/2/scene?max_segments=12000"),
        ("belief", f"/api/episodes/{eid}/history/2/belief"),
        ("history", f"/api/episodes/{eid}/history"),
    ):
        raw = httpx.get(server.url + path, timeout=30, headers={"Accept-Encoding": "identity"})
        gz = httpx.get(server.url + path, timeout=30, headers={"Accept-Encoding": "gzip"})
        sizes[name] = {"bytes": len(raw.content), "gzip_bytes": int(gz.headers.get("content-length", len(raw.content)))}
    ARTIFACTS.mkdir(exist_ok=True)
    out = {"click_to_redraw_ms": times, "fetch_and_draw_ms": fetch_draw, "n": len(times), "payloads": sizes}
    (ARTIFACTS / "redraw.json").write_text(json.dumps(out, indent=1))
    print(json.dumps(out))
    ctx.close()
    assert len(times) == 10


def test_compare_two_planners_in_lockstep(server, page):
    page.goto(server.url + "/#/inspector")
    page.wait_for_selector("#compare-planners option[value=heuristic]", state="attached")
    page.fill("#episode-form input[name=iterations]", "20")
    page.fill("#episode-form input[name=seed]", "5")
    page.select_option("#compare-planners", ["omniscient", "heuristic"])
    click_ready(page, "#compare-btn")
    page.wait_for_function("/^#\\/compare\\/[0-9a-f]+,[0-9a-f]+$/.test(location.hash)")
    page.wait_for_selector("#cmp-runs [data-run='1'][data-step='0']")
    # Common random numbers: the same initial scene for both planners.
    ids = page.evaluate("location.hash.split('/')[2].split(',')")
    scenes = [httpx.get(f"{server.url}/api/episodes/{i}/history/0/scene", timeout=30).json() for i in ids]
    assert scenes[0]["car_center"] == scenes[1]["car_center"] and scenes[0]["car_id"] == scenes[1]["car_id"]
    for k in (1, 2, 3):
        page.click("#cmp-step")
        page.wait_for_function(
            f"Array.from(document.querySelectorAll('#cmp-runs .cmp-run')).every(c => c.dataset.step === '{k}')",
            timeout=60_000,
        )
    assert page.locator("#cmp-runs .cmp-run").count() == 2
    text = page.text_content("#cmp-diff-text")
    assert "first differ" in text or "agree" in text
    shot(page, "compare.png")
    page.click("#cmp-back")
    page.wait_for_function("document.querySelector('#cmp-runs .cmp-run').dataset.step === '2'")
    url = page.url
    page.reload()
    assert page.url == url
    page.wait_for_selector("#cmp-runs [data-run='1'][data-step='3']")


def test_rerun_web_viewer_makes_no_outside_requests(server, browser):
    """The served rerun viewer loads a recording with every request recorded: none leaves 127.0.0.1 (the page's
    Content-Security-Policy keeps its release check and telemetry in the browser)."""
    r = httpx.post(f"{server.url}/api/episodes", json={"planner": "omniscient", "settings": FAST_UI}, timeout=60)
    eid = r.json()["id"]
    httpx.post(f"{server.url}/api/episodes/{eid}/step", json={"n": 3}, timeout=60)
    rrd = f"{server.url}/api/episodes/{eid}/recording.rrd"
    # A second chromium with a software WebGL renderer, so the viewer draws in the screenshot.
    soft = browser.browser_type.launch(
        executable_path=CHROMIUM, args=[*ARGS[:-3], "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
    )
    ctx = soft.new_context(viewport={"width": 1280, "height": 720})
    requests: list[str] = []
    ctx.on("request", lambda req: requests.append(req.url))
    page = ctx.new_page()
    with page.expect_response(lambda resp: resp.url == rrd and resp.status == 200, timeout=120_000):
        page.goto(f"{server.url}/rerun/?url={rrd}")
    page.wait_for_load_state("networkidle", timeout=60_000)
    shot(page, "rerun-viewer.png")
    soft.close()
    outside = [u for u in requests if not u.startswith(server.url)]
    assert outside == [] and any(u.endswith("re_viewer_bg.wasm") for u in requests), requests


def test_job_form_shows_every_error_at_once_with_the_servers_limit(server, page):
    page.goto(server.url + "/#/jobs")
    page.wait_for_function("document.querySelector('#job-form input[name=iterations]').max !== ''")
    limit = httpx.get(f"{server.url}/api/planners", timeout=30).json()["limits"]["max_iterations"]
    page.fill("#job-form input[name=episodes]", "0")
    page.fill("#job-form input[name=iterations]", "10000000")
    page.fill("#job-form input[name=seed]", "")
    page.click("#submit-job")
    page.wait_for_function("document.querySelector('#job-form [data-error-for=seed]').textContent.length > 0")
    assert "greater than or equal to 1" in page.text_content("#job-form [data-error-for=episodes]")
    assert str(limit) in page.text_content("#job-form [data-error-for=iterations]")
    # One limit everywhere: the inspector says the same number.
    page.goto(server.url + "/#/inspector")
    page.wait_for_function("document.querySelector('#episode-form input[name=iterations]').max !== ''")
    page.fill("#episode-form input[name=iterations]", "1000000")
    click_ready(page, "#create-episode")
    page.wait_for_function("document.querySelector('[data-error-for=\"settings.iterations\"]').textContent.length > 0")
    assert str(limit) in page.text_content("[data-error-for='settings.iterations']")
    shot(page, "inspector-limits.png")


def test_jobs_can_be_labelled_and_deleted(server, page):
    job = httpx.post(f"{server.url}/api/jobs", json={"planners": ["heuristic"], "lams": [7.0], "episodes": 1}).json()
    page.goto(server.url + "/#/jobs")
    row = f"#jobs-table tr[data-job='{job['id']}']"
    page.wait_for_selector(f"{row} .status-done", timeout=60_000)
    page.once("dialog", lambda d: d.accept("baseline sweep"))
    page.click(f"{row} button[data-act=label]")
    page.wait_for_function(f"document.querySelector(\"{row} .label\").textContent === 'baseline sweep'")
    shot(page, "jobs-labelled.png")
    page.once("dialog", lambda d: d.accept())
    page.click(f"{row} button[data-act=delete]")
    page.wait_for_selector(row, state="detached")
    assert httpx.get(f"{server.url}/api/jobs/{job['id']}").status_code == 404


def test_jobs_form_presets_come_from_the_server(server, page):
    """The jobs form fills a study's grid from GET /api/presets (jobs/spec.py), not from a copy in the UI."""
    from lanechange.jobs.spec import PRESETS

    page.goto(server.url + "/#/jobs")
    page.wait_for_function("document.querySelector('#job-form') !== null")
    for study in ("pareto", "correlation-robustness", "custom"):
        page.select_option("select[name=study]", study)
        want = ", ".join(f"{v:g}" for v in PRESETS[study]["lams"])
        page.wait_for_function(
            "w => document.querySelector('#job-form').elements.lams.value === w", arg=want, timeout=10_000
        )
        plan_rhos = PRESETS[study]["plan_rhos"]
        got = page.eval_on_selector("#job-form", "f => f.elements.plan_rhos.value")
        assert got == (", ".join(f"{v:g}" for v in plan_rhos) if plan_rhos else "")
        assert page.eval_on_selector("#job-form", "f => f.elements.planners.value") == ", ".join(
            PRESETS[study]["planners"]
        )
