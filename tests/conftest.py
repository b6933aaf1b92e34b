"""Fixtures shared by several test modules."""

from __future__ import annotations

import pytest
from browser_helpers import ARGS, CHROMIUM


@pytest.fixture(scope="module")
def browser():
    """Debian's chromium under Playwright, one per test module (a module's pages share it)."""
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()
