"""Fixtures shared by several test modules."""

from __future__ import annotations

import pytest
from browser_helpers import ARGS, CHROMIUM, install_csp_safe_waits, local_only

install_csp_safe_waits()  # every page: the UI runs under its CSP, which forbids Playwright's in-page eval


@pytest.fixture(scope="module")
def browser():
    """Debian's chromium under Playwright, one per test module (a module's pages share it)."""
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


@pytest.fixture
def local_page(browser):
    """A page whose requests must all go to 127.0.0.1, and which must raise no script error and break no rule of
    the server's Content-Security-Policy (issue 28 item 4: the UI works with it on)."""
    ctx = browser.new_context(viewport={"width": 1440, "height": 1000})
    outside: list[str] = []
    local_only(ctx, outside)
    page = ctx.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.on("console", lambda m: "Content Security Policy" in m.text and errors.append(m.text))
    yield page
    ctx.close()
    assert errors == [] and outside == [], (errors, outside)
