"""Click-to-redraw of the inspector's steps in Chromium (issue 29 item 3): a new step (planned on the click) and a
step already taken (time travel), with the requests and the bytes each click costs.

It starts a keyed `lanechange serve` on a free loopback port (bench.server), drives Debian's chromium with
Playwright (the browser tests' flags), creates an episode (POMCPOW, 300 iterations by default), then:

- ``new``: clicks "Step" `--steps` times, each timed from the click to the frame after the scene shows the new step;
  the step's planning time (its decision's ``plan_ms``) is read from the inspector, so ``overhead_ms`` is what the
  UI and the transfers add;
- ``taken``: clicks "Back" and "Step" over the steps already taken, the same way (the page keeps the views it
  showed or prefetched lately, static/js/inspector.js, so these fetch nothing);
- ``jump``: moves the timeline to a step taken with that cache emptied (one request, as when dragging far).

The page is scrolled to the top (the scene in view): the cards below it that load when on screen (the belief per
parameter, the tree explorer) add a request each while they are on screen.

Each click's requests (but the header's timed health poll) are counted and their bytes summed as Chromium received
them (the encoded, gzipped body plus headers). Output: JSON (``--json``), medians and ranges per kind. A
benchmark, not a test: it asserts nothing.

    python -m lanechange.bench.ui_step --steps 20 --json
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
from pathlib import Path
from typing import Any

from lanechange.bench.server import start_server

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-sync"]
KEY = "bench-ui-key"
VIEWPORT = {"width": 1280, "height": 800}
READY_MS = 600_000  # the first episode may wait for the planner's kernels to compile (cold cache, busy machine)
STEP_MS = 120_000
BACKGROUND_POLL = "/health"  # the header polls it on its own timer: not a request of the step

# The end of a timed action: wait for the scene to show step `k` and one frame more; the milliseconds since t0.
_WAIT_FOR_STEP = """
  await new Promise((done) => {
    const shown = () => document.querySelector('#scene').dataset.step === String(k);
    const check = () => (shown() ? done() : requestAnimationFrame(check));
    check();
  });
  await new Promise((done) => requestAnimationFrame(() => done()));
  return performance.now() - t0;
}"""

# Click `sel`, then wait for step `k`.
CLICK_AND_WAIT = (
    """async ([sel, k]) => {
  const t0 = performance.now();
  document.querySelector(sel).click();"""
    + _WAIT_FOR_STEP
)

# Move the timeline to step `k` with the page's view cache emptied (a step taken but not fetched lately, as when
# dragging the timeline far), then wait for it.
JUMP_AND_WAIT = (
    """async (k) => {
  if (window.__inspector.views) window.__inspector.views.clear(); // (older pages keep no views)
  const t0 = performance.now();
  const tl = document.querySelector('#timeline');
  tl.value = String(k);
  tl.dispatchEvent(new Event('input'));"""
    + _WAIT_FOR_STEP
)


def _summary(xs: list[float]) -> dict[str, float]:
    return {"median": statistics.median(xs), "min": min(xs), "max": max(xs)}


def run(planner: str, iterations: int, steps: int, seed: int, chromium: str) -> dict[str, Any]:
    """Measure `steps` new steps and as many steps already taken; return the JSON report."""
    from playwright.sync_api import sync_playwright  # a dev dependency: only this bench needs it

    with tempfile.TemporaryDirectory() as tmp:
        proc, url = start_server(
            Path(tmp) / "jobs.sqlite", Path(tmp) / "server.log", {"LANECHANGE_API_KEY": KEY}, ["--workers", "1"]
        )
        try:
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS)
                # Playwright's wait_for_function evaluates its predicate with eval, which the UI's CSP forbids
                # (script-src 'self', server.browser): the bench lifts the policy for its own probes only.
                page = browser.new_context(viewport=VIEWPORT, bypass_csp=True).new_page()
                seen: list[Any] = []
                page.on("requestfinished", lambda r: seen.append(r))
                page.goto(url + "/#/inspector")
                page.fill("#api-key", KEY)
                page.click("#key-use")
                page.wait_for_function("document.querySelector('#key-form').dataset.ok === 'true'")
                page.wait_for_selector(f"select[name=planner] option[value={planner}]", state="attached")
                page.select_option("select[name=planner]", planner)
                page.fill("input[name=iterations]", str(iterations))
                page.fill("input[name=seed]", str(seed))
                page.wait_for_selector("#create-episode:enabled", timeout=READY_MS)
                page.click("#create-episode")
                page.wait_for_function("document.querySelector('#metrics').dataset.view === '0'", timeout=READY_MS)
                # The scene on screen, as a user stepping looks at it: the cards that load when on screen (the belief
                # per parameter, the tree explorer) are below it.
                page.evaluate("window.scrollTo(0, 0)")
                # One step unmeasured: the first plan of a fresh server may still compile.
                page.evaluate(CLICK_AND_WAIT, ["#step-btn", 1])
                rows: dict[str, list[dict[str, float]]] = {"new": [], "taken": [], "jump": []}
                k = 1

                def click(kind: str, sel: str | None, target: int) -> None:
                    seen.clear()
                    if sel is None:
                        ms = page.evaluate(JUMP_AND_WAIT, target)
                    else:
                        page.wait_for_selector(f"{sel}:enabled", timeout=STEP_MS)
                        ms = page.evaluate(CLICK_AND_WAIT, [sel, target])
                    page.wait_for_load_state("networkidle")  # late requests of this click still count
                    ours = [r for r in seen if not r.url.endswith(BACKGROUND_POLL)]
                    sizes = [r.sizes() for r in ours]
                    row = {
                        "ms": ms,
                        "requests": len(sizes),
                        "bytes": sum(s["responseBodySize"] + s["responseHeadersSize"] for s in sizes),
                        # request sent to last byte received, summed: the server and the wire; ms less this is
                        # what the page spends drawing (and waiting between requests)
                        "fetch_ms": sum(r.timing["responseEnd"] for r in ours),
                    }
                    if kind == "new":
                        plan = page.evaluate(f"window.__inspector.history[{target}].decision.plan_ms")
                        row.update(plan_ms=plan, overhead_ms=ms - plan)
                    rows[kind].append(row)

                for _ in range(steps):
                    if page.evaluate("window.__inspector.episode.done"):
                        break
                    k += 1
                    click("new", "#step-btn", k)
                for _ in range(len(rows["new"])):
                    click("taken", "#back-btn", k - 1)
                    click("taken", "#step-btn", k)
                for j in range(len(rows["new"])):
                    click("jump", None, j % k)
                browser.close()
        finally:
            proc.terminate()
            proc.wait(30)
    out: dict[str, Any] = {
        "planner": planner,
        "iterations": iterations,
        "seed": seed,
        "viewport": VIEWPORT,
        "chromium": chromium,
    }
    for kind, rs in rows.items():
        if not rs:
            continue
        out[kind] = {"n": len(rs), **{f: _summary([r[f] for r in rs]) for f in rs[0]}}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lanechange.bench.ui_step", description=__doc__.splitlines()[0])
    ap.add_argument("--planner", default="pomcpow")
    ap.add_argument("--iterations", type=int, default=300)
    ap.add_argument("--steps", type=int, default=20, help="new steps to time (as many steps taken are timed too)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--chromium", default=CHROMIUM)
    ap.add_argument("--json", action="store_true", help="print the report as JSON (else a short summary)")
    a = ap.parse_args(argv)
    if not Path(a.chromium).exists():
        print(f"ui_step: {a.chromium} is missing (apt-get install chromium)", file=sys.stderr)
        return 2
    rep = run(a.planner, a.iterations, a.steps, a.seed, a.chromium)
    if a.json:
        print(json.dumps(rep, indent=2))
    else:
        for kind in ("new", "taken", "jump"):
            if kind in rep:
                r = rep[kind]
                print(
                    f"{kind}: n {r['n']} · median {r['ms']['median']:.0f} ms · requests {r['requests']['median']:.0f}"
                    f" · {r['bytes']['median'] / 1024:.1f} KB"
                )
    return 0


if __name__ == "__main__":
    sys.exit(main())
