"""`lanechange report --job ID --out DIR`: plots (SVG + PNG), cells.csv / cells.json and summary.md for jobs."""

from __future__ import annotations

import argparse
import json
from typing import Any

from lanechange.cli.main import CliError
from lanechange.cli.sweep import add_store_arg, open_store


def add_parser(sub: Any) -> None:
    """Register `report`."""
    p = sub.add_parser("report", help="write plots, a CSV of cells and a Markdown summary for stored jobs")
    p.add_argument("--job", action="append", default=[], help="job id (repeatable, or comma-separated)")
    p.add_argument("--all", action="store_true", help="the newest job of every study in the store")
    p.add_argument("--out", required=True, help="output directory")
    add_store_arg(p)
    p.add_argument("--json", action="store_true", help="print what was written as JSON")
    p.set_defaults(func=run)


def _job_ids(args: argparse.Namespace, store: Any) -> list[int]:
    ids: list[int] = []
    for item in args.job:
        for part in str(item).split(","):
            part = part.strip()
            if not part:
                continue
            try:
                ids.append(int(part))
            except ValueError:
                raise CliError(f"--job: not a job id: {part!r}") from None
    if args.all:
        newest: dict[str, int] = {}
        for job in store.list_jobs():  # newest first
            if job["episodes_done"] > 0:
                newest.setdefault(job["study"], job["id"])
        ids += sorted(newest.values())
    if not ids:
        raise CliError("give --job ID (or --all)")
    for job_id in ids:
        if store.get_job(job_id) is None:
            raise CliError(f"no job {job_id} in {store.path}")
    return list(dict.fromkeys(ids))


def run(args: argparse.Namespace) -> int:
    """Write the report."""
    from lanechange.extras import require
    from lanechange.jobs.report import write_report

    require("plots", "lanechange report")  # before the store is read

    store = open_store(args)
    ids = _job_ids(args, store)
    try:
        written = write_report(store, ids, args.out)
    except OSError as exc:
        raise CliError(f"cannot write the report: {exc}") from None
    if args.json:
        print(json.dumps(written))
    else:
        print(f"wrote {written['summary']}, {written['csv']} and {len(written['figures'])} figures (SVG + PNG)")
    return 0
