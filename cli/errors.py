"""The CLI's one error type, in its own module so `lanechange` and the subcommands share one class."""

from __future__ import annotations

import argparse
import re
import sys
from typing import Any, NoReturn


class CliError(Exception):
    """A bad argument: printed as one line, exit code 2."""

    exit_code = 2


class OneLineParser(argparse.ArgumentParser):
    """argparse with the CLI's error form: `prog: error: message` in one line (no usage block), exit code 2; and
    `-inf` / `-nan` read as values like `-1.5` is, not as unknown flags (issue 19, D10).  Subcommand parsers are
    made of the same class (argparse's default parser_class)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        # argparse's own test for "a negative number, not a flag", widened to the float spellings of infinity/NaN.
        self._negative_number_matcher = re.compile(r"^-(\d+|\d*\.\d+|inf|infinity|nan)$", re.IGNORECASE)

    def error(self, message: str) -> NoReturn:
        """One line on stderr, exit 2 (argparse prints the usage block first)."""
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(2)


class StoreFailure(CliError):
    """The store refused a write mid-run (a full disk, a read-only file): one line naming the store, its free space
    and what is stored, exit code 1; the job is resumable (issue 19, D3)."""

    exit_code = 1


def flag_error(exc: Any) -> CliError:
    """A core.bounds.ConfigError as the one-line CLI error naming the flag (`--plan-rho must be in [0, 1], ...`)."""
    sep = " " if exc.message.startswith("must") else ": "
    return CliError(f"--{exc.field.replace('_', '-')}{sep}{exc.message}")


def check_flags(args: Any, fields: tuple[str, ...]) -> None:
    """Check the named episode fields of parsed arguments against core.bounds (CliError naming the flag)."""
    from lanechange.core.bounds import ConfigError, check_value

    for field in fields:
        value = getattr(args, field, None)
        if value is None:
            continue
        try:
            check_value(field, value)
        except ConfigError as exc:
            raise flag_error(exc) from None
