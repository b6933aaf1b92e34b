"""The planner's picture in the browser (issue 29 "Done when"), at 1280 × 800 and 1920 × 1080 against a keyed
server: the scene's size, no two labels' boxes overlapping, the value circles' pixels on top (read back from the
canvas), each planner colour's contrast against the plots' background, and a step's requests and bytes; then the
smaller defects of item 5, each from the page. Playwright drives Debian's chromium against a real `lanechange serve`.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from browser_helpers import ARTIFACTS, CHROMIUM, click_ready, local_only
from server_helpers import LiveServer

pytestmark = pytest.mark.skipif(not Path(CHROMIUM).exists(), reason=f"{CHROMIUM} is missing (apt-get install chromium)")

KEY = "picture-test-key"
COMPILE_MS = 300_000  # a request that meets uncompiled numba kernels on a busy 2-core machine
STEP_MS = 120_000
VIEWPORTS = [(1280, 800), (1920, 1080)]
SCENE_HEIGHT_FRACTION = 0.4  # of the viewport (issue 29 item 1)
MIN_CAR_PX = 16
MAX_STEP_REQUESTS = 2  # a new step: POST .../step and GET .../view (issue 29 item 3)
MAX_STEP_BYTES = 40 * 1024  # gzipped, as received
MIN_CONTRAST = 3.0
BACKGROUND_POLL = "/health"  # the header's health poll runs on its own timer, not per step


@pytest.fixture(scope="module")
def keyed(tmp_path_factory):
    db = tmp_path_factory.mktemp("picture") / "jobs.sqlite"
    with LiveServer(db, env={"LANECHANGE_API_KEY": KEY, "LANECHANGE_START_VIEWS": "1"}) as srv:
        yield srv


def open_page(browser, size: tuple[int, int]):
    ctx = browser.new_context(viewport={"width": size[0], "height": size[1]})
    outside: list[str] = []
    local_only(ctx, outside)
    page = ctx.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    return ctx, page, errors, outside


def unlock(page, url: str, hash_: str = "#/inspector") -> None:
    page.goto(url + "/" + hash_)
    page.wait_for_function("!document.querySelector('#key-form').hidden")
    page.fill("#api-key", KEY)
    page.click("#key-use")
    page.wait_for_function("document.querySelector('#key-form').dataset.ok === 'true'")


def create(page, planner: str, **fields: str) -> None:
    page.wait_for_selector(f"select[name=planner] option[value={planner}]", state="attached")
    page.select_option("select[name=planner]", planner)
    for name, value in fields.items():
        page.fill(f"#episode-form input[name={name}]", value)
    click_ready(page, "#create-episode")
    page.wait_for_function("document.querySelector('#metrics').dataset.view === '0'", timeout=COMPILE_MS)


def step_to(page, k: int, button: str = "#step-btn") -> None:
    page.wait_for_selector(f"{button}:enabled", timeout=STEP_MS)
    page.click(button)
    page.wait_for_function(f"document.querySelector('#scene').dataset.step === '{k}'", timeout=STEP_MS)


def overlapping(boxes: list[list[float]]) -> list[tuple[int, int]]:
    return [
        (i, j)
        for i, a in enumerate(boxes)
        for j, b in enumerate(boxes[:i])
        if a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]
    ]


# Each drawn value circle's centre pixel, read back from the canvas, next to the colour it was drawn with.
READ_VALUES = """() => {
  const c = document.querySelector('#scene'), g = c.getContext('2d'), dpr = c.width / c.clientWidth;
  return window.__inspector.values.map((v) => ({
    drawn: v.color, read: Array.from(g.getImageData(Math.round(v.x * dpr), Math.round(v.y * dpr), 1, 1).data),
    root: !!v.root, action: window.__inspector.scene.value_action[v.i],
  }));
}"""

# Every planner colour of the one palette against the plots' background, as the page computes it.
READ_CONTRASTS = """async () => {
  const pal = await import('/js/palette.js');
  const card = getComputedStyle(document.querySelector('.card')).backgroundColor;
  const names = Object.keys(pal.PALETTE.planners);
  return { card, background: pal.PLOT_BACKGROUND,
    contrast: Object.fromEntries(names.map((n) => [n, pal.contrast(pal.plannerColor(n), card)])) };
}"""


@pytest.mark.parametrize("size", VIEWPORTS, ids=lambda s: f"{s[0]}x{s[1]}")
def test_done_when_the_scene_reads_at_a_glance(keyed, browser, size):
    ctx, page, errors, outside = open_page(browser, size)
    unlock(page, keyed.url)
    create(page, "pomcpow", iterations="100", seed="3")
    for k in (1, 2):
        step_to(page, k)
    # Size: the inspector's whole width, >= 40 % of the window's height, car boxes >= 16 px tall.
    scene = page.locator("#scene").bounding_box()
    section = page.locator("#page-inspector").bounding_box()
    assert scene["width"] >= 0.95 * section["width"], (scene, section)
    assert scene["height"] >= SCENE_HEIGHT_FRACTION * size[1], scene
    cars = page.evaluate("window.__inspector.cars")
    assert cars and all(c[3] - c[1] >= MIN_CAR_PX for c in cars), cars
    assert float(page.get_attribute("#scene", "data-exaggeration")) > 1  # stated on the scene's key
    # Labels (id and speed) and belief glyphs: none overlaps another; the ego's label is drawn.
    labels = page.evaluate("window.__inspector.labels")
    assert any(lb["text"].startswith("ego ") for lb in labels) and any(lb["text"] == "belief" for lb in labels)
    assert overlapping([lb["box"] for lb in labels]) == []
    # Value circles on top: each centre pixel is the circle's own colour; the root's children all show, and the
    # chosen action is among them.
    values = page.evaluate(READ_VALUES)
    assert sum(v["root"] for v in values) >= 2, values
    for v in values:
        assert max(abs(a - b) for a, b in zip(v["drawn"], v["read"][:3], strict=True)) <= 2, v
    chosen = page.evaluate("window.__inspector.scene.action")
    assert any(v["root"] and v["action"] == chosen for v in values)
    # One palette: each planner's colour at >= 3:1 against the background the plots draw on.
    pal = page.evaluate(READ_CONTRASTS)
    assert all(c >= MIN_CONTRAST for c in pal["contrast"].values()), pal
    # A new step: at most two requests and 40 KB. A step already taken comes from the page's cache of views: Back
    # fetches at most the step before it (the neighbours are prefetched), Step forward again fetches nothing.
    for button, k, most in (("#step-btn", 3, MAX_STEP_REQUESTS), ("#back-btn", 2, 1), ("#step-btn", 3, 0)):
        seen: list = []

        def note(request, seen=seen):
            seen.append(request)

        page.on("requestfinished", note)
        step_to(page, k, button)
        page.wait_for_load_state("networkidle")
        page.remove_listener("requestfinished", note)
        mine = [r for r in seen if not r.url.endswith(BACKGROUND_POLL)]
        got = sum(r.sizes()["responseBodySize"] + r.sizes()["responseHeadersSize"] for r in mine)
        assert len(mine) <= most and got <= MAX_STEP_BYTES, ([r.url for r in mine], got)
    # The wheel zooms along the road only: the height and the car boxes stay, the range narrows.
    heights = [c[3] - c[1] for c in page.evaluate("window.__inspector.cars")]
    page.mouse.move(scene["x"] + scene["width"] / 2, scene["y"] + scene["height"] / 2)
    page.mouse.wheel(0, -400)
    page.wait_for_function("Number(document.querySelector('#scene').dataset.zoom) > 1")
    zoomed = page.locator("#scene").bounding_box()
    assert zoomed["height"] == scene["height"]
    assert [c[3] - c[1] for c in page.evaluate("window.__inspector.cars")] == pytest.approx(heights)
    page.click("#zoom-reset")
    page.wait_for_function("document.querySelector('#scene').dataset.zoom === '1'")
    ARTIFACTS.mkdir(exist_ok=True)
    page.locator("#scene").screenshot(path=str(ARTIFACTS / f"ui-scene-{size[0]}.png"))
    page.screenshot(path=str(ARTIFACTS / f"ui-inspector-{size[0]}.png"))
    ctx.close()
    assert errors == [] and outside == [], (errors, outside)


def test_first_hard_brake_that_finds_none_shows_the_last_step_everywhere(keyed, browser):
    """Item 5: after "first hard brake" finds none (QMDP λ 0.5, ρ 1, seed 3, after 3 steps), the metrics panel,
    the time-series and the scene all show the episode's last step."""
    ctx, page, errors, outside = open_page(browser, VIEWPORTS[0])
    unlock(page, keyed.url)
    create(page, "qmdp", lam="0.5", rho="1", seed="3", iterations="20")
    for k in (1, 2, 3):
        step_to(page, k)
    click_ready(page, "#jump-brake")
    page.wait_for_function("window.__inspector.episode.done && !window.__inspector.busy", timeout=COMPILE_MS)
    page.wait_for_function(
        "(() => { const last = String(window.__inspector.history.length - 1);"
        " return document.querySelector('#scene').dataset.step === last"
        " && document.querySelector('#metrics').dataset.view === last"
        " && document.querySelector('#timeseries').dataset.view === last; })()",
        timeout=STEP_MS,
    )
    if page.evaluate("window.__inspector.firstHardBrake") is None:
        assert page.text_content("#inspector-error") == "no hard brake in this episode"
    ctx.close()
    assert errors == [] and outside == [], (errors, outside)


def test_header_stays_on_one_line_and_the_tree_names_the_ego(keyed, browser):
    """Item 5: the header does not wrap at 1280 px (with the key's status and the server's health shown); the tree
    detail calls the ego "ego", as the scene does."""
    ctx, page, errors, outside = open_page(browser, VIEWPORTS[0])
    unlock(page, keyed.url)
    page.wait_for_function("document.querySelector('#health').textContent.length > 0")
    page.evaluate("document.querySelector('#viser-link').hidden = false")  # as a server with viser shows it
    brand = page.locator(".brand").bounding_box()
    header = page.locator("header.top").bounding_box()
    assert header["height"] < 2 * brand["height"] + 20, header  # one row of controls and its padding
    tops = page.evaluate(
        "Array.from(document.querySelectorAll('header.top > *')).filter((e) => !e.hidden)"
        ".map((e) => e.getBoundingClientRect()).map((r) => r.top + r.height / 2)"
    )
    assert max(tops) - min(tops) < brand["height"], tops
    create(page, "pomcpow", iterations="60", seed="1")
    step_to(page, 1)
    page.locator("#tree-browser").scroll_into_view_if_needed()
    page.wait_for_selector("#tree-browser li[data-node='0'] .node", timeout=STEP_MS)
    page.click("#tree-browser li[data-node='0'] .node")
    page.wait_for_function("document.querySelector('#tree-detail').dataset.node === '0'")
    detail = page.text_content("#tree-detail")
    assert "ego " in detail and "#1 " not in detail.split("cars at this node:")[1].split(",")[0], detail
    ctx.close()
    assert errors == [] and outside == [], (errors, outside)


def test_figures_export_from_the_buttons(keyed, browser, tmp_path):
    """Item 4: the scene as shown and the time-series as SVG and as PNG at print resolution (4 px per CSS px)."""
    from PIL import Image

    ctx, page, errors, outside = open_page(browser, VIEWPORTS[0])
    unlock(page, keyed.url)
    create(page, "pomcpow", iterations="60", seed="2")
    for k in (1, 2):
        step_to(page, k)
    scene = page.locator("#scene").bounding_box()
    files = {}
    for button in ("scene-svg", "scene-png", "ts-svg", "ts-png"):
        with page.expect_download() as dl:
            page.click(f"#export-{button}")
        files[button] = tmp_path / dl.value.suggested_filename
        dl.value.save_as(files[button])
    svg = files["scene-svg"].read_text()
    assert svg.startswith("<svg") and svg.count("<path") > 10 and ">ego " in svg and "across the road" in svg
    with Image.open(files["scene-png"]) as im:
        assert im.size == (round(scene["width"]) * 4, round(scene["height"]) * 4), im.size
    ts = files["ts-svg"].read_text()
    assert ts.startswith("<svg") and "ego speed (m/s)" in ts and "plan time (ms)" in ts
    with Image.open(files["ts-png"]) as im:
        assert im.size[0] >= 3000
    ARTIFACTS.mkdir(exist_ok=True)
    (ARTIFACTS / "ui-export-scene.png").write_bytes(files["scene-png"].read_bytes())
    (ARTIFACTS / "ui-export-timeseries.png").write_bytes(files["ts-png"].read_bytes())
    ctx.close()
    assert errors == [] and outside == [], (errors, outside)


def test_plot_labels_degenerate_axes_and_the_papers_style(keyed, browser):
    """Item 2 on the results page: λ labels never overlap (points at one place share one), an axis whose points
    all sit at 0 spans a whole unit, the planners take the palette's colours, and the paper's curves are in their
    planner's hue with a dashed, hollow legend swatch."""
    import httpx

    head = {"X-API-Key": KEY}
    spec = {"planners": ["heuristic", "omniscient"], "lams": [0.5, 2.0, 8.0], "rhos": [1.0], "episodes": 1}
    job = httpx.post(keyed.url + "/api/jobs", json={**spec, "iterations": 20}, headers=head, timeout=30).json()["id"]
    ctx, page, errors, outside = open_page(browser, VIEWPORTS[0])
    unlock(page, keyed.url, f"#/jobs/{job}")
    page.wait_for_function("document.querySelector('#job-status').dataset.status === 'done'", timeout=COMPILE_MS)
    page.wait_for_function("document.querySelector('#plot-box').dataset.points === '6'")
    page.wait_for_selector("#plot-rho option[value='1']", state="attached")
    page.select_option("#plot-view", "pareto_unsafe")
    page.wait_for_function("window.__plot.labelBoxes !== undefined")
    assert overlapping(page.evaluate("window.__plot.labelBoxes")) == []
    xs = page.evaluate("window.__plot.series.flatMap((s) => s.points.map((p) => p.x))")
    lo, hi = page.evaluate("[window.__plot.u.scales.x.min, window.__plot.u.scales.x.max]")
    if max(xs) == min(xs) == 0:
        assert lo < 0 and hi >= 1, (lo, hi)
    colours = page.evaluate("window.__plot.series.map((s) => [s.planner, s.color])")
    palette = page.evaluate("import('/js/palette.js').then((m) => m.PALETTE.planners)")
    assert all(c == palette[p]["dark"] for p, c in colours), colours
    page.select_option("#plot-view", "pareto_brakes")
    page.check("#plot-reference")
    page.wait_for_function("window.__plot.series.some((s) => s.reference)")
    assert overlapping(page.evaluate("window.__plot.labelBoxes")) == []
    swatches = page.evaluate(
        "Array.from(document.querySelectorAll('#plot-box .u-legend .u-series')).slice(1).map((e) => {"
        " const m = getComputedStyle(e.querySelector('.u-marker'));"
        " return [e.textContent.trim(), m.borderStyle, m.borderColor, m.backgroundColor]; })"
    )
    ours = {t: (st, border) for t, st, border, _ in swatches if not t.startswith("paper: ")}
    papers = [s for s in swatches if s[0].startswith("paper: ")]
    assert papers and all(st == "dashed" for _, st, _, _ in papers), swatches
    assert all(st == "solid" for st, _ in ours.values()), swatches
    omniscient = next(s for s in papers if "Omniscient" in s[0])
    assert omniscient[2] == ours["Omniscient"][1]  # the paper's Omniscient in ours's hue
    page.locator("#plot-box").screenshot(path=str(ARTIFACTS / "ui-plot-palette.png"))
    ctx.close()
    assert errors == [] and outside == [], (errors, outside)
