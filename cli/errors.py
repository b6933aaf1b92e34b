"""The CLI's one error type, in its own module so `lanechange` and the subcommands share one class."""

from __future__ import annotations

from typing import Any


class CliError(Exception):
    """A bad argument: printed as one line, exit code 2."""

    exit_code = 2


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
