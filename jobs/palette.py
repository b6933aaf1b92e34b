"""The one palette of planners (issue 29 item 2): ``static/palette.json``, read here for the matplotlib figures and
reports (viser shows one episode: no planner colours), and by the browser (static/js/palette.js), so a planner has
one hue everywhere.

Each planner has an Okabe-Ito hue (colour-blind safe) in two tones, ``dark`` for the UI's dark background and
``light`` for figures on white, each at a contrast of at least ``min_contrast`` (WCAG 2 relative luminance) against
its background; the paper's own curves keep their planner's hue in the ``paper`` line and marker style.
"""

from __future__ import annotations

import json
from functools import cache
from importlib import resources
from typing import Any, Literal

Background = Literal["dark", "light"]


@cache
def palette() -> dict[str, Any]:
    """The parsed ``static/palette.json`` (read once)."""
    return json.loads(resources.files("lanechange.static").joinpath("palette.json").read_text(encoding="utf-8"))


def planner_color(name: str, background: Background = "light") -> str:
    """A planner's colour (hex) for `background`; a planner outside the palette gets one of the ``other`` greys,
    picked by its name so it is stable across figures."""
    pal = palette()
    if name in pal["planners"]:
        return str(pal["planners"][name][background])
    others = pal["other"][background]
    return str(others[sum(map(ord, name)) % len(others)])


def planner_marks(name: str) -> tuple[str, str]:
    """A planner's matplotlib (marker, linestyle)."""
    st = palette()["planners"].get(name, palette()["other"])
    return str(st["marker"]), str(st["linestyle"])


def relative_luminance(hex_color: str) -> float:
    """WCAG 2 relative luminance of ``#rrggbb``."""

    def lin(c: float) -> float:
        return c / 12.92 if c <= 0.03928 else ((c + 0.055) / 1.055) ** 2.4

    r, g, b = (int(hex_color[i : i + 2], 16) / 255 for i in (1, 3, 5))
    return 0.2126 * lin(r) + 0.7152 * lin(g) + 0.0722 * lin(b)


def contrast(a: str, b: str) -> float:
    """WCAG 2 contrast ratio of two ``#rrggbb`` colours (1 to 21)."""
    la, lb = sorted((relative_luminance(a), relative_luminance(b)), reverse=True)
    return (la + 0.05) / (lb + 0.05)
