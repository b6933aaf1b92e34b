"""The optional extras of the install (pyproject.toml, issue 30 item 6) and the one-line error of a missing one.

The base install is the simulator, the filters, the planners, the Gymnasium env, sweeps, reports and the CLI.  What
needs more names its extra: ``lanechange serve`` needs ``serve``, ``lanechange record`` and the service's recordings
``record``, ``--backend ray`` ``ray``, the env's ``render_mode="human"`` ``human``, the figures of ``lanechange
report`` (and ``evaluate --out``) ``plots``.  A command whose extra is missing
stops before doing anything with :class:`MissingExtra`, one line saying what to install (the CLI prints it and exits
2, the service answers 501 naming it).  Only import specs are looked up (``importlib.util.find_spec``): nothing is
imported, so asking costs microseconds.
"""

from __future__ import annotations

import importlib.util

EXTRAS: dict[str, tuple[str, ...]] = {
    "serve": ("fastapi", "uvicorn", "websockets", "fastapi_offline", "viser", "matplotlib"),
    "record": ("rerun", "fastapi"),  # the recorder lives in server.views, whose package imports fastapi
    "ray": ("ray",),
    "human": ("pygame",),
    "plots": ("matplotlib",),
}
"""Each extra and the top-level modules it brings (pyproject.toml's [project.optional-dependencies])."""


class MissingExtra(ImportError):
    """An optional extra that a command needs is not installed; the message is the one line to print."""

    exit_code = 2

    def __init__(self, extra: str, what: str, missing: list[str]) -> None:
        super().__init__(
            f"{what} needs the '{extra}' extra ({', '.join(missing)} not installed): pip install 'lanechange[{extra}]'"
        )
        self.extra = extra


def missing(extra: str) -> list[str]:
    """The modules of `extra` that cannot be imported here (none: the extra is installed)."""
    return [m for m in EXTRAS[extra] if importlib.util.find_spec(m) is None]


def require(extra: str, what: str) -> None:
    """Raise MissingExtra naming `extra` when any of its modules is missing; `what` is the command that needs it."""
    gone = missing(extra)
    if gone:
        raise MissingExtra(extra, what, gone)
