"""Disk-space helpers shared by the job store (jobs.store: a write that fails names the free space) and the views'
recording cache (server.views.recording), which must not import ``jobs`` for them (issue 30 item 7)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

BYTE_UNITS = ("B", "KiB", "MiB", "GiB")
STEP = 1024
"""Binary units: each is STEP times the one before."""


def free_bytes(path: str | os.PathLike[str]) -> int | None:
    """Free bytes on the filesystem that holds `path` (its directory when it does not exist), None if unknown."""
    target = Path(path)
    for candidate in (target, *target.parents):
        try:
            return shutil.disk_usage(candidate).free
        except OSError:
            continue
    return None


def format_bytes(n: int | None) -> str:
    """1536 -> '1.5 KiB' (None -> 'unknown')."""
    if n is None:
        return "unknown"
    size = float(n)
    for unit in BYTE_UNITS:
        if size < STEP or unit == BYTE_UNITS[-1]:
            return f"{size:.0f} {unit}" if unit == BYTE_UNITS[0] else f"{size:.1f} {unit}"
        size /= STEP
    raise AssertionError("unreachable")
