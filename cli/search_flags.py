"""The search flags the commands that run planners share (`episode`, `sweep`)."""

from __future__ import annotations

import argparse

from lanechange.core.bounds import UNVISITED_RULES


def add_unvisited_arg(p: argparse.ArgumentParser, default: str | None) -> None:
    """--unvisited {inf,original}: the UCB of an unvisited action (core.bounds.UNVISITED_RULES, issue 22 item 6)."""
    p.add_argument(
        "--unvisited",
        choices=UNVISITED_RULES,
        default=default,
        help="UCB of an unvisited action: inf (SPEC §7, the default) or original (the original code's: its q of 0 "
        "on a node's first two selections, ties to the first in the original's action order)",
    )
