"""`lanechange` console command: one subcommand module per verb, each with add_parser(sub) and run(args)."""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from lanechange.cli.errors import CliError, OneLineParser, StoreFailure
from lanechange.extras import MissingExtra

# Subcommand name -> module in this package.  Each module defines add_parser(subparsers) and run(args) -> int.
SUBCOMMANDS = {
    "simulate": "lanechange.cli.simulate",
    "episode": "lanechange.cli.episode",
    "sweep": "lanechange.cli.sweep",
    "fidelity": "lanechange.cli.fidelity",
    "jobs": "lanechange.cli.jobs",
    "report": "lanechange.cli.report",
    "serve": "lanechange.cli.serve",
    "record": "lanechange.cli.record",
    "evaluate": "lanechange.cli.evaluate",
    "bench": "lanechange.cli.bench",
    "warmup": "lanechange.cli.warmup",
    "figure": "lanechange.cli.figure",
}


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="lanechange", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    for mod_name in SUBCOMMANDS.values():
        importlib.import_module(mod_name).add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    from lanechange.jobs.store import StoreWriteError

    parser = build_parser()
    args = parser.parse_args(argv)
    # The runner logs a failed job with its traceback for the service's log; here the job's error is printed once,
    # in one line, by the command itself.
    logging.getLogger("lanechange.jobs.runner").addHandler(logging.NullHandler())
    try:
        return int(args.func(args) or 0)
    except StoreWriteError as exc:  # e.g. submitting a job on a full disk: nothing was written
        print(f"lanechange {args.command}: error: {exc}", file=sys.stderr)
        return StoreFailure.exit_code
    except (CliError, MissingExtra) as exc:
        print(f"lanechange {args.command}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
