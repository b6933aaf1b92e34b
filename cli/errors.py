"""The CLI's one error type, in its own module so `python -m cli.main` and the subcommands share one class."""


class CliError(Exception):
    """A bad argument: printed as one line, exit code 2."""
