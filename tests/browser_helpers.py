"""Shared helpers of the browser tests: Debian's chromium, its flags, screenshots, and a loopback-only guard."""

from __future__ import annotations

import os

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
