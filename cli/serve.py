"""`lanechange serve`: the HTTP service (FastAPI on uvicorn) with the job runner and the live views."""

from __future__ import annotations

import argparse
import ipaddress
import sys


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register the `serve` subcommand."""
    p = sub.add_parser(
        "serve",
        help="run the HTTP service",
        description="Serve the API, the browser UI at / and the docs at /docs. Flags override LANECHANGE_* variables.",
    )
    p.add_argument("--host", default=None, help="bind address (default 127.0.0.1; LANECHANGE_HOST)")
    p.add_argument("--port", type=int, default=None, help="API port (default 8000; LANECHANGE_PORT)")
    p.add_argument(
        "--db", default=None, help="SQLite job store (default data/jobs.sqlite, as for sweep; LANECHANGE_DB)"
    )
    p.add_argument("--workers", type=int, default=None, help="job worker processes (default: CPU count)")
    p.add_argument("--viser-port", type=int, default=None, help="viser live view port (default 8080; 0 disables)")
    p.add_argument("--log-level", default="info", choices=["critical", "error", "warning", "info", "debug"])
    p.set_defaults(func=run)


def _is_loopback(host: str) -> bool:
    """Whether `host` only accepts local connections."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _check_store(path: str) -> None:
    """Open the job store once before serving: a corrupt file or an unwritable location is one line, exit 2
    (jobs.store.Store runs SQLite's quick check read-only first and never modifies a corrupt file)."""
    from lanechange.cli.errors import CliError
    from lanechange.jobs.store import Store, StoreError

    try:
        Store(path).close()
    except StoreError as exc:
        raise CliError(f"--db: {exc}") from None


def run(args: argparse.Namespace) -> int:
    """Build the settings, then serve until interrupted (graceful shutdown re-queues unfinished work)."""
    from lanechange.extras import require

    require("serve", "lanechange serve")
    import uvicorn

    from lanechange.cli.main import CliError
    from lanechange.server.app import create_app
    from lanechange.server.http_protocol import uvicorn_options
    from lanechange.server.offloop import favour_the_loop
    from lanechange.server.ports import port_free
    from lanechange.server.settings import ServerSettings

    try:
        settings = ServerSettings.from_env(
            host=args.host, port=args.port, db_path=args.db, workers=args.workers, viser_port=args.viser_port
        )
    except ValueError as exc:
        raise CliError(f"bad LANECHANGE_* environment value: {exc}") from exc
    if not 0 < settings.port < 65536:
        raise CliError(f"--port must be in 1..65535, got {settings.port}")
    if settings.workers is not None and settings.workers < 1:
        raise CliError(f"--workers must be >= 1, got {settings.workers}")
    if settings.viser_port is not None and not 0 <= settings.viser_port < 65536:
        raise CliError(f"--viser-port must be in 0..65535, got {settings.viser_port}")
    if not port_free(settings.host, settings.port):
        raise CliError(f"--port {settings.port} is already in use on {settings.host}")
    if settings.viser_port and not port_free(settings.host, settings.viser_port):
        raise CliError(f"--viser-port {settings.viser_port} is already in use on {settings.host} (0 turns viser off)")
    if settings.start_jobs:
        _check_store(settings.db_path)
    if not _is_loopback(settings.host) and not settings.api_key:
        print(
            f"warning: serving on {settings.host} without LANECHANGE_API_KEY: anyone who can reach it may mutate",
            file=sys.stderr,
        )
    app = create_app(settings)
    favour_the_loop()  # a 1 ms GIL switch interval and a frozen start-up heap: /health stays fast during builds
    # Timeouts and caps (server.http_protocol): request-head deadline, keep-alive idle, connection cap, sizes.
    uvicorn.run(app, host=settings.host, port=settings.port, log_level=args.log_level, **uvicorn_options(settings))
    return 0
