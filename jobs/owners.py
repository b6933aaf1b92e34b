"""Who runs a job: an owner token per runner (host, pid, a random suffix) and whether that runner may still be alive,
so a job whose runner died is re-queued and one whose runner lives is never taken from it.  Split from jobs.store
(issue 30 item 7)."""

from __future__ import annotations

import os
import socket
import time
import uuid

STALE_HEARTBEAT_S = 120.0
"""A running job whose owner has not written for this long is considered interrupted."""


def new_owner() -> str:
    """An owner token for a runner: host, pid and a random suffix."""
    return f"{socket.gethostname()}|{os.getpid()}|{uuid.uuid4().hex[:8]}"


def owner_alive(owner: str | None) -> bool:
    """Whether the runner that wrote `owner` may still be alive (always True for another host)."""
    if not owner:
        return False
    try:
        host, pid_s, _ = owner.split("|", 2)
        pid = int(pid_s)
    except ValueError:
        return False
    if host != socket.gethostname():
        return True
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return _not_zombie(pid)


def _not_zombie(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return True


def live(owner: str | None, heartbeat: float | None) -> bool:
    """Whether a running job's owner may be alive and has written within STALE_HEARTBEAT_S."""
    if not owner_alive(owner):
        return False
    return heartbeat is not None and time.time() - heartbeat < STALE_HEARTBEAT_S
