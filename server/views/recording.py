"""rerun recordings of episodes, drawn from the same :class:`~server.views.scene.Scene` as the viser view.

Layout of a recording (application id ``lanechange``):

- timelines ``step`` (sequence: frame k is the state s_k the planner saw at step k, its decision and the belief it
  planned with; the last frame is the final state) and ``sim_time`` (duration, seconds of simulated time);
- ``scene/road`` (static edges), ``scene/road/dashes`` (lane lines sliding past as the ego drives),
  ``scene/target_lane``, ``scene/cars`` (Boxes2D with labels), ``scene/tree`` (line strips in the ego-speed frame),
  ``scene/values`` (ego action nodes, red to green), ``scene/particles`` and ``scene/particles/true`` (a strip along
  each car: the belief's sampled aggressiveness over the car's length and the true value in white);
- ``metrics/speed``, ``metrics/reward``, ``metrics/plan_ms``, ``metrics/unsafe``, ``metrics/hard_brakes`` (scalars);
- ``log/actions`` (text log of the actions taken).

The 2-D views use image coordinates (y down), so lateral positions are logged as ``-y``: lane 4 is on top.

Sinks: a file (``FileSink``), an in-memory byte buffer, and optionally rerun's gRPC server (``GrpcServerSink``) so a
viewer can watch an episode while it is stepped; a viewer that joins late receives the history.

Length (about 600 lines, over the project's 500): the recorder, the service's recording cache and the extraction
of rerun's web viewer are the one rerun feature, imported only with the ``record`` extra (lanechange.extras);
split, each part would import rerun on its own.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import hashlib
import importlib.metadata
import json
import logging
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import uuid
from collections.abc import Callable, Sequence
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from lanechange.core import params as P
from lanechange.server.views.scene import SEG_ROLLOUT_EGO, Scene, final_scene, step_with_scene
from lanechange.server.views.scene_tree import WEIGHT_MAX

log = logging.getLogger(__name__)

APP_ID = "lanechange"
ENTITY_PATHS = (
    "scene/road",
    "scene/road/dashes",
    "scene/target_lane",
    "scene/cars",
    "scene/cars/labels",
    "scene/tree",
    "scene/values",
    "scene/particles",
    "scene/particles/true",
    "metrics/speed",
    "metrics/reward",
    "metrics/plan_ms",
    "metrics/unsafe",
    "metrics/hard_brakes",
    "log/actions",
)
LABEL_COLOR = (20, 22, 26)  # car labels: dark text on rerun's light label plate
LABEL_POINT_RADIUS = 0.05  # the labels' anchor points, drawn about as small as rerun allows
TREE_RADIUS_MIN = 0.03  # metres: a rollout's line and the least visited tree edge ...
TREE_RADIUS_SPAN = 0.12  # ... and this much more for the most visited one
RERUN_DIST = "rerun-sdk"  # the distribution whose version keys the recording cache
TARGET_LABEL_INSET = 70.0  # metres from the road's start to the "target lane" label (in view at the default zoom)
SCALARS = {
    "speed": ("ego speed (m/s)", (40, 200, 80)),
    "reward": ("reward", (240, 200, 40)),
    "plan_ms": ("planning time (ms)", (120, 160, 255)),
    "unsafe": ("unsafe (hard brake or too slow)", (235, 60, 60)),
    "hard_brakes": ("hard brakes", (255, 140, 40)),
}


def _rr():
    import rerun as rr

    return rr


def default_blueprint():
    """Scene on top, scalars and the action log below."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Spatial2DView(
                origin="/scene",
                name="scene (ego-speed frame for the tree)",
                background=[30, 32, 36],
                visual_bounds=rrb.VisualBounds2D(x_range=[-10.0, 110.0], y_range=[-16.0, 5.0]),
            ),
            # One plot per unit, so a 300 ms planning time does not flatten a 30 m/s speed or a 0/1 flag.
            rrb.Horizontal(
                rrb.TimeSeriesView(origin="/metrics", contents=["/metrics/speed"], name="ego speed (m/s)"),
                rrb.TimeSeriesView(origin="/metrics", contents=["/metrics/plan_ms"], name="planning time (ms)"),
                rrb.TimeSeriesView(
                    origin="/metrics",
                    contents=["/metrics/reward", "/metrics/unsafe", "/metrics/hard_brakes"],
                    name="reward, unsafe flag, hard brakes",
                ),
                rrb.TextLogView(origin="/log", name="actions"),
                column_shares=[1, 1, 1, 1],
            ),
            row_shares=[3, 2],
        ),
        # Paused on the step timeline, so the viewer shows one frame at a time instead of playing past them.
        rrb.TimePanel(timeline="step", play_state="paused"),
        collapse_panels=True,
    )


def _tree_radii(scene: Scene) -> np.ndarray:
    """Line radii as the browser's canvas draws them (issue 29 item 1): tree edges wider with their visits
    (``seg_weight``), rollouts thin."""
    w = scene.seg_weight.astype(np.float64) / WEIGHT_MAX
    return np.where(scene.seg_kind >= SEG_ROLLOUT_EGO, TREE_RADIUS_MIN, TREE_RADIUS_MIN + TREE_RADIUS_SPAN * w)


def _flip(p: np.ndarray) -> np.ndarray:
    """Scene (x, y up) to rerun 2-D (x, y down)."""
    q = np.array(p, dtype=np.float32, copy=True)
    q[..., 1] *= -1.0
    return q


class EpisodeRecorder:
    """Logs scenes to a rerun recording stream: to a file, to memory and/or to a live gRPC server."""

    def __init__(
        self,
        path: str | os.PathLike | None = None,
        *,
        memory: bool = False,
        grpc_port: int | None = None,
        grpc_host: str = "127.0.0.1",
        recording_id: str | None = None,
        name: str = "",
    ) -> None:
        rr = _rr()
        self.rr = rr
        self.recording_id = recording_id or str(uuid.uuid4())
        self.rec = rr.RecordingStream(
            APP_ID, recording_id=self.recording_id, make_default=False, make_thread_default=False
        )
        self.path = Path(path) if path is not None else None
        self._stream = None
        self._buf = bytearray()
        self._lock = threading.Lock()
        self.grpc_uri: str | None = None
        bp = default_blueprint()
        if memory and (self.path is not None or grpc_port is not None):
            raise ValueError("the in-memory sink cannot be combined with other sinks; read the file instead")
        if memory:
            self._stream = self.rec.binary_stream()
            self.rec.send_blueprint(bp, make_active=True, make_default=True)
        else:
            sinks = []
            if self.path is not None:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                sinks.append(rr.FileSink(str(self.path)))
            if grpc_port is not None:
                server = rr.GrpcServerSink(bind_ip=grpc_host, port=int(grpc_port))
                self.grpc_uri = server.uri
                sinks.append(server)
            if not sinks:
                raise ValueError("no sink: give a path, memory=True or a grpc_port")
            self.rec.set_sinks(*sinks, default_blueprint=bp)
        self.frames = 0
        self._static_done = False
        self.name = name

    # ---- logging -------------------------------------------------------------------------------------------------
    def _log_static(self, scene: Scene) -> None:
        rr, rec = self.rr, self.rec
        rec.log(
            "scene/road",
            rr.LineStrips2D(_flip(scene.road_edges), colors=[200, 200, 200], radii=0.15, draw_order=-10),
            static=True,
        )
        x0, x1 = scene.road_x
        y = scene.target_lane_y
        # A translucent band over the target lane (a wide line: 2-D boxes are drawn as outlines only).
        rec.log(
            "scene/target_lane",
            rr.LineStrips2D([[[x0, -y], [x1, -y]]], colors=[[60, 120, 60, 50]], radii=1.9, draw_order=-20),
            static=True,
        )
        rec.log(
            "scene/target_lane/label",
            rr.Points2D(
                [[x0 + TARGET_LABEL_INSET, -y]],
                colors=[LABEL_COLOR],
                radii=LABEL_POINT_RADIUS,
                labels=["target lane"],
                show_labels=True,
                draw_order=-19,
            ),
            static=True,
        )
        for key, (label, color) in SCALARS.items():
            rec.log(f"metrics/{key}", rr.SeriesLines(names=label, colors=[color]), static=True)
        if self.name:
            rec.log("log/actions", rr.TextLog(self.name, level="INFO"), static=False)
        self._static_done = True

    def log_scene(self, scene: Scene) -> None:
        """Log one frame (the scene's step), with its cars, tree, values, particles, scalars and action text."""
        rr, rec = self.rr, self.rec
        with self._lock:
            if not self._static_done:
                self._log_static(scene)
            rec.set_time("step", sequence=int(scene.step))
            rec.set_time("sim_time", duration=float(scene.time))
            rec.log(
                "scene/road/dashes",
                rr.LineStrips2D(_flip(scene.lane_dashes), colors=[230, 230, 230], radii=0.1, draw_order=-10),
            )
            labels = [f"{lab} {v:.1f}" for lab, v in zip(scene.car_label, scene.car_speed, strict=True)]
            rec.log(
                "scene/cars",
                rr.Boxes2D(
                    centers=_flip(scene.car_center),
                    sizes=scene.car_size.astype(np.float32),
                    colors=scene.car_color,
                    draw_order=30,
                ),
            )
            # rerun writes a label in its entity's colour on a light plate: blue or red text on it is hard to read,
            # so the labels are their own entity in one dark colour.
            rec.log(
                "scene/cars/labels",
                rr.Points2D(
                    _flip(scene.car_center),
                    colors=[LABEL_COLOR],
                    radii=LABEL_POINT_RADIUS,
                    labels=labels,
                    show_labels=True,
                    draw_order=31,
                ),
            )
            rec.log(
                "scene/tree",
                rr.LineStrips2D(
                    _flip(scene.seg_points), colors=scene.seg_color, radii=_tree_radii(scene), draw_order=10
                ),
            )
            rec.log(
                "scene/values",
                rr.Points2D(
                    _flip(scene.value_points),
                    colors=scene.value_color,
                    radii=0.35,
                    labels=[
                        f"{P.ACTION_NAMES[a]} Q={q:.2f} n={n}"
                        for a, q, n in zip(scene.value_action, scene.value, scene.value_visits, strict=True)
                    ],
                    show_labels=False,
                    draw_order=20,
                ),
            )
            rec.log(
                "scene/particles",
                rr.Points2D(_flip(scene.part_points2), colors=scene.part_color, radii=0.12, draw_order=25),
            )
            rec.log(
                "scene/particles/true",
                rr.Points2D(_flip(scene.true_points2), colors=scene.true_color, radii=0.25, draw_order=26),
            )
            rec.log("metrics/speed", rr.Scalars(scene.ego_speed))
            if np.isfinite(scene.plan_ms):
                rec.log("metrics/plan_ms", rr.Scalars(scene.plan_ms))
            if scene.action >= 0:
                rec.log("metrics/reward", rr.Scalars(scene.reward))
                rec.log("metrics/unsafe", rr.Scalars(1.0 if scene.unsafe else 0.0))
                rec.log("metrics/hard_brakes", rr.Scalars(float(scene.hard_brakes)))
                text = (
                    f"step {scene.step}: {scene.action_name} (plan {scene.plan_ms:.1f} ms, {scene.iterations} it, "
                    f"{scene.n_nodes} nodes) reward {scene.reward:+.2f}"
                    + (" UNSAFE" if scene.unsafe else "")
                    + (f" -> {scene.terminal}" if scene.terminal else "")
                )
                rec.log("log/actions", rr.TextLog(text, level="WARN" if scene.unsafe else "INFO"))
            else:
                rec.log("log/actions", rr.TextLog(f"step {scene.step}: final state", level="INFO"))
            self.frames += 1

    def log_text(self, text: str, level: str = "INFO") -> None:
        with self._lock:
            self.rec.log("log/actions", self.rr.TextLog(text, level=level))

    # ---- output --------------------------------------------------------------------------------------------------
    def read_bytes(self) -> bytes:
        """Everything logged so far (memory sink only): each call returns the whole recording."""
        if self._stream is None:
            raise RuntimeError("read_bytes needs memory=True")
        with self._lock:
            chunk = self._stream.read(flush=True)
            if chunk:
                self._buf.extend(chunk)
            return bytes(self._buf)

    def flush(self) -> None:
        self.rec.flush()

    def close(self) -> None:
        """Flush and close every sink (the file is complete afterwards)."""
        with self._lock:
            try:
                if self._stream is not None:
                    chunk = self._stream.read(flush=True)
                    if chunk:
                        self._buf.extend(chunk)
                else:
                    self.rec.flush()
            finally:
                self.rec.disconnect()


def record_episode(
    episode: Any,
    recorder: EpisodeRecorder,
    *,
    max_steps: int | None = None,
    on_step: Any = None,
    plan_ms: Sequence[float] | None = None,
) -> int:
    """Step `episode` to its end (or max_steps), logging one frame per step and the final state; returns frames.

    `plan_ms` (per step, from the run being replayed) replaces the replay's own planning times in the recording, so
    a recording built later, on a busy server, shows how long the original run planned."""
    n = 0
    while not episode.done and (max_steps is None or n < max_steps):
        rec, scene = step_with_scene(episode)
        if plan_ms is not None and n < len(plan_ms):
            scene.plan_ms = float(plan_ms[n])
        recorder.log_scene(scene)
        n += 1
        if on_step is not None:
            on_step(rec, scene)
    recorder.log_scene(final_scene(episode))
    return recorder.frames


def recording_config(config: Any) -> Any:
    """The episode config with the tree and the rollouts collected (the views need them)."""
    return replace(config, collect_tree=True, collect_rollouts=True)


def episode_rrd_bytes(
    config: Any, steps: int, actions: list[int] | None = None, plan_ms: Sequence[float] | None = None
) -> bytes:
    """The .rrd of the first `steps` steps of an episode, replayed from its config (episodes are seeded).

    `actions` (the actions the live episode took) are compared with the replay; a difference is noted in the log.
    `plan_ms` are the live episode's planning times, shown instead of the replay's.  The replay collects the tree
    and rollouts, so the recording shows the search even if the live episode did not.
    """
    from lanechange.core.episode import Episode

    ep = Episode(recording_config(config))
    recorder = EpisodeRecorder(memory=True, name=_describe(config))
    taken: list[int] = []
    record_episode(ep, recorder, max_steps=steps, on_step=lambda rec, scene: taken.append(rec.action), plan_ms=plan_ms)
    if actions is not None and list(actions) != taken[: len(actions)]:
        recorder.log_text("note: the replay's actions differ from the live episode's", level="WARN")
    data = recorder.read_bytes()
    recorder.close()
    return data


# ---- the service's recordings: built once per (episode, step count), cached on disk, builds capped -------------------


class BuildsBusy(Exception):
    """Every recording build slot is taken (the service answers 503 with Retry-After)."""


class CacheWriteError(Exception):
    """A recording that was built but could not be written to the cache (a full or read-only disk); `full` says
    whether the disk had no room (HTTP 507) or refused otherwise (503)."""

    def __init__(self, root: Path, exc: OSError) -> None:
        from lanechange.disk import format_bytes, free_bytes
        from lanechange.server.errors import DISK_FULL_ERRNOS

        super().__init__(
            f"recordings: cannot write {root}: {exc.strerror or exc} ({format_bytes(free_bytes(root))} free on its "
            "disk)"
        )
        self.full = exc.errno in DISK_FULL_ERRNOS


@functools.cache
def rerun_version() -> str:
    """The installed rerun-sdk's version, read from its metadata: importing rerun itself takes most of a second, and
    a recording's cache key is computed on the event loop for every request (issue 19, item 2: /health waited)."""
    try:
        return importlib.metadata.version(RERUN_DIST)
    except importlib.metadata.PackageNotFoundError:
        return ""


class RecordingCache:
    """Recordings on disk, one file per key, at most `max_bytes` in all (least recently used files go first).

    Concurrent requests for one key share one build; at most `max_builds` builds run at once (beyond that,
    :class:`BuildsBusy`).  Lives on the event loop: ``get`` is a coroutine and the build runs in a worker thread,
    so a flood of requests holds no threads while it waits (issue 10, defect 4).
    """

    SUFFIX = ".rrd"

    def __init__(self, root: str | os.PathLike, max_bytes: int, max_builds: int) -> None:
        self.root = Path(root)
        self.max_bytes = int(max_bytes)
        self.max_builds = max(1, int(max_builds))
        self._building: dict[str, asyncio.Future[bytes]] = {}
        self.builds = 0  # builds started since creation (for tests and the abuse bench)

    @staticmethod
    def key(config: Any, steps: int, plan_ms: Sequence[float] | None = None) -> str:
        """A file-safe key of one recording: the episode's config, its step count, the planning times it shows (two
        runs of one seeded config differ only in those) and the rerun version."""
        times = None if plan_ms is None else [float(t) for t in plan_ms]
        raw = json.dumps([asdict(config), steps, times, rerun_version()], sort_keys=True, default=str)
        return hashlib.sha256(raw.encode()).hexdigest()[:32]

    def path(self, key: str) -> Path:
        return self.root / f"{key}{self.SUFFIX}"

    async def cached(self, key: str) -> bytes | None:
        """The recording if it is on disk (marked as just used), else None."""
        from starlette.concurrency import run_in_threadpool

        return await run_in_threadpool(self._read, self.path(key))

    async def get(self, key: str, build: Callable[[], bytes]) -> bytes:
        """The recording of `key`: from disk, from a build already running, or from a new build of `build()`."""
        from starlette.concurrency import run_in_threadpool

        data = await self.cached(key)
        if data is not None:
            return data
        running = self._building.get(key)
        if running is not None:
            return await asyncio.shield(running)
        if len(self._building) >= self.max_builds:
            raise BuildsBusy(f"{len(self._building)} recordings are being built; at most {self.max_builds} at once")
        fut: asyncio.Future[bytes] = asyncio.get_running_loop().create_future()
        self._building[key] = fut
        self.builds += 1
        try:
            data = await run_in_threadpool(self._build_and_store, key, build)
            fut.set_result(data)
        except BaseException as exc:
            fut.set_exception(exc)
            fut.exception()  # retrieved: no "never retrieved" warning when nobody else waited
            raise
        finally:
            del self._building[key]
        return data

    def _build_and_store(self, key: str, build: Callable[[], bytes]) -> bytes:
        data = build()
        if len(data) <= self.max_bytes:
            tmp = self.root / f".{key}.{uuid.uuid4().hex}.tmp"
            try:
                self.root.mkdir(parents=True, exist_ok=True)
                tmp.write_bytes(data)
                tmp.replace(self.path(key))  # atomic: a reader sees the whole file or none
            except OSError as exc:  # a full or read-only disk: no partial file stays behind (issue 19, D4)
                tmp.unlink(missing_ok=True)
                raise CacheWriteError(self.root, exc) from None
            self._evict()
        return data

    @staticmethod
    def _read(path: Path) -> bytes | None:
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            return None
        with contextlib.suppress(OSError):
            os.utime(path)  # least recently used eviction reads the modification time
        return data

    def _evict(self) -> None:
        """Delete the least recently used files until the cache fits in max_bytes."""
        files = []
        for p in self.root.glob(f"*{self.SUFFIX}"):
            with contextlib.suppress(FileNotFoundError):
                st = p.stat()
                files.append((st.st_mtime, st.st_size, p))
        total = sum(size for _, size, _ in files)
        for _, size, p in sorted(files):
            if total <= self.max_bytes:
                break
            with contextlib.suppress(FileNotFoundError):
                p.unlink()
            total -= size

    def total_bytes(self) -> int:
        """Bytes of the recordings on disk now."""
        return sum(p.stat().st_size for p in self.root.glob(f"*{self.SUFFIX}")) if self.root.is_dir() else 0


def _describe(config: Any) -> str:
    return (
        f"planner {config.planner}, λ={config.lam}, ρ={config.rho}, seed {config.seed}, {config.iterations} iterations"
    )


# ---- rerun's web viewer, served from the installed wheel -----------------------------------------------------------

WEB_VIEWER_FILES = ("index.html", "re_viewer.js", "re_viewer_bg.wasm", "favicon.ico", "sw.js")
_web_lock = threading.Lock()


def web_viewer_dir(cache_root: str | os.PathLike | None = None) -> Path:
    """A directory holding the web viewer's files of the installed rerun wheel (extracted once, then cached).

    The wheel embeds the viewer in its extension module; `rr.serve_web_viewer` is the only way to get the files out,
    so a short-lived child process serves them on a free loopback port and we copy them.
    """
    import rerun as rr

    version = getattr(rr, "__version__", "unknown")
    root = Path(cache_root or os.environ.get("LANECHANGE_CACHE", Path.home() / ".cache" / "lanechange"))
    target = root / f"rerun-web-{version}"
    with _web_lock:
        if all((target / f).is_file() for f in WEB_VIEWER_FILES):
            return target
        tmp = Path(tempfile.mkdtemp(prefix="rerun-web-", dir=_mkdir(root)))
        try:
            subprocess.run(
                [sys.executable, "-c", _EXTRACT_SCRIPT, str(tmp), ",".join(WEB_VIEWER_FILES)],
                check=True,
                timeout=120,
                capture_output=True,
            )
            _patch_index(tmp / "index.html")
            if target.exists():
                shutil.rmtree(target)
            tmp.rename(target)
        finally:
            if tmp.exists():
                shutil.rmtree(tmp, ignore_errors=True)
    return target


def _mkdir(p: Path) -> Path:
    p.mkdir(parents=True, exist_ok=True)
    return p


def _patch_index(index: Path) -> None:
    """Drop the Google Fonts links (no internet; the viewer falls back to its own font)."""
    html = index.read_text(encoding="utf-8")
    out = []
    skip = False
    for line in html.splitlines(keepends=True):
        if "fonts.googleapis.com" in line or "fonts.gstatic.com" in line:
            if line.strip().startswith("<link") and not line.rstrip().endswith("/>"):
                skip = True
            continue
        if skip:
            if line.rstrip().endswith("/>"):
                skip = False
            continue
        out.append(line)
    index.write_text("".join(out), encoding="utf-8")


_EXTRACT_SCRIPT = r"""
import socket, sys, time, urllib.request
from pathlib import Path
import rerun as rr
out, names = Path(sys.argv[1]), sys.argv[2].split(",")
s = socket.socket(); s.bind(("127.0.0.1", 0)); port = s.getsockname()[1]; s.close()
rr.serve_web_viewer(web_port=port, open_browser=False)
deadline = time.time() + 30
for name in names:
    while True:
        try:
            data = urllib.request.urlopen(f"http://127.0.0.1:{port}/{name}", timeout=30).read()
            break
        except Exception:
            if time.time() > deadline:
                raise
            time.sleep(0.1)
    (out / name).write_bytes(data)
"""
