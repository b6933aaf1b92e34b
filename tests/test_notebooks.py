"""The notebooks of examples/ run (issue 30 item 3): each jupytext percent script becomes a notebook and is executed
by a real Jupyter kernel (nbclient, ipykernel) at its tiny size (EXAMPLE_SIZE=tiny), and the figures it promises
are there in its outputs.  They are stored as plain-text scripts, so git never holds an output."""

from __future__ import annotations

from pathlib import Path

import jupytext
import nbformat
import pytest
from nbclient import NotebookClient
from server_helpers import REPO

EXAMPLES = REPO / "examples"
NOTEBOOKS = sorted(EXAMPLES.glob("*.py"))
CELL_TIMEOUT_S = 900  # a cell that compiles kernels on a cold cache, or trains PPO, on 2 shared cores
IMAGES = {"01_first_episode.py": 3, "02_scenario2_figure.py": 1, "03_ppo_vs_pomcpow.py": 0}
"""The figures each notebook shows inline (the scene, the tree, the belief; the Scenario 2 figure)."""


def test_there_are_three_notebooks_and_no_stored_outputs() -> None:
    assert [p.name for p in NOTEBOOKS] == sorted(IMAGES)
    assert not list(EXAMPLES.glob("*.ipynb"))  # plain-text percent scripts only: no outputs in git
    for path in NOTEBOOKS:
        assert path.read_text().startswith("# %% [markdown]"), path.name


def _images(nb: nbformat.NotebookNode) -> int:
    return sum("image/png" in out.get("data", {}) for cell in nb.cells for out in cell.get("outputs", []))


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs_at_its_tiny_size(path: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("EXAMPLE_SIZE", "tiny")
    monkeypatch.setenv("SB3_LOGDIR", str(tmp_path))  # SB3's learn() would make an SB3-<time> folder in /tmp
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    nb = jupytext.read(path)
    assert len(nb.cells) >= 4 and nb.cells[0].cell_type == "markdown"
    NotebookClient(
        nb, timeout=CELL_TIMEOUT_S, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}
    ).execute()
    errors = [out for cell in nb.cells for out in cell.get("outputs", []) if out.get("output_type") == "error"]
    assert not errors
    assert _images(nb) >= IMAGES[path.name]
