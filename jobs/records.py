"""The SPEC §8 per-episode record as the job store keeps it: its SQLite columns and the check every record passes
before it is written (a NaN stored as NULL would break the NOT NULL column, so a bad record fails here, loudly, as an
episode error: issue 10, defect 2).  Split from jobs.store (issue 30 item 7); jobs.store re-exports its names."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from lanechange.core.record import EPISODE_RECORD, RECORD_KEYS

__all__ = ["BOOL_KEYS", "EPISODE_FIELDS", "RECORD_KEYS", "RecordError", "stored_value", "validate_record"]

_SQL_TYPES = {str: "TEXT NOT NULL", float: "REAL NOT NULL", int: "INTEGER NOT NULL", bool: "INTEGER NOT NULL"}
# The SPEC §8 per-episode record (core.record, its one definition), in storage order, with SQLite types.
EPISODE_FIELDS: tuple[tuple[str, str], ...] = tuple((f.name, _SQL_TYPES[f.type]) for f in EPISODE_RECORD)
BOOL_KEYS = tuple(f.name for f in EPISODE_RECORD if f.type is bool)
"""The record's bool fields, stored as INTEGER 0 / 1 and read back as bools."""


class RecordError(ValueError):
    """An episode record that cannot be stored as it is (a missing, non-finite or mistyped field)."""


def validate_record(rec: dict[str, Any]) -> None:
    """Check a record against EPISODE_FIELDS before it is written: every field present, REAL fields finite numbers,
    INTEGER fields whole numbers, TEXT fields strings.  SQLite would store a NaN as NULL and the NOT NULL column
    would refuse the row, so a bad record must fail here, loudly, as an episode error (issue 10, defect 2)."""
    for name, kind in EPISODE_FIELDS:
        if name not in rec or rec[name] is None:
            raise RecordError(f"record field {name!r} is missing")
        v = rec[name]
        if isinstance(v, np.generic):
            v = v.item()
        sql_type = kind.split()[0]
        if sql_type == "TEXT":
            ok = isinstance(v, str)
        elif sql_type == "INTEGER":
            ok = isinstance(v, bool | int) or (isinstance(v, float) and math.isfinite(v) and v.is_integer())
        else:
            ok = isinstance(v, bool | int) or (isinstance(v, float) and math.isfinite(v))
        if not ok:
            raise RecordError(
                f"record field {name!r} = {v!r} is not a {'finite ' if sql_type == 'REAL' else ''}{sql_type} value"
            )


def stored_value(rec: dict[str, Any], key: str) -> Any:
    """Record field `key` as SQLite takes it (a bool as 0 / 1, a numpy scalar as its Python value)."""
    v = rec[key]
    if key in BOOL_KEYS:
        return int(bool(v))
    if isinstance(v, np.generic):
        return v.item()
    return v
