"""The user guide (issue 30 item 2): built by `make guide` (mkdocs --strict) into static/guide/, served offline by a
real `lanechange serve` at /guide/ and linked from the UI's header; where it is not built, /guide/ says how to build
it. And the README stays a newcomer's five-minute page whose Python example runs as written."""

from __future__ import annotations

import re
import subprocess
import sys
from html.parser import HTMLParser

import httpx
import pytest
from fastapi.testclient import TestClient
from server_helpers import REPO, LiveServer, make_settings

from lanechange.server.app import create_app

GUIDE = REPO / "static" / "guide"
README_MAX_LINES = 250
# Every page the issue asks for, by its source file under docs/guide/.
PAGES = (
    "index",
    "quickstart",
    "model",
    "reproducing",
    "experiments",
    "service",
    "visualizer",
    "gymnasium",
    "deployment",
    "reliability",
    "performance",
    "architecture",
    "api",
)


class _Loads(HTMLParser):
    """The URLs a page loads (scripts, stylesheets, images, frames), not the ones it only links to."""

    def __init__(self) -> None:
        super().__init__()
        self.urls: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        if tag in ("script", "img", "iframe") and a.get("src"):
            self.urls.append(a["src"] or "")
        if tag == "link" and a.get("href") and (a.get("rel") or "") in ("stylesheet", "preload", "icon"):
            self.urls.append(a["href"] or "")


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    if not (GUIDE / "index.html").is_file():
        pytest.fail("static/guide/ is not built: `make guide` builds it (make test does so before pytest)")
    with LiveServer(tmp_path_factory.mktemp("guide") / "jobs.sqlite") as live:
        yield live


def test_every_page_is_served_and_loads_nothing_from_outside(server):
    for page in PAGES:
        r = httpx.get(f"{server.url}/guide/{page}.html", timeout=10)
        assert r.status_code == 200, page
        assert "lanechange user guide" in r.text, page
        parser = _Loads()
        parser.feed(r.text)
        outside = [u for u in parser.urls if re.match(r"^(https?:)?//", u)]
        assert outside == [], (page, outside)
    assert httpx.get(f"{server.url}/guide/", timeout=10).status_code == 200


def test_the_api_page_holds_the_docstrings(server):
    text = httpx.get(f"{server.url}/guide/api.html", timeout=10).text
    assert "EpisodeConfig" in text and "FreewayEnv" in text
    assert "A seeded closed loop that can be stepped by the service or run to the end" in text


def test_the_ui_header_links_to_the_guide(server):
    index = httpx.get(server.url + "/", timeout=10).text
    assert 'href="/guide/"' in index


def test_an_unbuilt_guide_says_how_to_build_it(tmp_path):
    static = tmp_path / "static"
    static.mkdir()
    (static / "index.html").write_text("<!doctype html><title>ui</title>")
    with TestClient(create_app(make_settings(tmp_path, static_dir=str(static)))) as client:
        for path in ("/guide", "/guide/"):
            r = client.get(path)
            assert r.status_code == 404
            assert "make guide" in r.text


def test_the_readme_is_a_short_page_for_a_newcomer():
    lines = (REPO / "README.md").read_text().splitlines()
    assert len(lines) <= README_MAX_LINES
    text = "\n".join(lines)
    for must in ("make serve", "make test", "lanechange fidelity", "/guide/"):
        assert must in text
    for link in re.findall(r"\]\((docs/[^)#]+)", text):
        assert (REPO / link).is_file(), link


def test_the_readme_python_example_runs_as_written(tmp_path):
    """The README's ten-line example, run by a fresh interpreter from an empty folder (the installed package, as a
    user has it)."""
    text = (REPO / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) == 1
    code = blocks[0] + "\nassert record['steps'] >= 1 and obs.shape == env.observation_space.shape\n"
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert len(out.stdout.strip().splitlines()) == 1
