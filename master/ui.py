"""The live operator UI in the browser (viser): map, robot, scan, forces, plots, controls.

:class:`OperatorUI` owns a ``viser.ViserServer``. The master's threads hand it the latest
values (``update_state``, ``update_scan``, ``update_status``, ``force``): those calls only
store a reference, so the 1 kHz loop never waits on the browser. A UI thread of its own
redraws at ≈30 Hz, one ``server.atomic()`` group per frame; the map is sent once.

Scene: world frame, metres, everything in the z = 0 plane seen from above (screen up is
world +Y, screen right world +X). Control: one browser at a time holds control (the first to
connect while control is free, or whoever presses *Take control* while it is free); the
others get a read-only page naming the holder. When the controlling browser goes away,
control is released, ``deadman`` is False at once and ``on_control_lost`` callbacks fire.
Operator settings (``deadman``, ``estop_latched``, ``force_scale``, ``max_speed``) are plain
thread-safe properties the master polls.
"""

from __future__ import annotations

import collections
import ipaddress
import logging
import math
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np
import viser

from common.messages import Scan, State
from common.rate import RateLoop
from master.mapping import MappingParams
from slave.mapfile import MapData
from slave.robot import RobotParams

_log = logging.getLogger(__name__)

Vec2 = tuple[float, float]
Callback = Callable[[], None]
ControllerCallback = Callable[[Any], None]
"""Called with the controlling ``viser.ClientHandle``, or None when control is free."""

_WALL = (60, 60, 60)
_POINT = (90, 90, 90)
_BOX = (150, 110, 70)
_GOAL = (30, 160, 60)
_ROBOT = (20, 20, 20)
_TRAIL = (120, 160, 220)
_SCAN = (230, 60, 60)
_PARTICLE = (200, 0, 200)
_REF = (30, 90, 230)
_TARGET = (240, 140, 0)
_VIRTUAL = (120, 120, 120)
_VIRTUAL_LOCKED = (200, 0, 0)
_FORCE = (220, 30, 30)

_FOV = math.radians(50.0)
"""Vertical field of view of the initial camera [rad]."""
_ASPECT = 1.6
"""Browser canvas aspect (width / height) the initial view is framed for [-]."""
_FREE_WIDTH = 0.72
"""Fraction of the canvas width left of viser's control panel, where the scene is framed."""
_HISTORY_HZ = 10.0
"""Plot samples per second [Hz] (|F| is the peak over each sample interval)."""
_PLOT_HZ = 5.0
"""Refresh rate of each plot [Hz]."""


@dataclass(frozen=True, slots=True)
class DevicePanel:
    """Region of the map view kept free for a drawing of the haptic device (world frame)."""

    centre: Vec2
    """Centre of the region [m]."""
    width: float
    """Width along world X [m]."""
    height: float
    """Height along world Y [m]."""


@dataclass(frozen=True, slots=True)
class View:
    """Where things go in the top view, from the map bounds (see :func:`layout`)."""

    panel: DevicePanel
    """Region for the device drawing, left of the map, bottom-aligned."""
    camera: tuple[float, float, float]
    """Initial camera position [m] (above the plane, looking down)."""
    look_at: tuple[float, float, float]
    """Point the camera looks at [m] (on the plane)."""
    extent: tuple[float, float, float, float]
    """Framed region (xmin, ymin, xmax, ymax) [m]: map and device panel."""


def layout(bounds: tuple[float, float, float, float]) -> View:
    """Place the device panel and the initial top-view camera for map ``bounds`` [m]."""
    xmin, ymin, xmax, ymax = bounds
    w, h = max(xmax - xmin, 2.0), max(ymax - ymin, 2.0)
    ph = 0.3 * max(h, 0.5 * w)
    pw = ph * 4.0 / 3.0
    gap = 0.05 * max(w, h)
    panel = DevicePanel((xmin - gap - 0.5 * pw, ymin + 0.5 * ph), pw, ph)
    left = xmin - gap - pw
    rw, rh = (xmax - left) * 1.05, h * 1.1
    tan = math.tan(0.5 * _FOV)
    height = max(0.5 * rh, 0.5 * rw / (_ASPECT * _FREE_WIDTH)) / tan
    visible_w = 2.0 * height * tan * _ASPECT
    cx = left - 0.025 * (xmax - left) + 0.5 * visible_w
    cy = 0.5 * (ymin + ymax)
    return View(panel, (cx, cy, height), (cx, cy, 0.0), (left, ymin, xmax, ymax))


def _fmt(value: object, unit: str = "", scale: float = 1.0, digits: int = 3) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int | float):
        v = float(value) * scale
        if not math.isfinite(v):
            return str(v)
        text = f"{v:.0f}" if isinstance(value, int) else f"{v:.{digits}g}"
        return f"{text} {unit}".strip()
    return str(value)


_STATUS_KEYS: tuple[tuple[str, str, str, float], ...] = (
    ("mode", "mode", "", 1.0),
    ("rtt_p50", "RTT p50", "ms", 1e3),
    ("rtt_p99", "RTT p99", "ms", 1e3),
    ("slave_hz", "slave loop", "Hz", 1.0),
    ("overruns", "overruns", "", 1.0),
    ("contacts", "contacts", "", 1.0),
    ("min_clearance", "min clearance", "m", 1.0),
    ("L", "L", "m", 1.0),
    ("faults", "faults", "", 1.0),
)
"""Known ``update_status`` keys: key, label, unit shown, factor from the SI value."""


def format_status(status: Mapping[str, object]) -> str:
    """Markdown for the status panel.

    Known keys (SI values): ``link`` (bool or str), ``rtt_p50``/``rtt_p99`` [s, shown in
    ms], ``slave_hz`` [Hz], ``overruns``, ``mode``, ``contacts``, ``min_clearance`` [m],
    ``L`` [m], ``faults`` (count or text). Other keys are listed after them as they are.
    """
    link = status.get("link")
    if isinstance(link, bool):
        link = "up" if link else "**DOWN**"
    rows = [f"| link | {link if link is not None else '?'} |"]
    for key, label, unit, factor in _STATUS_KEYS:
        if key in status:
            rows.append(f"| {label} | {_fmt(status[key], unit, factor)} |")
    known = {"link", *(k for k, *_ in _STATUS_KEYS)}
    rows += [f"| {k} | {_fmt(v)} |" for k, v in status.items() if k not in known]
    return "| status | |\n|---|---|\n" + "\n".join(rows)


def scan_points(scan: Scan, laser_offset: float) -> np.ndarray:
    """World points (K, 2) [m] of the beams that hit something (range < range_max).

    The laser sits ``laser_offset`` [m] ahead of the axle midpoint along the heading.
    """
    r = np.asarray(scan.ranges, dtype=np.float64)
    x, y, phi = scan.pose
    a = phi + scan.angle_min + scan.angle_increment * np.arange(len(r))
    hit = np.isfinite(r) & (r < scan.range_max)
    ox, oy = x + laser_offset * math.cos(phi), y + laser_offset * math.sin(phi)
    return np.stack([ox + r[hit] * np.cos(a[hit]), oy + r[hit] * np.sin(a[hit])], axis=1)


def _xyz(p: np.ndarray, z: float) -> np.ndarray:
    """(N, 2) → (N, 3) at height ``z``; an empty input becomes one point at the origin."""
    p = np.asarray(p, dtype=np.float32).reshape(-1, 2)
    if len(p) == 0:
        p = np.zeros((1, 2), dtype=np.float32)
    return np.concatenate([p, np.full((len(p), 1), z, dtype=np.float32)], axis=1)


def _segments(p: np.ndarray, z: float) -> np.ndarray:
    """Segments (N, 4) x1 y1 x2 y2 → (N, 2, 3) at height ``z``."""
    s = np.asarray(p, dtype=np.float32).reshape(-1, 2, 2)
    return np.concatenate([s, np.full((*s.shape[:2], 1), z, dtype=np.float32)], axis=2)


def _yaw(phi: float) -> tuple[float, float, float, float]:
    return (math.cos(0.5 * phi), 0.0, 0.0, math.sin(0.5 * phi))


@dataclass(slots=True)
class _Controls:
    """One browser's control widgets (client-scoped GUI)."""

    client: Any
    markdown: Any
    take: Any
    release: Any
    deadman: Any
    estop: Any
    reset_estop: Any
    reset_pose: Any
    force_scale: Any
    max_speed: Any


class OperatorUI:
    """The operator's browser UI; see the module docstring. Use as a context manager.

    Args:
        map_data: the world, drawn once (walls, DATA points, boxes, goals).
        robot: footprint, laser offset and speed limit (max of the *Max speed* slider).
        mapping: its ``max_speed`` [m/s] is the slider's initial value.
        host, port: where the web server listens; loopback by default (a non-loopback host
            is logged as a warning). A busy port is replaced by the next free one: read
            :attr:`port`.
        rate_hz: UI frame rate [Hz]; history_s: span of the plots [s];
            trail_points: robot poses kept for the trail (one per 2 cm driven).
        force_arrow_m_per_n: drawn length of the force arrow at y [m/N] (capped at 3 m).
        observer_estop: whether read-only browsers may press E-STOP too (default: yes —
            anyone watching may stop the robot; only the controller can reset).
        title: label of the browser's control panel.
    """

    def __init__(
        self,
        map_data: MapData,
        robot: RobotParams | None = None,
        mapping: MappingParams | None = None,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        rate_hz: float = 30.0,
        history_s: float = 20.0,
        trail_points: int = 2000,
        force_arrow_m_per_n: float = 0.5,
        observer_estop: bool = True,
        title: str = "passive-teleop",
    ) -> None:
        self.robot = robot if robot is not None else RobotParams()
        self.mapping = mapping if mapping is not None else MappingParams()
        self.map_data = map_data
        self.view = layout(map_data.bounds)
        self._rate_hz = rate_hz
        self._history_s = history_s
        self._arrow_k = force_arrow_m_per_n
        self._observer_estop = observer_estop
        self._lock = threading.RLock()
        self._clients: dict[int, _Controls] = {}
        self._controller: int | None = None
        self._deadman_on = False
        self._estop = False
        self._force_scale = 1.0
        self._max_speed_top = max(self.robot.max_speed, 0.05)
        self._max_speed = min(self.mapping.max_speed, self._max_speed_top)
        self._reset_pose_cbs: list[Callback] = []
        self._control_lost_cbs: list[Callback] = []
        self._controller_cbs: list[ControllerCallback] = []
        self._frame_hooks: list[Callback] = []
        # Latest values from the master (plain attribute stores: atomic under the GIL).
        self._state: State | None = None
        self._scan: Scan | None = None
        self._status: Mapping[str, object] = {}
        self._force: Vec2 = (0.0, 0.0)
        self._force_peak = 0.0
        self._history: collections.deque[tuple[float, float, float, float]] = collections.deque(
            maxlen=max(2, int(history_s * _HISTORY_HZ) + 2)
        )
        self._trail: collections.deque[tuple[float, float]] = collections.deque(maxlen=trail_points)
        self._trail_version = 0
        self.frames = 0
        """UI frames drawn so far."""
        self.frame_costs: collections.deque[float] = collections.deque(maxlen=1000)
        """Wall time [s] of the most recent UI frames (for benchmarks)."""

        if not _is_loopback(host):
            _log.warning(
                "operator UI listens on %s: anyone who can reach it can drive the robot; "
                "bind 127.0.0.1 unless you mean it",
                host,
            )
        self.server = viser.ViserServer(host=host, port=port, label=title, verbose=False)
        self.port: int = int(self.server.get_port())
        """Port really bound (viser moves to the next one if ``port`` is busy)."""
        self.url = f"http://{host}:{self.port}"
        """Address to open in a browser."""
        if self.port != port:
            _log.warning("operator UI port %d busy; using %d", port, self.port)
        _log.info("operator UI at %s", self.url)

        self._handles: dict[str, Any] = {}
        self._drawn: dict[object, object] = {}
        self._build_scene()
        self._build_shared_gui()
        self.server.on_client_connect(self._on_connect)
        self.server.on_client_disconnect(self._on_disconnect)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="operator-ui", daemon=True)
        self._thread.start()

    # -- inputs from the master (any thread, never block) -----------------------------------

    def update_state(self, state: State) -> None:
        """Latest robot state (50 Hz); drawn on the next UI frame."""
        self._state = state
        self._force = state.force

    def update_scan(self, scan: Scan) -> None:
        """Latest laser scan with its perceived particles (10 Hz)."""
        self._scan = scan

    def update_status(self, status: Mapping[str, object]) -> None:
        """Latest link/daemon status; keys and units as in :func:`format_status`."""
        self._status = MappingProxyType(dict(status))

    def force(self, fx: float, fy: float) -> None:
        """Latest resultant repulsive force F_o + F_v [N, world frame] (may be 1 kHz)."""
        self._force = (fx, fy)
        n = math.hypot(fx, fy)
        if n > self._force_peak:
            self._force_peak = n

    # -- operator settings (any thread) ------------------------------------------------------

    @property
    def deadman(self) -> bool:
        """True only while a browser holds control, its deadman is on and no E-stop."""
        return self._controller is not None and self._deadman_on and not self._estop

    @property
    def estop_latched(self) -> bool:
        """True from an E-STOP press until *Reset E-stop*."""
        return self._estop

    @property
    def force_scale(self) -> float:
        """Operator's force-feedback scale [-] (slider, 0..2, default 1)."""
        return self._force_scale

    @property
    def max_speed(self) -> float:
        """Operator's speed limit [m/s] (slider, 0..robot max speed)."""
        return self._max_speed

    @property
    def controller(self) -> int | None:
        """Client id of the browser holding control, or None."""
        return self._controller

    @property
    def device_panel(self) -> DevicePanel:
        """Region of the view kept for a device drawing (see ``ViserStylus``)."""
        return self.view.panel

    @property
    def scene_handles(self) -> Mapping[str, Any]:
        """The scene nodes this UI keeps, by role (``walls``, ``robot``, ``scan``, ...)."""
        return MappingProxyType(self._handles)

    def is_connected(self, client_id: int) -> bool:
        """Whether browser ``client_id`` is still connected."""
        return client_id in self._clients

    def latch_estop(self) -> None:
        """Latch the E-stop from code (as if E-STOP was pressed)."""
        with self._lock:
            self._estop = True
            self._deadman_on = False
        self._refresh_controls()

    # -- callback registration ----------------------------------------------------------------

    def on_reset_pose(self, cb: Callback) -> Callback:
        """Register ``cb()``, run on a viser thread when the controller presses *Reset pose*."""
        self._reset_pose_cbs.append(cb)
        return cb

    def on_control_lost(self, cb: Callback) -> Callback:
        """Register ``cb()``, called when the controlling browser disconnects or releases control.

        ``deadman`` is already False when it runs.
        """
        self._control_lost_cbs.append(cb)
        return cb

    def on_controller_change(self, cb: ControllerCallback) -> ControllerCallback:
        """Register ``cb(client_or_None)``; called now with the current controller, then on
        every change."""
        self._controller_cbs.append(cb)
        with self._lock:
            current = self._clients.get(self._controller) if self._controller is not None else None
        cb(current.client if current is not None else None)
        return cb

    def add_frame_hook(self, cb: Callback) -> Callback:
        """Register ``cb()``, run on the UI thread inside each frame's ``server.atomic()``."""
        self._frame_hooks.append(cb)
        return cb

    # -- lifecycle ----------------------------------------------------------------------------

    def close(self) -> None:
        """Stop the UI thread and the server; idempotent."""
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.server.stop()

    def __enter__(self) -> OperatorUI:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- scene ----------------------------------------------------------------------------------

    def _build_scene(self) -> None:
        scene, m, v = self.server.scene, self.map_data, self.view
        scene.set_up_direction("+y")
        cam = self.server.initial_camera
        cam.position = v.camera
        cam.look_at = v.look_at
        cam.up = (0.0, 1.0, 0.0)
        cam.fov = _FOV
        xmin, ymin, xmax, ymax = v.extent
        h = self._handles
        h["grid"] = scene.add_grid(
            "/grid",
            width=xmax - xmin + 2.0,
            height=ymax - ymin + 2.0,
            plane="xy",
            cell_size=1.0,
            section_size=5.0,
            position=(0.5 * (xmin + xmax), 0.5 * (ymin + ymax), -0.01),
        )
        h["walls"] = scene.add_line_segments(
            "/map/walls", _segments(m.lines, 0.0), _WALL, thickness=3.0, thickness_units="screen"
        )
        h["points"] = scene.add_point_cloud(
            "/map/points",
            _xyz(m.points, 0.0),
            _POINT,
            point_size=max(m.resolution, 0.02),
            precision="float32",
            visible=len(m.points) > 0,
        )
        boxes = []
        for i, corners in enumerate(m.box_corners()):
            (x1, y1), (x2, y2) = corners[0], corners[1]
            length, width = math.hypot(x2 - x1, y2 - y1), math.dist(corners[1], corners[2])
            c = corners.mean(axis=0)
            boxes.append(
                scene.add_box(
                    f"/map/boxes/{i}",
                    _BOX,
                    (length, width, 0.05),
                    position=(float(c[0]), float(c[1]), 0.0),
                    wxyz=_yaw(math.atan2(y2 - y1, x2 - x1)),
                )
            )
        h["boxes"] = tuple(boxes)
        goals = np.array([g[:2] for g in m.goals.values()]).reshape(-1, 2)
        h["goals"] = scene.add_point_cloud(
            "/map/goals", _xyz(goals, 0.01), _GOAL, point_size=0.25, visible=len(goals) > 0
        )
        home = m.home or (0.0, 0.0, 0.0)
        h["robot"] = scene.add_frame(
            "/robot",
            axes_length=0.4,
            axes_radius=0.02,
            position=(home[0], home[1], 0.03),
            wxyz=_yaw(home[2]),
        )
        fp = np.array(self.robot.footprint)
        h["footprint"] = scene.add_line_segments(
            "/robot/footprint",
            _segments(np.concatenate([fp, np.roll(fp, -1, axis=0)], axis=1), 0.0),
            _ROBOT,
            thickness=3.0,
            thickness_units="screen",
        )
        h["trail"] = scene.add_line_segments(
            "/trail",
            np.zeros((1, 2, 3)),
            _TRAIL,
            thickness=2.0,
            thickness_units="screen",
            visible=False,
        )
        h["scan"] = scene.add_point_cloud(
            "/scan",
            _xyz(np.zeros((0, 2)), 0.02),
            _SCAN,
            point_size=0.06,
            precision="float32",
            visible=False,
        )
        h["particles"] = scene.add_point_cloud(
            "/particles",
            _xyz(np.zeros((0, 2)), 0.03),
            _PARTICLE,
            point_size=0.18,
            point_shape="circle",
            precision="float32",
            visible=False,
        )
        # Markers are a few pixels wide at the initial zoom, but never smaller than 5 cm.
        r = max(0.05, 0.006 * max(xmax - xmin, ymax - ymin))
        h["ref_point"] = scene.add_icosphere("/ref_point", r, _REF, visible=False)
        h["target"] = scene.add_icosphere("/target", r, _TARGET, visible=False)
        h["virtual_obstacle"] = scene.add_icosphere(
            "/virtual_obstacle", 1.3 * r, _VIRTUAL, visible=False
        )
        h["force"] = scene.add_arrows(
            "/force",
            np.zeros((1, 2, 3)),
            _FORCE,
            shaft_radius=0.4 * r,
            head_radius=r,
            head_length=2.0 * r,
            visible=False,
        )

    def _set(self, key: str, prop: str, value: object) -> None:
        """Assign a handle property only when it changes (each assignment costs ≈50 µs)."""
        memo = (key, prop)
        if self._drawn.get(memo) != value:
            setattr(self._handles[key], prop, value)
            self._drawn[memo] = value

    def _draw_state(self, state: State) -> None:
        x, y, phi = state.pose
        self._set("robot", "position", (x, y, 0.03))
        self._set("robot", "wxyz", _yaw(phi))
        self._set("ref_point", "position", (*state.ref_point, 0.05))
        self._set("target", "position", (*state.target, 0.05))
        self._set("virtual_obstacle", "position", (*state.virtual_obstacle, 0.04))
        self._set("virtual_obstacle", "color", _VIRTUAL_LOCKED if state.locked else _VIRTUAL)
        for key in ("ref_point", "target", "virtual_obstacle"):
            self._set(key, "visible", True)
        if self._trail and math.dist(self._trail[-1], (x, y)) > 1.0:
            self._trail.clear()  # a jump (pose reset), not driving: start a new trail
        if not self._trail or math.dist(self._trail[-1], (x, y)) >= 0.02:
            self._trail.append((x, y))
            self._trail_version += 1

    def _draw_trail(self) -> None:
        if len(self._trail) < 2 or self._drawn.get("trail") == self._trail_version:
            return
        p = np.array(self._trail)
        self._handles["trail"].points = _segments(np.concatenate([p[:-1], p[1:]], axis=1), 0.015)
        self._set("trail", "visible", True)
        self._drawn["trail"] = self._trail_version

    def _draw_scan(self, scan: Scan) -> None:
        h = self._handles
        pts = scan_points(scan, self.robot.laser_offset)
        h["scan"].points = _xyz(pts, 0.02)
        self._set("scan", "visible", len(pts) > 0)
        parts = np.array(scan.particles, dtype=np.float64).reshape(-1, 2)
        h["particles"].points = _xyz(parts, 0.03)
        self._set("particles", "visible", len(parts) > 0)

    def _draw_force(self, at: Vec2, force: Vec2) -> None:
        arrow = self._handles["force"]
        n = math.hypot(*force)
        if n < 1e-3 or not math.isfinite(n):
            self._set("force", "visible", False)
            return
        k = min(self._arrow_k, 3.0 / n)  # keep the arrow on screen for huge forces
        tip = (at[0] + k * force[0], at[1] + k * force[1])
        arrow.points = np.array([[[at[0], at[1], 0.06], [tip[0], tip[1], 0.06]]])
        self._set("force", "visible", True)

    # -- shared GUI: status and plots ---------------------------------------------------------

    def _build_shared_gui(self) -> None:
        gui = self.server.gui
        with gui.add_folder("Status", order=10):
            self._status_md = gui.add_markdown(format_status({}))
        empty = (np.zeros(2), np.zeros(2))
        self._plots: dict[str, Any] = {}
        with gui.add_folder(f"Last {self._history_s:g} s", order=20):
            for key, label, unit, color in (
                ("force", "|F|", "N", "red"),
                ("speed", "speed", "m/s", "blue"),
                ("clearance", "clearance", "m", "green"),
            ):
                self._plots[key] = gui.add_uplot(
                    data=empty,
                    series=({"label": "t [s]"}, {"label": f"{label} [{unit}]", "stroke": color}),
                    scales={"x": {"time": False, "range": (-self._history_s, 0.0)}},
                    aspect=2.5,
                )

    def _draw_plot(self, now: float, which: int) -> None:
        """Redraw plot ``which`` (0 |F|, 1 speed, 2 clearance); one per frame spreads the cost."""
        if len(self._history) < 2:
            return
        a = np.array(self._history)
        key = ("force", "speed", "clearance")[which]
        self._plots[key].data = (a[:, 0] - now, a[:, which + 1])

    # -- UI thread ------------------------------------------------------------------------------

    def _run(self) -> None:
        loop = RateLoop(1.0 / self._rate_hz, spin_s=0.0)
        last_trail = last_status = 0.0
        # Plots are the heaviest thing a browser redraws: refresh one per tick, each at ≈5 Hz.
        plots_every = max(1, round(self._rate_hz / (3 * _PLOT_HZ)))
        history_every = max(1, round(self._rate_hz / _HISTORY_HZ))
        while not self._stop.is_set():
            loop.wait()
            t0 = time.perf_counter()
            now = time.monotonic()
            try:
                with self.server.atomic():
                    self._frame(now, sample=self.frames % history_every == 0)
                    if self.frames % plots_every == 0:
                        self._draw_plot(now, (self.frames // plots_every) % 3)
                    if now - last_trail >= 0.2:
                        self._draw_trail()
                        last_trail = now
                    if now - last_status >= 0.2:
                        self._draw_status()
                        last_status = now
                    for hook in tuple(self._frame_hooks):
                        hook()
            except Exception:  # the UI must outlive a bad frame; the robot does not depend on it
                _log.exception("operator UI frame failed")
            self.frames += 1
            self.frame_costs.append(time.perf_counter() - t0)

    def _frame(self, now: float, *, sample: bool) -> None:
        state, scan, force = self._state, self._scan, self._force
        if state is not None and state is not self._drawn.get("state"):
            self._draw_state(state)
            self._drawn["state"] = state
        if scan is not None and scan is not self._drawn.get("scan"):
            self._draw_scan(scan)
            self._drawn["scan"] = scan
        if state is not None and (force, state.ref_point) != self._drawn.get("force"):
            self._draw_force(state.ref_point, force)
            self._drawn["force"] = (force, state.ref_point)
        if not sample:
            return
        peak, self._force_peak = self._force_peak, 0.0  # |F| peak since the last sample
        speed = state.speed[0] if state is not None else 0.0
        clearance = state.min_clearance if state is not None else math.nan
        self._history.append((now, max(peak, math.hypot(*force)), speed, clearance))
        while self._history and self._history[0][0] < now - self._history_s:
            self._history.popleft()

    def _draw_status(self) -> None:
        status = self._status
        if status is not self._drawn.get("status"):
            self._status_md.content = format_status(status)
            self._drawn["status"] = status

    # -- per-browser controls ---------------------------------------------------------------

    def _on_connect(self, client: Any) -> None:
        gui, cid = client.gui, int(client.client_id)
        with gui.add_folder("Control", order=0):
            c = _Controls(
                client=client,
                markdown=gui.add_markdown("…"),
                take=gui.add_button("Take control", disabled=True),
                release=gui.add_button("Release control", disabled=True),
                deadman=gui.add_checkbox(
                    "Deadman", False, disabled=True, hint="hold-to-drive: on to drive, off stops"
                ),
                estop=gui.add_button("E-STOP", color="red"),
                reset_estop=gui.add_button("Reset E-stop", disabled=True),
                reset_pose=gui.add_button("Reset pose", disabled=True),
                force_scale=gui.add_slider(
                    "Force scale", 0.0, 2.0, 0.05, self._force_scale, disabled=True
                ),
                max_speed=gui.add_slider(
                    "Max speed [m/s]",
                    0.0,
                    self._max_speed_top,
                    0.05,
                    self._max_speed,
                    disabled=True,
                ),
            )
        c.take.on_click(lambda e: self._take(e.client_id))
        c.release.on_click(lambda e: self._release(e.client_id))
        c.estop.on_click(lambda e: self._press_estop(e.client_id))
        c.reset_estop.on_click(lambda e: self._reset_estop(e.client_id))
        c.reset_pose.on_click(lambda e: self._reset_pose(e.client_id))
        c.deadman.on_update(lambda e: self._set_deadman(e.client_id, bool(e.target.value)))
        c.force_scale.on_update(lambda e: self._set_slider(e.client_id, "force_scale", e.target))
        c.max_speed.on_update(lambda e: self._set_slider(e.client_id, "max_speed", e.target))
        with self._lock:
            # Connect and disconnect callbacks run on a thread pool, in any order: a browser
            # that is already gone must not be registered (it would hold control forever).
            if cid not in self.server.get_clients():
                return
            self._clients[cid] = c
            took = self._controller is None
            if took:
                self._controller = cid
        _log.info("browser %d connected%s", cid, " and holds control" if took else "")
        self._refresh_controls()
        if took:
            self._notify_controller(client)

    def _on_disconnect(self, client: Any) -> None:
        cid = int(client.client_id)
        with self._lock:
            self._clients.pop(cid, None)
            lost = self._controller == cid
            if lost:
                self._controller = None
                self._deadman_on = False
        _log.info("browser %d disconnected%s", cid, "; control released" if lost else "")
        if lost:
            self._control_lost()
        self._refresh_controls()

    def _take(self, cid: int | None) -> None:
        with self._lock:
            c = self._clients.get(cid) if cid is not None else None
            if c is None or self._controller is not None:
                return
            self._controller = cid
            self._deadman_on = False
        _log.info("browser %d took control", cid)
        self._refresh_controls()
        self._notify_controller(c.client)

    def _release(self, cid: int | None) -> None:
        with self._lock:
            if cid is None or cid != self._controller:
                return
            self._controller = None
            self._deadman_on = False
        _log.info("browser %d released control", cid)
        self._control_lost()
        self._refresh_controls()

    def _control_lost(self) -> None:
        for cb in tuple(self._control_lost_cbs):
            _call(cb)
        self._notify_controller(None)

    def _notify_controller(self, client: Any) -> None:
        for cb in tuple(self._controller_cbs):
            _call(cb, client)

    def _press_estop(self, cid: int | None) -> None:
        if cid is None or (cid != self._controller and not self._observer_estop):
            return
        _log.warning("E-STOP pressed in browser %d", cid)
        self.latch_estop()

    def _reset_estop(self, cid: int | None) -> None:
        with self._lock:
            if cid is None or cid != self._controller:
                return
            self._estop = False
        _log.info("E-stop reset by browser %d", cid)
        self._refresh_controls()

    def _reset_pose(self, cid: int | None) -> None:
        if cid is None or cid != self._controller:
            return
        for cb in tuple(self._reset_pose_cbs):
            _call(cb)

    def _set_deadman(self, cid: int | None, on: bool) -> None:
        if cid is None:  # our own assignment echoing back
            return
        with self._lock:
            if cid == self._controller and not self._estop:
                self._deadman_on = on
        self._refresh_controls()

    def _set_slider(self, cid: int | None, which: str, handle: Any) -> None:
        if cid is None:
            return
        with self._lock:
            if cid == self._controller:
                value = float(handle.value)
                if which == "force_scale":
                    self._force_scale = min(max(value, 0.0), 2.0)
                else:
                    self._max_speed = min(max(value, 0.0), self._max_speed_top)
        self._refresh_controls()

    def _refresh_controls(self) -> None:
        """Bring every browser's widgets in line with the control state."""
        with self._lock:
            ctrl, estop, on = self._controller, self._estop, self._deadman_on
            fs, ms = self._force_scale, self._max_speed
            for cid, c in self._clients.items():
                mine = cid == ctrl
                if mine:
                    text = f"**Control: you** (client {cid})"
                elif ctrl is None:
                    text = "**Control: free** — press *Take control* to drive"
                else:
                    text = f"**Control held by client {ctrl}** — this page is read-only"
                if estop:
                    text += "\n\n**E-STOP latched** — the controller must reset it"
                c.markdown.content = text
                c.take.disabled = ctrl is not None
                c.release.disabled = not mine
                c.deadman.value = on and mine
                c.deadman.disabled = not mine or estop
                c.estop.disabled = estop or not (mine or self._observer_estop)
                c.reset_estop.disabled = not (mine and estop)
                c.reset_pose.disabled = not mine
                c.force_scale.value, c.max_speed.value = fs, ms
                c.force_scale.disabled = c.max_speed.disabled = not mine


def _call(cb: Callable[..., None], *args: Any) -> None:
    try:
        cb(*args)
    except Exception:  # one bad subscriber must not break control handling
        _log.exception("operator UI callback %r failed", cb)


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False
