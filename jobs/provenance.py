"""Provenance: the code that ran a job, so a store never mixes code versions silently (issue 22 item 5).

A job's identity is its spec hash; the code is recorded beside it: the package version (``lanechange.__version__``)
and the hash of the kernel sources that core/jit.py keys its numba cache by (``core.jit._source_hash``: every source
under core/ but the oracles).  A job records the code that created it, and every other code that later ran it
(only when asked to: ``--allow-other-code``, ``allow_other_code`` in the API), in order, as comma-separated lists in
the store's ``code_version`` and ``kernel_hash`` columns.

A job is *of this code* when every code that ran it is this one.  Reusing a finished job (``lanechange fidelity``,
``POST /api/jobs``) or resuming an unfinished one (``sweep``, ``fidelity``, ``jobs resume``, the API) that is not is
refused with one line naming both codes, unless the flag asks for it.  Jobs stored before provenance existed have
NULL columns and read as "unknown": they are other code (their episodes may come from any version), refused the
same way.  A resume that was allowed records this code on the job, so the service's runner, which only takes queued
jobs whose latest code is its own, then runs it.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from typing import Any

UNKNOWN = "unknown"
"""The version and kernel hash of a job stored before provenance was recorded."""


@dataclass(frozen=True)
class Provenance:
    """One code version: the package version and the kernel-source hash."""

    version: str
    kernels: str

    def label(self) -> str:
        """``lanechange 0.1.0, kernels 1a2b3c4d5e6f7a8b``."""
        return f"lanechange {self.version}, kernels {self.kernels}"

    def to_dict(self) -> dict[str, str]:
        """``{"version": ..., "kernels": ...}``."""
        return {"version": self.version, "kernels": self.kernels}


def kernel_source_hash() -> str:
    """The hash core/jit.py keys the numba cache by (its sources now)."""
    from lanechange.core.jit import _source_hash

    return _source_hash()


@cache
def current() -> Provenance:
    """The code of this process: the kernel sources as they were when it first asked (what it imported), not as
    they may have been edited since."""
    from lanechange import __version__

    return Provenance(__version__, kernel_source_hash())


def codes_of(job: dict[str, Any]) -> list[Provenance]:
    """Every code that ran a job (a store row), oldest first; [unknown] for a job stored without provenance."""
    versions = (job.get("code_version") or UNKNOWN).split(",")
    kernels = (job.get("kernel_hash") or UNKNOWN).split(",")
    return [Provenance(v, k) for v, k in zip(versions, kernels, strict=False)]


def code_label(job: dict[str, Any]) -> str:
    """The codes of a job as one string: ``lanechange 0.1.0, kernels …`` (several joined by " then ")."""
    return " then ".join(c.label() for c in codes_of(job))


def code_fields(job: dict[str, Any]) -> dict[str, str]:
    """``code_version`` and ``kernel_hash`` of a job as shown (API, CSV / JSON, reports): "unknown" when NULL."""
    return {"code_version": job.get("code_version") or UNKNOWN, "kernel_hash": job.get("kernel_hash") or UNKNOWN}


def appended(job: dict[str, Any], code: Provenance) -> tuple[str, str] | None:
    """The (code_version, kernel_hash) columns with `code` added as the job's latest code; None when it already is."""
    codes = codes_of(job)
    if codes[-1] == code:
        return None
    return ",".join([c.version for c in codes] + [code.version]), ",".join([c.kernels for c in codes] + [code.kernels])


class OtherCodeError(RuntimeError):
    """A job made (or run) by other code than this process's, reused or resumed without the flag."""


def check_same_code(job: dict[str, Any], *, allow: bool, now: Provenance | None = None) -> None:
    """OtherCodeError (one line naming both codes) unless every code that ran `job` is this one, or `allow`."""
    now = now or current()
    if allow or all(c == now for c in codes_of(job)):
        return
    raise OtherCodeError(
        f"job {job['id']} was run by other code ({code_label(job)}; this is {now.label()}), so its episodes would "
        "mix code versions; --allow-other-code (API: allow_other_code) uses it anyway"
    )


def runs_here(job: dict[str, Any], now: Provenance | None = None) -> bool:
    """Whether a runner may run `job` without asking: its latest code is this one (it was made here, or a resume
    with the flag recorded this code on it)."""
    return codes_of(job)[-1] == (now or current())
