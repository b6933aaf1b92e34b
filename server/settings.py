"""Service settings: one frozen object built from defaults, `LANECHANGE_*` environment variables and CLI flags."""

from __future__ import annotations

import os
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

REPO_ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DB = Path("data") / "jobs.sqlite"  # the same default store as `lanechange sweep` / `lanechange jobs`
DEFAULT_STATIC = REPO_ROOT / "static"


@dataclass(frozen=True)
class ServerSettings:
    """Everything the app reads at start-up; every limit of the service is a named field."""

    host: str = "127.0.0.1"
    port: int = 8000
    db_path: str = str(DEFAULT_DB)
    workers: int | None = None  # job worker processes; None: CPU count
    job_backend: str = "local"  # jobs executor: local (process pool), ray, or inline (tests)
    ray_address: str | None = None  # with job_backend = ray: an existing cluster (None: start a local one)
    viser_port: int | None = 8080  # None or 0: no viser view
    api_key: str | None = None  # when set, mutating endpoints require X-API-Key
    cors_origins: tuple[str, ...] = ()  # empty: no CORS headers at all
    # Host names (the Host header, without the port) answered besides localhost, 127.0.0.1 and [::1]; other hosts
    # get 400, so a DNS-rebinding page cannot read a local service (server.browser; LANECHANGE_ALLOWED_HOSTS=a,b).
    allowed_hosts: tuple[str, ...] = ()
    static_dir: str = str(DEFAULT_STATIC)
    start_jobs: bool = True  # start the job runner in the lifespan
    start_views: bool = True  # start the optional viser / recording views in the lifespan
    warm_up: bool = True  # compile / load the numba kernels in the background at start-up (server.warmup)
    views_module: str = (
        "lanechange.server.views"  # optional module with `router` and `start(app, settings)` (server.hooks)
    )
    # Limits.
    max_live_episodes: int = 64  # least recently used episodes are evicted beyond this
    max_episode_mb: int = 1024  # memory of all live episodes (arrays: trees, rollouts, beliefs); LRU evicted beyond
    max_iterations: int = 5000  # search iterations per decision
    max_depth: int = 100  # search depth
    max_steps_per_request: int = 100  # `n` of one step request
    max_job_episodes: int = 200_000  # episodes in one job (cells × episodes per cell)
    max_request_bytes: int = 64 * 1024
    max_url_bytes: int = 8 * 1024  # path plus query string; longer answers 414
    header_timeout_s: float = 10.0  # request line and headers must arrive within this (server.http_protocol)
    body_timeout_s: float = 10.0  # each chunk of a request body must arrive within this (server.limits; 408)
    keep_alive_s: float = 5.0  # an idle keep-alive connection is closed after this
    max_connections: int = 400  # open connections plus running requests (503 beyond; /health always answered)
    max_connections_per_client: int = 64  # connections of one peer address counted; beyond, 503 except /health
    over_cap_head_timeout_s: float = 1.0  # head deadline of a connection beyond its client's cap (server.http_protocol)
    key_attempts_per_client: int = 10  # wrong keys / link tokens of one client per window; beyond, 429
    key_attempts_total: int = 100  # wrong keys / link tokens of all clients per window; beyond, 429 for everyone
    key_attempt_window_s: float = 60.0
    link_ttl_s: float = 600.0  # how long a link token (POST /api/links) opens its recording or stream
    max_head_bytes: int = 1024 * 1024  # request line plus headers uvicorn buffers (beyond it: 400 and close)
    max_tree_nodes: int = 20_000  # `max_nodes` of a decision request
    max_tree_bytes: int = 8 * 1024 * 1024  # JSON size of a decision's tree; fewer nodes are sent beyond it
    # Decision trees / scenes built at once (server.offloop); beyond it 503 with Retry-After (a decision waits first).
    # Two: each build is a Python thread the event loop shares the GIL with, and more do not finish sooner on 2 cores.
    max_builds: int = 2
    max_builds_per_episode: int = 1  # of those, for one episode
    max_build_seconds: float = 30.0  # a build taking longer answers 503 (its thread still holds its slot)
    max_build_wait_s: float = 30.0  # a decision waits this long for a build slot before a 503 (server.offloop)
    response_cache_mb: int = 64  # built decisions kept (server.offloop.ResponseCache); LRU dropped beyond
    max_recording_builds: int = 2  # recordings replayed at once; beyond it 503 with Retry-After
    max_planning: int = 0  # episode steps planning at once (the others wait); 0: the CPU count
    recording_cache_mb: int = 256  # disk space of built recordings (least recently used deleted first)
    recording_cache_dir: str = ""  # empty: "recordings" next to the job store
    retry_after_s: int = 5  # Retry-After of a 503 for a busy resource
    history_full_steps: int = 10  # a live episode keeps the full scene (tree) of this many latest steps
    stream_interval: float = 0.2  # default seconds between auto-played steps on the episode stream
    events_interval: float = 0.5  # seconds between job progress polls on the events stream
    status_cache_s: float = 0.25  # GET /api/jobs/{id} answers from a cache at most this old

    def planning_threads(self) -> int:
        """How many episode steps may plan at once (max_planning; 0: the CPU count)."""
        return self.max_planning if self.max_planning > 0 else os.cpu_count() or 1

    def recordings_dir(self) -> Path:
        """Where built recordings are cached."""
        return Path(self.recording_cache_dir) if self.recording_cache_dir else Path(self.db_path).parent / "recordings"

    def __post_init__(self) -> None:
        """A service may cap the search budget below core.bounds, never above it (one limit per field)."""
        from lanechange.core.bounds import EPISODE_BOUNDS

        for name, field in (("max_iterations", "iterations"), ("max_depth", "depth")):
            b = EPISODE_BOUNDS[field]
            value = getattr(self, name)
            if not b.lo <= value <= b.hi:
                raise ValueError(f"{name} must be within {b.describe()}, got {value}")

    def with_(self, **changes: Any) -> ServerSettings:
        """A copy with some fields replaced (None values are ignored)."""
        return replace(self, **{k: v for k, v in changes.items() if v is not None})

    @classmethod
    def from_env(cls, env: dict[str, str] | None = None, **overrides: Any) -> ServerSettings:
        """Defaults, then `LANECHANGE_<FIELD>` variables (e.g. LANECHANGE_API_KEY, LANECHANGE_DB), then overrides."""
        env = dict(os.environ if env is None else env)
        values: dict[str, Any] = {}
        aliases = {"db_path": "LANECHANGE_DB"}
        for f in fields(cls):
            name = aliases.get(f.name, f"LANECHANGE_{f.name.upper()}")
            raw = env.get(name)
            if raw is None or raw == "":
                continue
            values[f.name] = _parse(f.name, raw, f.default)
        return cls(**values).with_(**overrides)


def _parse(name: str, raw: str, default: Any) -> Any:
    """Convert one environment string to the type of the field's default."""
    if name in ("cors_origins", "allowed_hosts"):
        return tuple(o.strip() for o in raw.split(",") if o.strip())
    if isinstance(default, bool):
        return raw.strip().lower() in ("1", "true", "yes", "on")
    if name in ("api_key", "ray_address"):
        return raw
    if isinstance(default, int) or name in ("workers", "viser_port"):
        return int(raw)
    if isinstance(default, float):
        return float(raw)
    return raw
