"""A viser live view of one episode, like the paper's Figure 1, shared by every browser that opens it.

The view draws a :class:`~server.views.scene.Scene`: the road with its four lanes and markings, the cars as boxes
(green ego; the others blue timid to red aggressive by their true parameters), the current decision's search tree
and rollouts as one line-segment node in the frame moving at the ego's speed (white: the ego; coloured: the others
by the parameters sampled in the tree), value circles at the ego's action nodes (red to green), and a column of
belief particles above each car (height and colour: sampled aggressiveness) with its true value as a white dot.

Threads: GUI callbacks run on viser's thread pool and only put commands on a queue; one worker thread owns the
episode, plans, builds scenes and updates the scene handles.  All connected clients share the scene and the GUI, so
they watch the same episode.

Length (about 650 lines, over the project's 500): one class, whose GUI callbacks, worker thread and scene handles
share the view's state under one queue discipline; split, each part would reach into the others' attributes.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from lanechange.core.bounds import EPISODE_BOUNDS
from lanechange.core.episode import Episode, EpisodeConfig
from lanechange.core.settings import ModelSettings
from lanechange.server.ports import port_free
from lanechange.server.security import AttemptThrottle, key_ok
from lanechange.server.views.scene import (
    CAR_WIDTH,
    LANE_WIDTH,
    PARTICLE_BASE_Z,
    PARTICLE_HEIGHT,
    SEG_ROLLOUT_EGO,
    SEG_ROLLOUT_OTHER,
    Scene,
    build_scene,
    lane_to_m,
    road_geometry,
    step_with_scene,
)

log = logging.getLogger("lanechange.viser")

CAR_HEIGHT = 1.5
TREE_Z = 0.08
VALUE_Z = 0.25
LAYERS = ("cars", "labels", "tree", "rollouts", "values", "particles")
FOV_DEG = 55.0
TOP_DOWN_MARGIN = 1.15  # the top-down camera sees the 100 m section and this much more
CHASE_BACK, CHASE_UP, CHASE_AHEAD = 28.0, 12.0, 30.0  # metres: behind and above the ego, the point looked at ahead
FIT_MARGIN = 1.2  # fit-all frames every car and the tree with this much room
FOLLOW_POLL_S = 0.3  # while following an inspector episode, look for its new steps this often
FOLLOW_ID_CHARS = 64  # an episode id is 16 hex characters; a longer value from a client is cut, never looked up whole


class PortInUseError(RuntimeError):
    """The requested viser port is taken (viser would silently move to the next one)."""


def check_port_free(host: str, port: int) -> None:
    """Raise PortInUseError when (host, port) cannot be bound (checked as viser binds it: server.ports)."""
    if not port_free(host, port):
        raise PortInUseError(
            f"viser port {port} on {host} is already in use; pick another with --viser-port "
            "(or 0 to run without the viser view)"
        )


def _default_planner() -> str:
    from lanechange.core.planners import PLANNER_NAMES

    return "pomcpow" if "pomcpow" in PLANNER_NAMES else PLANNER_NAMES[0]


@dataclass
class _Cmd:
    kind: str  # new | step | play | pause | toggle_play | layers | sync | stop
    arg: Any = None
    done: threading.Event | None = None


class ViserView:
    """One viser server showing one episode; control it from the GUI or with :meth:`submit`."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 8080,
        config: EpisodeConfig | None = None,
        *,
        max_segments: int = 20_000,
        start_episode: bool = True,
        registry: Any = None,
        api_key: str | None = None,
        max_iterations: int = 5000,
    ) -> None:
        """`api_key` set: the panel is read-only until a client enters the key; `max_iterations`: the server's cap
        (ServerSettings.max_iterations), which GUI values are clamped to like the API's."""
        self.host = host
        self.port = int(port)
        self.api_key = api_key or None
        self.max_iterations = int(max_iterations)
        self._unlocked: dict[int, dict[str, Any]] = {}  # client id -> that client's controls
        self._key_note: dict[int, Any] = {}  # client id -> its key panel's note (KEY_NOTES)
        self._unlock_throttle = AttemptThrottle()
        self._gui: dict[str, Any] | None = None  # the shared controls (no API key)
        self._status: Any = None
        self.config = config or EpisodeConfig(planner=_default_planner(), iterations=min(300, self.max_iterations))
        self.config = replace(
            self.config,
            iterations=min(self.config.iterations, self.max_iterations),
            collect_tree=True,
            collect_rollouts=True,
        )
        self.max_segments = max_segments
        self._start_episode = start_episode
        self.server: Any = None
        self.episode: Episode | None = None
        self.scene: Scene | None = None
        self.error: str = ""
        self.frames = 0
        self._queue: queue.Queue[_Cmd] = queue.Queue()
        self._worker: threading.Thread | None = None
        self._playing = False
        self._interval = 0.5
        self._layers = dict.fromkeys(LAYERS, True)
        self._h: dict[str, Any] = {}
        self._cars: list[Any] = []
        self._labels: list[Any] = []
        self.registry = registry  # server.registry.EpisodeRegistry: episodes the inspector created, to follow
        self.following: str | None = None  # the id of the live episode shown, None: the view's own episode
        self._followed_step = -1

    # ---- lifecycle -----------------------------------------------------------------------------------------------
    def start(self) -> ViserView:
        """Check the port, start the viser server and the worker (which creates the first episode)."""
        import viser

        from lanechange.server.views import viser_frames

        check_port_free(self.host, self.port)
        viser_frames.install()  # malformed client frames: one log line, not a traceback (issue 19, D11)
        self.server = viser.ViserServer(host=self.host, port=self.port, label="lanechange", verbose=False)
        if self.server.get_port() != self.port:  # lost a race for the port
            got = self.server.get_port()
            self.server.stop()
            raise PortInUseError(f"viser port {self.port} on {self.host} is already in use (viser took {got})")
        self._build_static()
        self._build_gui()
        self._worker = threading.Thread(target=self._run, name="viser-view-worker", daemon=True)
        self._worker.start()
        if self._start_episode:
            self.submit("new", self.config)
        return self

    def stop(self) -> None:
        """Stop the worker and the viser server (frees the port)."""
        if self._worker is not None and self._worker.is_alive():
            self._queue.put(_Cmd("stop"))
            self._worker.join(timeout=10)
        if self.server is not None:
            self.server.stop()
            self.server = None

    @property
    def url(self) -> str:
        host = "127.0.0.1" if self.host in ("0.0.0.0", "") else self.host
        return f"http://{host}:{self.port}/"

    def submit(self, kind: str, arg: Any = None, *, wait: bool = False, timeout: float = 120.0) -> None:
        """Queue a command for the worker (new, step, play, pause, toggle_play, layers); `wait` blocks until done."""
        done = threading.Event() if wait else None
        self._queue.put(_Cmd(kind, arg, done))
        if done is not None and not done.wait(timeout):
            raise TimeoutError(f"viser view command {kind!r} did not finish in {timeout} s")

    def wait_idle(self, timeout: float = 120.0) -> None:
        """Block until every command queued so far has been processed."""
        self.submit("sync", wait=True, timeout=timeout)

    # ---- worker --------------------------------------------------------------------------------------------------
    def _run(self) -> None:
        next_play = time.monotonic()
        while True:
            timeout = max(0.0, next_play - time.monotonic()) if self._playing else None
            if self.following is not None:
                timeout = FOLLOW_POLL_S
            try:
                cmd = self._queue.get(timeout=timeout)
            except queue.Empty:
                cmd = None
            if cmd is None and self.following is not None:
                cmd = _Cmd("refresh")
            if cmd is not None and cmd.kind == "stop":
                if cmd.done is not None:
                    cmd.done.set()
                return
            try:
                if cmd is None:  # play tick
                    next_play = time.monotonic() + self._interval
                    self._step()
                else:
                    self._handle(cmd)
                    if cmd.kind in ("play", "toggle_play"):
                        next_play = time.monotonic()
            except Exception as exc:  # keep the view alive; show the error in the panel
                log.exception("viser view command failed")
                self.error = f"{type(exc).__name__}: {exc}"
                self._playing = False
                self._update_status()
            finally:
                if cmd is not None and cmd.done is not None:
                    cmd.done.set()

    def _handle(self, cmd: _Cmd) -> None:
        if cmd.kind == "new":
            self.following = None
            self._new_episode(cmd.arg or self.config)
        elif cmd.kind == "follow":
            self._follow(str(cmd.arg or "").strip())
        elif cmd.kind == "refresh":
            self._refresh_followed()
        elif cmd.kind == "camera":
            self._camera(str(cmd.arg))
        elif cmd.kind == "step" and self.following is not None:
            self.error = "following an inspector episode: step it in the inspector (or start a new episode here)"
        elif cmd.kind == "step":
            self._step()
        elif cmd.kind == "play":
            self._playing = True
        elif cmd.kind == "pause":
            self._playing = False
        elif cmd.kind == "toggle_play":
            self._playing = not self._playing
        elif cmd.kind == "speed":
            self._interval = 1.0 / _clamp(cmd.arg, *self.SPEED_RANGE, self.DEFAULT_SPEED)
        elif cmd.kind == "layers":
            if cmd.arg:
                self._layers.update(cmd.arg)
            self._apply_layers()
        elif cmd.kind == "sync":
            pass
        else:
            raise ValueError(f"unknown viser view command {cmd.kind!r}")
        self._update_status()

    def _new_episode(self, config: EpisodeConfig) -> None:
        self.error = ""
        self._playing = False
        self.config = replace(config, collect_tree=True, collect_rollouts=True)
        self.episode = Episode(self.config)
        self.scene = build_scene(
            self.episode.state, None, self.episode.belief, self.episode.world.settings, max_segments=self.max_segments
        )
        self._render(self.scene)

    def _step(self) -> None:
        ep = self.episode
        if ep is None:
            self._new_episode(self.config)
            ep = self.episode
        if ep.done:
            self._playing = False
            return
        _, scene = step_with_scene(ep, max_segments=self.max_segments)
        # The scene of the step just taken: the state the planner saw, with its tree starting at the cars.
        self.scene = scene
        self._render(scene)
        if ep.done:
            self._playing = False

    # ---- following an inspector episode -----------------------------------------------------------------------------
    def _follow(self, episode_id: str) -> None:
        """Show a live episode of the service (by id, as in the inspector's address) and its new steps as they come."""
        if self.registry is None:
            raise ValueError("this view has no access to the service's episodes")
        live = self.registry.get(episode_id)  # 404-style ApiError when unknown
        if live.history is None:
            raise ValueError(f"episode {episode_id} keeps no history to follow")
        self.error = ""
        self._playing = False
        self.following = episode_id
        self._followed_step = -1
        self._show_config(live.episode.config)
        self._refresh_followed()

    def _show_config(self, config: Any) -> None:
        """Show the followed episode's planner, λ, ρ, seed and iterations in every Episode panel, so the fields say
        what is on screen (issue 21 item 7: they showed seed 0 while following seed 7)."""
        fields = {
            "planner": config.planner,
            "lam": float(config.lam),
            "rho": float(config.rho),
            "seed": int(config.seed),
            "iterations": int(config.iterations),
        }
        panels = [p for p in (self._gui, *self._unlocked.values()) if p]
        for g in panels:
            for name, value in fields.items():
                g[name].value = value

    def _refresh_followed(self) -> None:
        """Draw the followed episode's latest step when it has a new one (its scene comes from server.history)."""
        if self.following is None:
            return
        try:
            live = self.registry.get(self.following)
        except Exception:
            self.error = f"episode {self.following} is gone (deleted or evicted)"
            self.following = None
            return
        k = len(live.history) - 1
        if k == self._followed_step:
            return
        scene = live.history.scene(k, live.episode.world.settings)
        self.episode = live.episode
        self.scene = scene
        self._followed_step = k
        self._render(scene)

    # ---- cameras -------------------------------------------------------------------------------------------------
    def _camera_pose(self, kind: str) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
        """(position, look_at, up) of a camera: top-down over the section, chasing the ego, or fitting everything."""
        settings = ModelSettings()
        mid_y = (settings.n_lanes - 1) * LANE_WIDTH / 2
        half_fov = np.tan(np.radians(FOV_DEG) / 2)
        if kind == "top":
            height = TOP_DOWN_MARGIN * settings.scene_length / 2 / half_fov
            return (settings.ego_x, mid_y, height), (settings.ego_x, mid_y, 0.0), (0.0, 1.0, 0.0)
        sc = self.scene
        ego = (settings.ego_x, 0.0) if sc is None or not sc.n_cars else tuple(float(v) for v in sc.car_center[0])
        if kind == "chase":
            return (ego[0] - CHASE_BACK, ego[1], CHASE_UP), (ego[0] + CHASE_AHEAD, ego[1], 0.0), (0.0, 0.0, 1.0)
        if kind == "fit":
            pts = [np.asarray([[settings.ego_x, mid_y]])]
            if sc is not None:
                pts += [sc.car_center, sc.seg_points.reshape(-1, 2)]
            xy = np.concatenate([p for p in pts if len(p)])
            lo, hi = xy.min(axis=0), xy.max(axis=0)
            c = (lo + hi) / 2
            half = max(float(hi[0] - lo[0]), float(hi[1] - lo[1])) / 2
            height = FIT_MARGIN * max(half, LANE_WIDTH) / half_fov
            return (float(c[0]), float(c[1]), height), (float(c[0]), float(c[1]), 0.0), (0.0, 1.0, 0.0)
        raise ValueError(f"unknown camera {kind!r}; choose top, chase or fit")

    def _camera(self, kind: str) -> None:
        """Move every connected client's camera (and new clients' initial one) to a preset."""
        position, look_at, up = self._camera_pose(kind)
        cam = self.server.initial_camera
        cam.position, cam.look_at, cam.up = position, look_at, up
        for client in self.server.get_clients().values():
            with client.atomic():
                client.camera.up_direction = up
                client.camera.position = position
                client.camera.look_at = look_at
        self.camera = kind

    # ---- drawing -------------------------------------------------------------------------------------------------
    def _build_static(self) -> None:
        srv = self.server
        srv.scene.set_up_direction("+z")
        srv.scene.world_axes.visible = False
        srv.initial_camera.fov = np.radians(FOV_DEG)
        # Start top-down over the whole 100 m section, every car in view.
        position, look_at, up = self._camera_pose("top")
        srv.initial_camera.position, srv.initial_camera.look_at, srv.initial_camera.up = position, look_at, up
        self.camera = "top"
        settings = ModelSettings()
        (x0, x1), road_edges, dashes = road_geometry(settings, 0.0)
        target_y = float(lane_to_m(settings.target_lane))
        road_w = 4 * LANE_WIDTH
        sc = srv.scene
        self._h["road"] = sc.add_box(
            "/road/surface",
            color=(58, 60, 66),
            dimensions=(x1 - x0, road_w, 0.05),
            position=((x0 + x1) / 2, road_w / 2 - LANE_WIDTH / 2, -0.05),
            cast_shadow=False,
        )
        self._h["target"] = sc.add_box(
            "/road/target_lane",
            color=(70, 130, 70),
            dimensions=(x1 - x0, LANE_WIDTH, 0.02),
            position=((x0 + x1) / 2, target_y, -0.01),
            opacity=0.35,
            cast_shadow=False,
        )
        edges = np.concatenate([road_edges, np.zeros((2, 2, 1))], axis=-1).astype(np.float32)
        self._h["edges"] = sc.add_line_segments("/road/edges", edges, colors=(235, 235, 235), thickness=0.2)
        self._h["dashes"] = sc.add_line_segments(
            "/road/dashes", self._seg3(dashes, 0.01), colors=(235, 235, 235), thickness=0.15
        )
        # The tree and its rollouts as ONE line-segment node, values and particles as point clouds; all updated in
        # place (assigning to the handles) rather than removed and re-added.
        self._h["tree"] = sc.add_line_segments(
            "/tree", self._seg3(np.zeros((1, 2, 2)), TREE_Z), colors=(255, 255, 255), thickness=0.07, visible=False
        )

        def cloud(name: str, color: tuple[int, int, int], size: float, shape: str):
            """An empty float32 point cloud (float16 would round positions), hidden until drawn."""
            return sc.add_point_cloud(
                name,
                np.zeros((1, 3), np.float32),
                colors=color,
                point_size=size,
                point_shape=shape,
                precision="float32",
                visible=False,
            )

        self._h["values"] = cloud("/values", (0, 0, 0), 0.9, "circle")
        self._h["particles"] = cloud("/particles", (0, 0, 0), 0.45, "circle")
        self._h["truth"] = cloud("/particles/true", (255, 255, 255), 0.6, "diamond")
        self._h["poles"] = sc.add_line_segments(
            "/particles/poles",
            self._seg3(np.zeros((1, 2, 2)), 0.0),
            colors=(120, 120, 120),
            thickness=0.05,
            visible=False,
        )
        cap = 11
        for k in range(cap):
            self._cars.append(
                sc.add_box(
                    f"/cars/{k}",
                    color=(128, 128, 128),
                    dimensions=(4.0, CAR_WIDTH, CAR_HEIGHT),
                    position=(0.0, 0.0, CAR_HEIGHT / 2),
                    visible=False,
                )
            )
            self._labels.append(
                sc.add_label(f"/cars/{k}/label", text="", position=(0.0, 0.0, CAR_HEIGHT + 0.6), visible=False)
            )

    @staticmethod
    def _seg3(seg2: np.ndarray, z: float) -> np.ndarray:
        seg2 = np.asarray(seg2, dtype=np.float32).reshape(-1, 2, 2)
        if not len(seg2):
            seg2 = np.zeros((1, 2, 2), np.float32)
        return np.concatenate([seg2, np.full(seg2.shape[:2] + (1,), z, np.float32)], axis=-1)

    def _render(self, scene: Scene) -> None:
        srv = self.server
        if srv is None:
            return
        L = self._layers
        with srv.atomic():
            h = self._h
            h["dashes"].points = self._seg3(scene.lane_dashes, 0.01)
            # Cars: a pool of boxes, one per state slot.
            for k, box in enumerate(self._cars):
                sel = np.nonzero(scene.car_slot == k)[0]
                if len(sel):
                    i = int(sel[0])
                    x, y = scene.car_center[i]
                    box.position = (float(x), float(y), CAR_HEIGHT / 2)
                    box.color = tuple(int(c) for c in scene.car_color[i])
                    box.dimensions = (float(scene.car_size[i, 0]), float(scene.car_size[i, 1]), CAR_HEIGHT)
                    box.visible = L["cars"]
                    lab = self._labels[k]
                    agg = scene.car_agg[i]
                    extra = "" if not np.isfinite(agg) else f" agg {agg:.2f}"
                    lab.text = f"{scene.car_label[i]} {scene.car_speed[i]:.1f} m/s{extra}"
                    lab.visible = L["cars"] and L["labels"]
                else:
                    box.visible = False
                    self._labels[k].visible = False
            # Tree and rollouts: one node.
            sel = np.ones(len(scene.seg_kind), dtype=bool)
            if not L["rollouts"]:
                sel &= ~np.isin(scene.seg_kind, (SEG_ROLLOUT_EGO, SEG_ROLLOUT_OTHER))
            pts = scene.seg_points[sel]
            if len(pts):
                h["tree"].points = self._seg3(pts, TREE_Z)
                h["tree"].colors = np.repeat(scene.seg_color[sel][:, None, :], 2, axis=1)
                h["tree"].visible = L["tree"]
            else:
                h["tree"].visible = False
            self._set_cloud(
                h["values"],
                np.column_stack([scene.value_points, np.full(len(scene.value_points), VALUE_Z)]),
                scene.value_color,
                L["values"],
            )
            self._set_cloud(h["particles"], scene.part_points3, scene.part_color, L["particles"])
            self._set_cloud(h["truth"], scene.true_points3, scene.true_color, L["particles"])
            if len(scene.true_points3):
                base = scene.true_points3[:, :2]
                poles = np.stack(
                    [
                        np.column_stack([base, np.full(len(base), PARTICLE_BASE_Z)]),
                        np.column_stack([base, np.full(len(base), PARTICLE_BASE_Z + PARTICLE_HEIGHT)]),
                    ],
                    axis=1,
                ).astype(np.float32)
                h["poles"].points = poles
                h["poles"].visible = L["particles"]
            else:
                h["poles"].visible = False
        self.frames += 1
        self._update_status()

    @staticmethod
    def _set_cloud(handle: Any, pts: np.ndarray, colors: np.ndarray, visible: bool) -> None:
        if len(pts):
            handle.points = np.asarray(pts, dtype=np.float32)
            handle.colors = np.asarray(colors, dtype=np.uint8)
            handle.visible = visible
        else:
            handle.visible = False

    def _apply_layers(self) -> None:
        if self.scene is not None:
            self._render(self.scene)

    # ---- GUI -----------------------------------------------------------------------------------------------------
    def _build_gui(self) -> None:
        """The status panel for everyone; the controls for everyone when no API key is set, else per client once
        that client has entered the key (read-only otherwise: viser cannot see a client's headers)."""
        gui = self.server.gui
        self._interval = 1.0 / self.DEFAULT_SPEED
        if self.api_key:
            self.server.on_client_connect(self._offer_unlock)
            self._status = gui.add_markdown("starting…")
        else:
            self._gui = self._build_controls(gui)
            self._status = gui.add_markdown("starting…")

    def _offer_unlock(self, client: Any) -> None:
        """Per-client: a key field and what came of the last attempt; the right key builds that client's own
        controls. viser's text field cannot mask what is typed, so the field is cleared after every attempt."""
        with client.gui.add_folder("Control (API key)"):
            self._key_note[client.client_id] = client.gui.add_markdown(KEY_NOTES["locked"])
            key = client.gui.add_text("API key", initial_value="")
            unlock = client.gui.add_button("Unlock controls")

        def attempt(_e: Any) -> None:
            given = str(key.value)
            key.value = ""
            self.unlock(client, given)

        unlock.on_click(attempt)

    def unlock(self, client: Any, given: str) -> bool:
        """Give `client` the controls when `given` is the server's API key (constant-time check); wrong keys are
        throttled per client and in total (server.security.AttemptThrottle), refused attempts are not checked.
        The client's note says which (issue 29 item 5: a wrong key is called wrong, a right one no longer reads
        "read-only")."""
        if client.client_id in self._unlocked:
            return True
        outcome = "throttled"
        if self._unlock_throttle.allowed(client.client_id):
            outcome = "unlocked" if key_ok(self.api_key, given) else "wrong"
            if outcome == "wrong":
                self._unlock_throttle.failed(client.client_id)
        note = self._key_note.get(client.client_id)
        if note is not None:
            note.content = KEY_NOTES[outcome]
        if outcome != "unlocked":
            return False
        self._unlocked[client.client_id] = self._build_controls(client.gui)
        return True

    DEFAULT_SPEED = 2.0  # steps per second
    SPEED_RANGE = (0.2, 10.0)

    def _build_controls(self, gui: Any) -> dict[str, Any]:
        """Episode, playback and layer controls on `gui` (the shared panel or one client's); callbacks only queue
        commands, with every value clamped to the server's limits first (a raw client can send anything)."""
        from lanechange.core.planners import PLANNER_NAMES

        c = self.config
        lam, seed = EPISODE_BOUNDS["lam"], EPISODE_BOUNDS["seed"]
        g: dict[str, Any] = {}
        with gui.add_folder("Episode"):
            g["planner"] = gui.add_dropdown("planner", tuple(PLANNER_NAMES), initial_value=c.planner)
            g["lam"] = gui.add_number("λ", initial_value=float(c.lam), min=lam.lo, max=lam.hi, step=0.5)
            g["rho"] = gui.add_slider("ρ", min=0.0, max=1.0, step=0.05, initial_value=float(c.rho))
            g["seed"] = gui.add_number("seed", initial_value=int(c.seed), min=0, max=seed.hi, step=1)
            g["iterations"] = gui.add_number(
                "iterations", initial_value=int(c.iterations), min=1, max=self.max_iterations, step=50
            )
            g["new"] = gui.add_button("New episode")
        with gui.add_folder("Playback"):
            g["step"] = gui.add_button("Step")
            g["play"] = gui.add_button("Play / pause")
            g["speed"] = gui.add_slider(
                "steps per second",
                min=self.SPEED_RANGE[0],
                max=self.SPEED_RANGE[1],
                step=0.2,
                initial_value=self.DEFAULT_SPEED,
            )
        with gui.add_folder("Layers"):
            for name in LAYERS:
                g[f"layer_{name}"] = gui.add_checkbox(name, initial_value=True)
        with gui.add_folder("Camera"):
            g["cam_top"] = gui.add_button("top-down")
            g["cam_chase"] = gui.add_button("chase")
            g["cam_fit"] = gui.add_button("fit all")
        with gui.add_folder("Follow an inspector episode"):
            g["follow_id"] = gui.add_text("episode id", initial_value="")
            g["follow"] = gui.add_button("Follow")

        g["new"].on_click(lambda _e: self.submit("new", self.config_from(g)))
        g["step"].on_click(lambda _e: self.submit("step"))
        g["play"].on_click(lambda _e: self.submit("toggle_play"))
        g["speed"].on_update(lambda _e: self.submit("speed", g["speed"].value))
        g["cam_top"].on_click(lambda _e: self.submit("camera", "top"))
        g["cam_chase"].on_click(lambda _e: self.submit("camera", "chase"))
        g["cam_fit"].on_click(lambda _e: self.submit("camera", "fit"))
        g["follow"].on_click(lambda _e: self.submit("follow", str(g["follow_id"].value)[:FOLLOW_ID_CHARS]))
        for name in LAYERS:
            handle = g[f"layer_{name}"]
            handle.on_update(lambda _e, n=name, hd=handle: self.submit("layers", {n: hd.value is True}))
        return g

    def config_from(self, g: dict[str, Any]) -> EpisodeConfig:
        """The episode config a panel asks for, every value clamped into the server's limits (core.bounds and
        max_iterations): viser does not enforce a number input's min / max on values a client sends."""
        from lanechange.core.planners import PLANNER_NAMES

        planner = g["planner"].value
        b = EPISODE_BOUNDS
        return replace(
            self.config,
            planner=planner if planner in PLANNER_NAMES else self.config.planner,
            lam=_clamp(g["lam"].value, b["lam"].lo, b["lam"].hi, self.config.lam),
            rho=_clamp(g["rho"].value, b["rho"].lo, b["rho"].hi, self.config.rho),
            seed=int(_clamp(g["seed"].value, b["seed"].lo, b["seed"].hi, self.config.seed)),
            iterations=int(_clamp(g["iterations"].value, 1, self.max_iterations, self.config.iterations)),
        )

    def _update_status(self) -> None:
        status = getattr(self, "_status", None)
        if status is None:
            return
        ep, sc = self.episode, self.scene
        lines = []
        if ep is not None:
            c = ep.config
            lines.append(f"**{c.planner}** λ={c.lam:g} ρ={c.rho:g} seed {c.seed}, {c.iterations} iterations")
            lines.append(
                f"step {ep.steps}, distance {ep.state.distance:.0f} m, ego lane {ep.state.y[0]:.2f}, "
                f"{ep.state.v[0]:.1f} m/s" + (f", **done: {ep.terminal}**" if ep.done else "")
            )
        if sc is not None and sc.action >= 0:
            lines.append(
                f"step {sc.step}: `{sc.action_name}`, plan {sc.plan_ms:.0f} ms, {sc.n_nodes} nodes, "
                f"{len(sc.seg_points)} segments" + (", **unsafe**" if sc.unsafe else "")
            )
        if self.following is not None:
            lines.append(f"following inspector episode `{self.following}` (step it in the inspector)")
        lines.append("playing" if self._playing else "paused")
        if self.error:
            lines.append(f"error: {self.error}")
        status.content = "  \n".join(lines)


KEY_NOTES = {  # a keyed view's per-client note, by the outcome of its last key attempt
    "locked": "read-only: enter the API key to control the view",
    "wrong": "**this key is wrong**: the view stays read-only",
    "throttled": "**too many wrong keys**: wait a minute, then try again",
    "unlocked": "key accepted: the controls are yours (below)",
}


def _clamp(value: Any, lo: float, hi: float, default: float) -> float:
    """`value` as a float in [lo, hi]; `default` when it is not a finite number (NaN, a string, None)."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return float(default)
    return float(min(max(value, lo), hi))
