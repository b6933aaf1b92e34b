"""Browser tests of issue 21 item 7's smaller defects, one page walk on a real `lanechange serve` (no key): the job
form names every bad entry in one round and never estimates with a bad episode count; the compare list shows every
planner; a planner without a belief hides the per-parameter car list; step 0 of a searching planner says there is
no decision yet (not "does not search"); live episodes can be deleted; /favicon.ico is served."""

from __future__ import annotations

from pathlib import Path

import httpx
import pytest
from browser_helpers import CHROMIUM, click_ready, shot
from server_helpers import LiveServer

pytestmark = pytest.mark.skipif(not Path(CHROMIUM).exists(), reason=f"{CHROMIUM} is missing (apt-get install chromium)")
COMPILE_MS = 300_000  # a first episode may wait for its planner's kernels to compile on a busy 2-core machine


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with LiveServer(tmp_path_factory.mktemp("defects") / "jobs.sqlite") as srv:
        yield srv


@pytest.fixture
def page(local_page):
    """The shared loopback-only page (tests/conftest.py)."""
    return local_page


def test_job_form_names_every_bad_entry_in_one_round(server, page):
    page.goto(server.url + "/#/jobs")
    page.wait_for_function("document.querySelector('#job-form input[name=episodes]').min !== ''")
    # The form's three number inputs share one line.
    tops = [page.locator(f"#job-form input[name={n}]").bounding_box()["y"] for n in ("episodes", "iterations", "seed")]
    assert max(tops) - min(tops) < 1
    page.fill("#job-form input[name=lams]", "1, x2, 3")
    page.fill("#job-form input[name=episodes]", "-3")
    assert "× ? episodes" in page.text_content("#job-estimate") and "-3" not in page.text_content("#job-estimate")
    page.click("#submit-job")
    page.wait_for_function("document.querySelector('#job-form [data-error-for=lams]').textContent.length > 0")
    assert 'entry 2 ("x2")' in page.text_content("#job-form [data-error-for=lams]")
    assert "greater than or equal to 1" in page.text_content("#job-form [data-error-for=episodes]")


def test_inspector_small_defects(server, page):
    page.goto(server.url + "/#/inspector")
    page.wait_for_selector("#compare-planners option[value=heuristic]", state="attached")
    n = page.eval_on_selector("#compare-planners", "s => [s.size, s.options.length]")
    assert n[0] == n[1]  # every planner in view
    assert httpx.get(server.url + "/favicon.ico", timeout=10).status_code == 200
    # A planner without a belief: no empty car list.
    page.select_option("select[name=planner]", "heuristic")
    click_ready(page, "#create-episode")
    page.wait_for_function("document.querySelector('#metrics').dataset.view === '0'", timeout=COMPILE_MS)
    # The belief per parameter and the tree load when their cards are on screen (issue 29 item 3).
    page.locator("#params").scroll_into_view_if_needed()
    page.wait_for_function("document.querySelector('#param-car').hidden")
    heuristic = page.evaluate("location.hash.split('/')[2]")
    # A searching planner at step 0: no decision yet, not "does not search".
    page.select_option("select[name=planner]", "pomcpow")
    page.fill("#episode-form input[name=iterations]", "20")
    click_ready(page, "#create-episode")
    page.wait_for_function(f"location.hash !== '#/episode/{heuristic}'", timeout=COMPILE_MS)
    page.wait_for_function("document.querySelector('#belief-kind').textContent.includes('filter')", timeout=COMPILE_MS)
    page.locator("#params").scroll_into_view_if_needed()
    page.wait_for_function("!document.querySelector('#param-car').hidden")
    page.locator("#tree-browser").scroll_into_view_if_needed()
    page.wait_for_function("document.querySelector('#tree-browser').textContent.includes('no decision yet')")
    assert page.locator("#param-car").is_visible()
    # Live episodes can be deleted: the one on screen too.
    page.wait_for_selector(f"#live-episodes li[data-episode='{heuristic}']")
    page.click(f"#live-episodes li[data-episode='{heuristic}'] button.delete")
    page.wait_for_selector(f"#live-episodes li[data-episode='{heuristic}']", state="detached")
    assert httpx.get(f"{server.url}/api/episodes/{heuristic}", timeout=10).status_code == 404
    current = page.evaluate("location.hash.split('/')[2]")
    page.click(f"#live-episodes li[data-episode='{current}'] button.delete")
    page.wait_for_function("location.hash === '#/inspector'")
    page.wait_for_function("document.querySelector('#episode-id').textContent === ''")
    shot(page, "ui-defects.png")


# The heuristic at λ 1, ρ 1 on seeds 9-11 (episode k: seed 9 + k): seed 10 succeeds with one hard brake (unsafe).
UNSAFE_SUCCESS = {"planners": "heuristic", "lams": "1", "rhos": "1", "episodes": "3", "seed": "9"}


def test_a_successful_unsafe_episode_is_not_called_a_failure(server, page):
    """Issue 29 item 5: in a cell's episodes, a success with a safety violation reads "replay unsafe success", a
    failure "replay failure" and a clean success "replay", each row as its record says."""
    page.goto(server.url + "/#/jobs")
    page.select_option("select[name=study]", "custom")
    for name, value in UNSAFE_SUCCESS.items():
        page.fill(f"#job-form input[name={name}]", value)
    page.click("#submit-job")
    page.wait_for_function("/^#\\/jobs\\/\\d+$/.test(location.hash)")
    page.wait_for_function("document.querySelector('#job-status').dataset.status === 'done'", timeout=COMPILE_MS)
    page.wait_for_function("document.querySelectorAll('#episodes-table tr[data-episode]').length === 3")
    rows = page.eval_on_selector_all(
        "#episodes-table tr[data-episode]",
        "rs => rs.map(r => [r.dataset.success, r.dataset.unsafe, r.querySelector('a.inspect').textContent])",
    )
    want = {("true", "true"): "replay unsafe success", ("true", "false"): "replay"}
    for success, unsafe, label in rows:
        assert label == want.get((success, unsafe), "replay failure"), (success, unsafe, label)
    assert ["true", "true", "replay unsafe success"] in [list(r) for r in rows], rows  # seed 10 is one
