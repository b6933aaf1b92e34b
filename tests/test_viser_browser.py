"""Issue 29 item 5 in the browser: viser's own web client (Chromium) against a keyed ViserView. A wrong key is
called wrong and the field is emptied (viser's text field cannot mask what is typed, so nothing typed stays on
screen); the right key gives that page the controls, and no line on it says "read-only" any more."""

from __future__ import annotations

from pathlib import Path

import pytest
from browser_helpers import CHROMIUM
from server_helpers import free_port

from lanechange.core.episode import EpisodeConfig

pytest.importorskip("viser")
from lanechange.server.views.viser_view import KEY_NOTES, ViserView  # noqa: E402

pytestmark = pytest.mark.skipif(not Path(CHROMIUM).exists(), reason=f"{CHROMIUM} is missing (apt-get install chromium)")
KEY = "viser-browser-key"
CLIENT_MS = 60_000  # viser's bundled client (about 800 kB) parses and connects in a few seconds on a busy machine


@pytest.fixture
def view():
    v = ViserView("127.0.0.1", free_port(), EpisodeConfig(planner="heuristic", seed=1), api_key=KEY).start()
    yield v
    v.stop()


def key_field(page):
    """viser's "API key" text input: the text input of the nearest row holding the label (viser's label points
    at the GUI element's uuid, not at the input's id)."""
    return page.locator(
        "xpath=//label[normalize-space()='API key']/ancestor::div[.//input[not(@type) or @type='text']][1]//input"
    )


def test_viser_key_messages_in_the_browser(view, local_page):
    page = local_page
    page.goto(f"http://127.0.0.1:{view.port}/")
    page.get_by_text("Unlock controls").wait_for(timeout=CLIENT_MS)
    assert KEY_NOTES["locked"] in page.inner_text("body")
    field = key_field(page)
    field.fill("not-the-key")
    page.get_by_text("Unlock controls").click()
    page.get_by_text("this key is wrong").wait_for(timeout=CLIENT_MS)
    page.wait_for_function("() => !document.body.innerText.includes('not-the-key')", timeout=CLIENT_MS)
    assert field.input_value() == "" and page.get_by_text("New episode").count() == 0
    field.fill(KEY)
    page.get_by_text("Unlock controls").click()
    page.get_by_text("New episode").wait_for(timeout=CLIENT_MS)
    page.get_by_text("key accepted").wait_for(timeout=CLIENT_MS)
    text = page.inner_text("body")
    assert "read-only" not in text and KEY not in text and field.input_value() == ""
