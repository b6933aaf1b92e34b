"""Browser tests of the UI against a keyed server (LANECHANGE_API_KEY set; issue 21 items 1-5 and "Done when"):
the key field, then the whole path from a sweep to a replayed failure: hover a plot point, click it, filter to its
failures, replay one in the inspector, read its time-series, zoom the scene, open its recording; every request
stays on 127.0.0.1.  Playwright drives Debian's chromium against a real `lanechange serve` (tests/server_helpers).
"""

from __future__ import annotations

import re
from pathlib import Path

import httpx
import pytest
from browser_helpers import ARTIFACTS, CHROMIUM, click_ready, shot
from server_helpers import LiveServer

pytestmark = pytest.mark.skipif(not Path(CHROMIUM).exists(), reason=f"{CHROMIUM} is missing (apt-get install chromium)")

KEY = "ui-test-key"
COMPILE_MS = 300_000  # a request that meets uncompiled numba kernels on a busy 2-core machine
SWEEP = {"planners": "omniscient", "lams": "0, 4", "episodes": "3", "iterations": "20"}


@pytest.fixture(scope="module")
def keyed(tmp_path_factory):
    db = tmp_path_factory.mktemp("keyed") / "jobs.sqlite"
    env = {"LANECHANGE_API_KEY": KEY, "LANECHANGE_START_VIEWS": "1"}
    with LiveServer(db, env=env, log_level="info") as srv:  # "info": the access log, checked for the key
        yield srv


def enter_key(page, key: str) -> None:
    page.fill("#api-key", key)
    page.click("#key-use")


def test_key_field_then_create_step_compare(keyed, local_page):
    """Item 1: the page says the server needs a key; a request without it opens the field; a wrong key is called
    wrong, the right one accepted; then create, step and compare run; the recording link carries no key, and opens
    (signed when clicked, issue 28 item 2)."""
    page = local_page
    page.goto(keyed.url + "/#/inspector")
    page.wait_for_function("!document.querySelector('#key-form').hidden")
    assert "needs an API key" in page.text_content("#key-status")
    page.wait_for_selector("select[name=planner] option[value=heuristic]", state="attached")
    page.select_option("select[name=planner]", "heuristic")
    click_ready(page, "#create-episode")
    # The status already says "needs an API key" before the 401 comes back: wait for the 401's own message.
    page.wait_for_function("document.querySelector('#key-status').textContent.includes('enter this server')")
    assert "X-API-Key" in page.text_content("[data-error-for=body]")
    enter_key(page, "wrong")
    page.wait_for_function("document.querySelector('#key-status').textContent === 'this key is wrong'")
    enter_key(page, KEY)
    page.wait_for_function("document.querySelector('#key-form').dataset.ok === 'true'")
    assert page.text_content("#key-status") == "key accepted"
    click_ready(page, "#create-episode")
    # The first episode of a fresh server may wait for its planner's kernels to compile.
    page.wait_for_function("/^#\\/episode\\/[0-9a-f]+$/.test(location.hash)", timeout=COMPILE_MS)
    page.wait_for_function("document.querySelector('#metrics').dataset.view === '0'", timeout=COMPILE_MS)
    page.click("#step-btn")
    page.wait_for_function("document.querySelector('#scene').dataset.step === '1'", timeout=60_000)
    href = page.get_attribute("#rrd-link", "href")
    assert KEY not in href and "api_key" not in href
    with page.expect_download(timeout=COMPILE_MS) as download:
        page.click("#rrd-link")
    assert Path(download.value.path()).stat().st_size > 1000
    # The key is kept for the session: a reload still has it, and compare runs with it.
    page.reload()
    page.wait_for_function("document.querySelector('#key-form').dataset.ok === 'true'")
    page.wait_for_selector("#compare-planners option[value=heuristic]", state="attached")
    page.fill("#episode-form input[name=iterations]", "20")
    page.select_option("#compare-planners", ["omniscient", "heuristic"])
    click_ready(page, "#compare-btn")
    page.wait_for_function("/^#\\/compare\\/[0-9a-f]+,[0-9a-f]+$/.test(location.hash)", timeout=60_000)
    page.wait_for_selector("#cmp-runs [data-run='1'][data-step='0']")
    page.click("#cmp-step")
    page.wait_for_function(
        "Array.from(document.querySelectorAll('#cmp-runs .cmp-run')).every(c => c.dataset.step === '1')",
        timeout=60_000,
    )
    # Side by side: the two runs share a row.
    boxes = [page.locator(f"#cmp-runs [data-run='{i}']").bounding_box() for i in (0, 1)]
    assert abs(boxes[0]["y"] - boxes[1]["y"]) < 1 and boxes[1]["x"] > boxes[0]["x"] + boxes[0]["width"] / 2
    # One shared zoom: a wheel on the first scene zooms both.
    page.mouse.move(boxes[0]["x"] + 200, boxes[0]["y"] + 120)
    page.mouse.wheel(0, -300)
    page.wait_for_function(
        "Array.from(document.querySelectorAll('#cmp-runs canvas')).every(c => Number(c.dataset.zoom) > 1)"
    )
    shot(page, "ui-compare-keyed.png")


def test_done_when_sweep_to_replayed_failure(keyed, local_page):
    """Issue 21 "Done when": on a keyed server, submit a small sweep, hover a plot point (its cell), click it (its
    episodes), filter to its failures, replay one in the inspector, read its time-series, zoom the scene and open
    its recording."""
    page = local_page
    page.goto(keyed.url + "/#/jobs")
    enter_key(page, KEY)
    page.wait_for_function("document.querySelector('#key-form').dataset.ok === 'true'")
    page.select_option("select[name=study]", "custom")
    for name, value in SWEEP.items():
        page.fill(f"#job-form input[name={name}]", value)
    page.click("#submit-job")
    page.wait_for_function("/^#\\/jobs\\/\\d+$/.test(location.hash)", timeout=30_000)
    page.wait_for_function("document.querySelector('#job-status').dataset.status === 'done'", timeout=180_000)
    page.wait_for_function("document.querySelector('#plot-box').dataset.points === '2'")
    page.wait_for_function("window.__plot.series[0].points.every(p => p.stats.n === 3)")  # the final cells
    # λ = 0 first (the unsafe end of the front): hover it.
    pts = page.evaluate("window.__plot.pixels()")
    lam0 = page.evaluate("window.__plot.series[0].points.find(p => p.lam === 0).cell")
    pt = next(p for p in pts if p["cell"] == lam0)
    over = page.locator("#plot-box .u-over").bounding_box()
    page.mouse.move(over["x"] + pt["left"], over["y"] + pt["top"])
    page.wait_for_function(f"document.querySelector('.plot-tip').dataset.cell === '{lam0}'")
    tip = page.text_content(".plot-tip")
    assert "λ 0" in tip and "n 3" in tip and "success" in tip and "±" in tip
    assert page.locator("#plot-box .u-legend .u-series").count() == 1  # one planner: one entry
    page.locator("#plot-box").screenshot(path=str(ARTIFACTS / "ui-plot-hover.png"))  # full-page shots resize
    page.mouse.click(over["x"] + pt["left"], over["y"] + pt["top"])
    page.wait_for_function(f"document.querySelector('#ep-cell').value === '{lam0}'")
    page.wait_for_function(
        "(() => { const r = document.querySelectorAll('#episodes-table tr[data-episode]');"
        f" return r.length === 3 && Array.from(r).every(x => x.dataset.cell === '{lam0}'); }})()"
    )
    page.select_option("#ep-unsafe", "true")
    page.wait_for_function(
        "(() => { const r = document.querySelectorAll('#episodes-table tr[data-episode]');"
        " return r.length > 0 && Array.from(r).every(x => x.dataset.unsafe === 'true'); })()"
    )
    row = page.locator("#episodes-table tr.failure").first
    steps = row.get_attribute("data-steps")
    assert KEY not in row.locator("a.rrd").get_attribute("href")
    shot(page, "ui-episodes-of-a-cell.png")
    row.locator("a.inspect").click()
    page.wait_for_function("/^#\\/episode\\/[0-9a-f]+$/.test(location.hash)", timeout=60_000)
    page.click("#jump-end")
    page.wait_for_function(f"document.querySelector('#metrics').dataset.view === '{steps}'", timeout=180_000)
    # The time-series: one point per step, the step on screen marked; a click travels to its step.
    page.wait_for_function(f"document.querySelector('#timeseries').dataset.points === '{int(steps) + 1}'")
    assert page.get_attribute("#timeseries", "data-view") == steps
    ts = page.locator("#timeseries .u-over").bounding_box()
    page.mouse.click(ts["x"] + 2, ts["y"] + ts["height"] / 2)
    page.wait_for_function("document.querySelector('#scene').dataset.step === '0'")
    page.wait_for_function("document.querySelector('#timeseries').dataset.view === '0'")
    # Zoom the scene with the wheel and pan it, then reset.
    scene = page.locator("#scene").bounding_box()
    page.mouse.move(scene["x"] + scene["width"] / 2, scene["y"] + scene["height"] / 2)
    page.mouse.wheel(0, -400)
    page.wait_for_function("Number(document.querySelector('#scene').dataset.zoom) > 1")
    shot(page, "ui-inspector-zoomed.png")
    page.click("#zoom-reset")
    page.wait_for_function("document.querySelector('#scene').dataset.zoom === '1'")
    # Its recording in the rerun viewer: the tab opens a signed link (a token for that recording), never the key.
    with page.expect_popup(timeout=60_000) as popup:
        page.click("#rerun-link")
    viewer = popup.value
    viewer.wait_for_url(re.compile(r"/rerun/\?url=.*token"))
    assert KEY not in viewer.url and "api_key" not in viewer.url
    signed = viewer.evaluate("new URL(location.href).searchParams.get('url')")
    status, size = page.evaluate(
        "u => fetch(u).then(async r => [r.status, (await r.arrayBuffer()).byteLength])", signed
    )
    assert status == 200 and size > 1000, (status, size, signed)
    viewer.close()
    # Issue 28 "Done when": after the whole workflow the access log holds no key (and each signed link is redacted).
    log = keyed.log.read_text()
    assert KEY not in log and "recording.rrd?token=[redacted]" in log


def test_several_jobs_and_the_papers_curves_on_one_plot(keyed, local_page):
    """Item 2: another job's cells on the same plot (their own legend entries), and the paper's reference curves as
    a toggle on the hard-brakes view at ρ = 1, one entry per planner."""
    page = local_page
    head = {"X-API-Key": KEY}
    spec = {"planners": ["heuristic"], "lams": [0.5, 2.0], "rhos": [1.0], "episodes": 1}
    other = httpx.post(keyed.url + "/api/jobs", json=spec, headers=head, timeout=30).json()["id"]
    spec = {**spec, "rhos": [0.0]}
    job = httpx.post(keyed.url + "/api/jobs", json=spec, headers=head, timeout=30).json()["id"]
    page.goto(f"{keyed.url}/#/jobs/{job}")
    page.wait_for_function("document.querySelector('#job-status').dataset.status === 'done'", timeout=120_000)
    page.wait_for_function("document.querySelector('#plot-box').dataset.points === '2'")
    # A row of the cells table opens that cell's episodes too.
    page.click("#cells-table tr[data-cell='1']")
    page.wait_for_function("document.querySelector('#ep-cell').value === '1'")
    page.wait_for_function(
        "Array.from(document.querySelectorAll('#episodes-table tr[data-episode]')).every(r => r.dataset.cell === '1')"
    )
    page.wait_for_function(f"fetch('/api/jobs/{other}').then(r => r.json()).then(j => j.status === 'done')")
    page.fill("#plot-jobs", str(other))
    page.press("#plot-jobs", "Enter")
    page.wait_for_selector("#plot-rho option[value='1']", state="attached")
    page.select_option("#plot-view", "pareto_brakes")
    page.select_option("#plot-rho", "1")
    page.wait_for_function("document.querySelector('#plot-box').dataset.series === '1'")
    assert page.is_enabled("#plot-reference")
    page.check("#plot-reference")
    n_ref = len(httpx.get(keyed.url + "/api/plots/reference", timeout=30).json()["series"])
    page.wait_for_function(f"document.querySelector('#plot-box').dataset.series === '{1 + n_ref}'")
    legend = page.locator("#plot-box .u-legend .u-series").all_text_contents()
    assert any(f"job {other}" in t for t in legend) and sum("paper:" in t for t in legend) == n_ref
    page.locator("#plot-box").screenshot(path=str(ARTIFACTS / "ui-plot-reference.png"))
    # At ρ = 0 the other job has no cells and the reference does not apply: this job's series alone.
    page.select_option("#plot-rho", "0")
    page.wait_for_function("document.querySelector('#plot-box').dataset.series === '1'")
    assert page.is_disabled("#plot-reference")
