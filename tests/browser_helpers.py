"""Shared helpers of the browser tests: Debian's chromium, its flags, screenshots, and a loopback-only guard."""

from __future__ import annotations

import os
import time

from server_helpers import REPO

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


def shot(page, name: str) -> None:
    """A full-page screenshot in artifacts/ (gitignored)."""
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / name), full_page=True)


def local_only(ctx, outside: list[str]) -> None:
    """Block (and note in `outside`) every request to anything but the test server's loopback address."""

    def handle(route):
        url = route.request.url
        if url.startswith(("http://127.0.0.1", "ws://127.0.0.1", "data:", "blob:")):
            route.continue_()
        else:
            outside.append(url)
            route.abort()

    ctx.route("**/*", handle)


READY_MS = 300_000
"""How long a control may stay disabled while the server's background warm-up compiles its planner's kernels (a
cold cache on a loaded 2-core machine: minutes; static/js/warmup.js enables it when the planner is ready)."""


def click_ready(page, selector: str) -> None:
    """Click a control once the warm-up banner has enabled it (a plain click gives up after 30 s)."""
    page.wait_for_selector(f"{selector}:enabled", timeout=READY_MS)
    page.click(selector)


POLL_MS = 50  # how often csp_safe_wait_for_function evaluates its predicate
DEFAULT_WAIT_MS = 30_000  # Playwright's default timeout


def csp_safe_wait_for_function(page, expression: str, arg=None, timeout: float | None = None, polling=None):
    """Page.wait_for_function that works under the UI's Content-Security-Policy (issue 28 item 4): Playwright's own
    compiles its predicate inside the page, which a policy without 'unsafe-eval' forbids (EvalError, and a CSP
    report the tests count as a failure); this one evaluates the predicate through the DevTools protocol, which the
    page's policy does not govern, every POLL_MS until it is truthy.  A predicate that throws (an element not there
    yet, a navigation under way) is tried again until the timeout, then its error is raised."""
    from playwright.sync_api import Error, TimeoutError

    deadline = time.monotonic() + (DEFAULT_WAIT_MS if timeout is None else timeout) / 1000
    last: Exception | None = None
    while True:
        try:
            value = page.evaluate(expression, arg)
            if value:
                return value
        except Error as exc:
            last = exc
        if time.monotonic() > deadline:
            if last is not None:
                raise last
            raise TimeoutError(f"wait_for_function timed out after {timeout} ms: {expression[:200]}")
        page.wait_for_timeout(POLL_MS)


def install_csp_safe_waits() -> None:
    """Make every Page's wait_for_function the CSP-safe one (tests/conftest.py calls it once; without Playwright,
    nothing to do: the browser tests skip)."""
    try:
        from playwright.sync_api import Page
    except ImportError:
        return

    Page.wait_for_function = csp_safe_wait_for_function  # type: ignore[method-assign]
