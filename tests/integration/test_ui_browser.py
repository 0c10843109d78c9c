"""The browser stylus and operator UI, end to end: real Chromium, real slave and master.

Each test starts ``teleop slave`` and ``teleop master --device viser`` on fresh loopback
ports (Zenoh and web), opens the page in Debian chromium through playwright (headless,
software WebGL, never ``playwright install``), and checks the robot through the slave's
``state`` key (an :class:`Observer`) and the page through the master's ``--ui-facts`` file
(what the server has drawn, the control state with monotonic event times, each browser's
camera). The slave, the master and the test share CLOCK_MONOTONIC, so the master's event
times and the slave's ``State.stamp`` compare directly. Screenshots: artifacts/screenshots/.
"""

from __future__ import annotations

import base64
import dataclasses
import functools
import json
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

import numpy as np
import pytest

from common.messages import State
from common.world.mapfile import load_map, shipped_maps
from master.ui.heartbeat import CEILING_S
from tests.integration.conftest import Observer, Proc, free_port, longest_gap

pytestmark = pytest.mark.browser

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--ignore-gpu-blocklist",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
VIEWPORT = {"width": 960, "height": 600}
VIEWPORT_NOTE = "a 960 x 600 page, as on a small laptop"
SCREENSHOTS = Path(__file__).resolve().parents[2] / "artifacts" / "screenshots"
TIMEOUT = 60.0
"""Generous bound for anything the browser does [s]: software WebGL at nice 5 beside two
1 kHz daemons on a 2-core box loads a page in 10-40 s."""
Z_DEVICE = 0.06
"""Height of the device drawing above the map plane [m] (``master.ui.stylus._Z``)."""

OPEN_ROOM = "5.5,1.5,90"
"""office.map: facing +Y with 8 m free ahead (the wall at y = 9.8 m)."""
NEAR_WALL = "5.5,7.6,90"
"""office.map: facing +Y, the wall at y = 9.8 m 2.2 m ahead."""
FREEZE_S = 5.0
"""How long the frozen-tab test hangs the page's main thread [s]: past the heartbeat's
ceiling (master.ui.heartbeat.CEILING_S), so whatever the page's timers did before, it lapses."""
SLOW_TIMER_MS = 600
"""The late-timer test blocks the page's main thread this long every second [ms]: its
heartbeat timer runs up to 0.6 s late, alive."""


def wait_until(
    cond: Callable[[], object], what: str | Callable[[], str], timeout: float = TIMEOUT
) -> None:
    """Poll ``cond`` every 20 ms until it is truthy; fail naming ``what`` after ``timeout``
    (a callable ``what`` is asked at the timeout, to tell the state things were left in)."""
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            told = what() if callable(what) else what
            pytest.fail(f"timed out after {timeout} s waiting for {told}")
        time.sleep(0.02)


def report(config: pytest.Config, line: str) -> None:
    """Print ``line`` on the terminal even while pytest captures output."""
    capman = config.pluginmanager.getplugin("capturemanager")
    if capman is None:
        print(line)
        return
    with capman.global_and_fixture_disabled():
        print(f"\n{line}")


@pytest.fixture(scope="module")
def browser(pytestconfig: pytest.Config, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    if not CHROMIUM.exists():
        reason = f"{CHROMIUM} not found: install Debian chromium (apt-get install -y chromium)"
        report(pytestconfig, f"SKIP browser tests: {reason}")
        pytest.skip(reason)
    from playwright.sync_api import sync_playwright

    # Debian's chromium as a user runs it: normal priority, software WebGL (no GPU here)
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture(autouse=True)
def timed(request: pytest.FixtureRequest) -> Iterator[None]:
    t0 = time.monotonic()
    yield
    report(request.config, f"{request.node.name}: {time.monotonic() - t0:.1f} s")


# -- the stack: slave + master + observer ------------------------------------------------------


@dataclass
class Stack:
    slave: Proc
    master: Proc
    observer: Observer
    facts_path: Path
    url: str
    pages: list[Any] = dataclasses.field(default_factory=list)
    """Browser pages opened on this stack; closed when the test ends (an open viser page
    keeps rendering, and pages of earlier tests starved the later ones of CPU)."""

    def facts(self) -> dict[str, Any]:
        """The master's latest ``--ui-facts`` (written at 5 Hz, replaced atomically)."""
        data: dict[str, Any] = json.loads(self.facts_path.read_text())
        return data

    def control(self) -> dict[str, Any]:
        control: dict[str, Any] = self.facts()["control"]
        return control

    def event_time(self, kind: str, cid: int) -> float | None:
        """Monotonic time [s] of the last control event ``kind`` of browser ``cid``."""
        times = [t for t, k, c in self.control()["events"] if k == kind and c == cid]
        return times[-1] if times else None

    def states_since(self, t: float) -> list[State]:
        """Robot states stamped at or after ``t`` [s, monotonic]."""
        with self.observer.cond:
            return [s for _, s in self.observer.states if s.stamp >= t]

    def state(self) -> State:
        return self.observer.last_state()


@pytest.fixture
def stack_factory(tmp_path: Path) -> Iterator[Callable[..., Stack]]:
    started: list[Proc] = []
    observers: list[Observer] = []
    stacks: list[Stack] = []

    def start(pose: str, *slave_args: str) -> Stack:
        """Slave and master as ``make demo`` starts them: every setting at its default
        (``slave_args``: the plant, for ``--plant aria``)."""
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        facts = tmp_path / "ui-facts.json"
        slave = Proc(
            ["slave", "--world", "office", "--pose", pose, "--listen", endpoint, *slave_args],
            tmp_path / "slave.log",
        )
        started.append(slave)
        # The master starts beside the slave (it links once the slave listens): their
        # interpreters start at the same time on the two cores.
        master = Proc(
            [
                "master",
                "--device",
                "viser",
                "--world",
                "office",
                "--connect",
                endpoint,
                "--port",
                str(free_port()),
                "--ui-facts",
                str(facts),
            ],
            tmp_path / "master.log",
        )
        started.append(master)
        obs = Observer(endpoint, feedback=False)
        observers.append(obs)
        obs.wait_for(lambda: bool(obs.states), TIMEOUT, "the slave's first state")
        wait_until(facts.exists, f"the master's UI facts (log: {master.log_path})")
        st = Stack(slave, master, obs, facts, "")
        stacks.append(st)
        wait_until(lambda: st.facts()["master"]["link"], "the master's link to the slave")
        st.url = st.facts()["url"]
        assert urlparse(st.url).hostname == "127.0.0.1"  # loopback by default
        return st

    yield start
    for st in stacks:
        for page in st.pages:
            if not page.is_closed():
                page.close()
            page.context.close()
    for obs in observers:
        obs.close()
    for p in reversed(started):
        p.stop()


# -- pages -------------------------------------------------------------------------------------


@dataclass
class Page:
    page: Any
    cid: int
    blocked: list[str]
    """Requests to anywhere but the master's web server (there must be none: offline)."""


HIDDEN_CANVAS = """
const style = document.createElement("style");
style.textContent = "canvas { display: none !important; }";
(document.head || document.documentElement).appendChild(style);
"""
"""Init script of an onlooker page (the test's second actor, which only clicks widgets): its
3D view is never drawn (``display: none`` leaves WebGL nothing to draw), since two pages of
software WebGL on a 2-core box starve each other's main threads for seconds, and the
operator's page is the one under test."""


def open_page(browser: Any, st: Stack, *, onlooker: bool = False) -> Page:
    """A new page on the UI, offline, loaded with its canvas and camera known; an
    ``onlooker`` page (the test's second actor, which only clicks widgets) is loaded with its
    3D view hidden from the start, and only its websocket client is waited for."""
    before = set(st.control()["clients"])
    # A context of its own, as another browser window would be: pages of one context share a
    # renderer process, i.e. one main thread, and a second page's load froze the first's
    # heartbeat for 6-9 s.
    page = browser.new_context(viewport=VIEWPORT).new_page()
    st.pages.append(page)
    page.set_default_timeout(TIMEOUT * 1000)
    origin = urlparse(st.url).netloc
    blocked: list[str] = []

    def note(request: Any) -> None:
        url = urlparse(request.url)
        if url.scheme in ("http", "https", "ws", "wss") and url.netloc != origin:
            blocked.append(request.url)

    # Watched, not intercepted: routing every request through playwright slowed the page.
    page.on("request", note)
    if onlooker:
        page.add_init_script(HIDDEN_CANVAS)
    t0 = time.monotonic()
    page.goto(st.url, timeout=TIMEOUT * 1000)
    t_load = time.monotonic()
    if not onlooker:
        # The 3D canvas laid out (polled on a timer: a page that is not in front gets few
        # animation frames, and ``wait_for_selector(..., visible)`` waits on them)
        page.wait_for_function(
            "() => [...document.querySelectorAll('canvas')].some(c => c.offsetWidth > 0)",
            polling=100,
            timeout=TIMEOUT * 1000,
        )
    wait_until(lambda: set(st.control()["clients"]) - before, "the page's websocket client")
    (cid,) = set(st.control()["clients"]) - before
    if onlooker:
        t_ws = time.monotonic() - t_load
        print(f"onlooker page {cid}: loaded {t_load - t0:.1f} s, websocket {t_ws:.1f} s")
        return Page(page, int(cid), blocked)

    def camera_ready() -> bool:
        facts = st.facts()
        cam = facts["cameras"].get(str(cid))
        return bool(
            cam is not None
            and cam["update_timestamp"] > 0
            and cam["image_width"] == VIEWPORT["width"]
            and np.allclose(cam["position"], facts["view_camera"], atol=1e-3)
        )

    t_ws = time.monotonic()
    wait_until(camera_ready, "the page's camera at the initial top view")
    print(
        f"page {cid}: loaded {t_load - t0:.1f} s, websocket {t_ws - t_load:.1f} s, "
        f"camera {time.monotonic() - t_ws:.1f} s"
    )
    return Page(page, int(cid), blocked)


def click(locator: Any) -> None:
    """A real mouse click at the centre of a visible, enabled widget.

    Not ``locator.click()``: it waits for two animation frames with a "stable" box and, after
    the click, for "scheduled navigations"; with software WebGL on a loaded 2-core box a
    frame can take seconds and those waits timed out. The control panel does not move.
    """
    locator.wait_for(state="visible")
    wait_until(locator.is_enabled, f"{locator} enabled")
    box = locator.bounding_box()
    assert box is not None, f"{locator} has no box"
    locator.page.mouse.click(box["x"] + 0.5 * box["width"], box["y"] + 0.5 * box["height"])


def pixel(cam: dict[str, Any], world: tuple[float, float, float]) -> tuple[float, float]:
    """Canvas pixel of a world point (OpenCV camera: +z forward, +y down, +x right)."""
    w, x, y, z = (float(c) for c in cam["wxyz"])
    rot = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    p = rot.T @ (np.asarray(world) - np.asarray(cam["position"]))
    assert p[2] > 0, "point behind the camera"
    f = 0.5 * cam["image_height"] / math.tan(0.5 * cam["fov"])
    return 0.5 * cam["image_width"] + f * p[0] / p[2], 0.5 * cam["image_height"] + f * p[1] / p[2]


def screenshot(page: Any, name: str) -> np.ndarray:
    """Save ``artifacts/screenshots/<name>.png``; return it as RGB at CSS-pixel size.

    Uses the DevTools capture directly: Playwright's ``page.screenshot`` first waits for web
    fonts, which timed out on a loaded box.
    """
    import imageio.v3 as iio

    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    # viser's own "Software WebGL rendering detected" toast covers the map's top left: true of
    # the headless test browser, not of the UI, so it is hidden from the screenshots (a style
    # rule, not a click on its close button: that click was sometimes lost on a busy page).
    page.add_style_tag(content="#webgl-software-rendering { display: none !important; }")
    clip = {"x": 0, "y": 0, **VIEWPORT, "scale": 1.0}
    cdp = page.context.new_cdp_session(page)
    try:
        shot = cdp.send("Page.captureScreenshot", {"format": "png", "clip": clip})
    finally:
        cdp.detach()
    png = base64.b64decode(shot["data"])
    (SCREENSHOTS / f"{name}.png").write_bytes(png)
    img = np.asarray(iio.imread(png, extension=".png"))[..., :3]
    assert img.shape[:2] == (VIEWPORT["height"], VIEWPORT["width"]), img.shape
    return img


def arm_deadman(st: Stack, p: Page) -> None:
    """Tick *Deadman* on the controlling page and wait until the master has it."""
    click(p.page.get_by_role("checkbox", name="Deadman"))
    wait_until(lambda: st.control()["deadman"], "the deadman on in the master")


def grab_stylus_forward(st: Stack, p: Page, forward_m: float) -> None:
    """Press the mouse on the stylus gizmo's forward arrow and drag it ``forward_m`` [device m]
    toward world +Y; the button stays down (call ``p.page.mouse.up()`` to let go)."""
    facts = st.facts()
    stylus, cam = facts["stylus"], facts["cameras"][str(p.cid)]
    assert stylus["gizmo_client"] == p.cid, "this page has no stylus gizmo"
    ox, oy = stylus["origin"]
    grab_y = oy + 0.6 * stylus["gizmo_scale"]
    grab = pixel(cam, (ox, grab_y, Z_DEVICE))
    drop = pixel(cam, (ox, grab_y + forward_m * stylus["display_scale"], Z_DEVICE))
    mouse = p.page.mouse
    mouse.move(*grab)
    mouse.down()
    for i in range(1, 7):
        f = i / 6
        mouse.move(grab[0] + (drop[0] - grab[0]) * f, grab[1] + (drop[1] - grab[1]) * f)


def drive_forward(st: Stack, p: Page, speed: float = 0.2, lapses_allowed: int = 0) -> float:
    """Deadman on, stylus 30 mm forward and held, until the robot drives at ``speed`` [m/s]
    along +Y; returns the time [s, monotonic] it started. The deadman must stay on: with the
    defaults a slow page keeps it (its heartbeat bound adapts, master/ui/heartbeat.py), and a
    lapse here fails the test, naming it.

    ``lapses_allowed``: for tests of something else (E-stop, control) that drive beside a
    second page: two pages of software WebGL on a loaded 2-core box can stall the operator's
    page past the 2 s ceiling, which rightly releases the deadman (the frozen-tab test checks
    that). Up to that many such heartbeat lapses are printed, the stylus let go, and the
    drive tried again with a fresh tick; any other release fails at once."""
    for attempt in range(lapses_allowed + 1):
        t0 = _drive_forward(st, p, speed)
        if t0 is not None:
            return t0
        lapse = st.control()["last_lapse"]
        if attempt == lapses_allowed:
            break
        print(f"drive {attempt + 1}: the page stalled past its heartbeat bound ({lapse}); again")
        p.page.mouse.up()
        box = p.page.get_by_role("checkbox", name="Deadman")
        wait_until(lambda: not st.control()["deadman_on"], "the deadman off in the master")
        wait_until(functools.partial(unchecked, box), "the page's Deadman box cleared")
    raise AssertionError(f"the deadman was released while driving: {st.control()}")


def unchecked(box: Any) -> bool:
    return not box.is_checked()


def _drive_forward(st: Stack, p: Page, speed: float) -> float | None:
    """One :func:`drive_forward` attempt: its start time, or None after a heartbeat lapse."""
    arm_deadman(st, p)
    t0 = time.monotonic()
    grab_stylus_forward(st, p, 0.03)
    wait_until(lambda: st.facts()["stylus"]["dragging"], "the master to see the stylus dragged")

    def drove() -> bool:
        # any state since the drag began: near a wall the robot is that fast for only a
        # couple of seconds, which a stalled page can make the checks above outlast
        return any(s.speed[0] > speed for s in st.states_since(t0))

    def released() -> bool:
        return any(
            k.startswith(("heartbeat_lapse", "released_")) and t > t0
            for t, k, _ in st.control()["events"]
        )

    try:
        st.observer.wait_for(
            lambda: drove() or released(), TIMEOUT, f"v > {speed} m/s since the drag began"
        )
    except AssertionError as exc:
        s, facts = st.state(), st.facts()
        screenshot(p.page, "drive_forward_failed")
        raise AssertionError(
            f"{exc}; slave: {s.mode} ({s.stop_reason}), v {s.speed[0]:.3f} m/s; "
            f"master: {facts['master']}; stylus: {facts['stylus']}; control: "
            f"{ {k: v for k, v in facts['control'].items() if k != 'events'} }; "
            f"events: {facts['control']['events'][-8:]}"
        ) from None
    if drove():
        return t0
    lapsed = any(k == "heartbeat_lapse" and t > t0 for t, k, _ in st.control()["events"])
    assert lapsed, f"the deadman was released while driving: {st.control()}"
    return None


def assert_brakes_within(st: Stack, t: float, within: float) -> None:
    """The slave's first state after ``t`` [s, monotonic] that is not driving came at most
    ``within`` [s] later, plus how late the slave's own states ran meanwhile (the longest gap
    between their stamps beyond the 20 ms period): the product's own clocks, not the box's
    speed. Waits for the states that show it."""
    st.observer.wait_for(
        lambda: bool(st.states_since(t + within)), TIMEOUT, f"states {within} s after {t}"
    )
    brake = next((s for s in st.states_since(t) if s.mode != "driving"), None)
    assert brake is not None, f"the slave still drove {within} s after {t}"
    stamps = [s.stamp for s in st.states_since(t - 0.05) if s.stamp <= brake.stamp]
    late = max(0.0, longest_gap(stamps) - 0.02)
    assert brake.stamp - t <= within + late, (brake.stamp - t, late, brake)


def wait_stopped(st: Stack, what: str, timeout: float = 5.0) -> None:
    st.observer.wait_for(
        lambda: st.state().mode in ("stopped", "idle") and abs(st.state().speed[0]) < 1e-3,
        timeout,
        what,
    )


# -- the tests ---------------------------------------------------------------------------------


def test_page_loads_offline_and_shows_map_robot_and_scan(
    browser: Any, stack_factory: Callable[..., Stack]
) -> None:
    st = stack_factory(OPEN_ROOM)
    p = open_page(browser, st)
    office = load_map(shipped_maps()["office"])

    def scene_ready() -> bool:
        sc = st.facts()["scene"]
        return bool(sc["scan_visible"] and sc["particles"] > 0 and sc["ref_point_visible"])

    wait_until(scene_ready, "scan, particles and y drawn")
    facts = st.facts()
    sc, pose = facts["scene"], st.state().pose
    assert sc["walls"] == len(office.lines)
    assert sc["robot"][:2] == pytest.approx(pose[:2], abs=0.01)  # where the slave says
    assert sc["robot_wxyz"] == pytest.approx(
        (math.cos(pose[2] / 2), 0.0, 0.0, math.sin(pose[2] / 2)), abs=0.01
    )
    assert sc["scan_points"] > 90  # most of the 181 beams hit a wall in the closed office
    assert facts["control"]["controller"] == p.cid  # the first page holds control
    assert p.blocked == [], f"the page asked the internet for {p.blocked}"

    cam = facts["cameras"][str(p.cid)]
    # The default view follows the robot: the world is drawn shifted so that the robot sits
    # at the scene's origin, the centre of the follow view (north up: no rotation).
    assert facts["view"] == "follow"
    ox, oy = sc["world_offset"]
    assert (pose[0] + ox, pose[1] + oy) == pytest.approx((0.0, 0.0), abs=0.01)
    # The slave's robot, a wall and the scan must be drawn where the camera says they are.
    ru, rv = pixel(cam, (pose[0] + ox, pose[1] + oy, 0.0))
    in_view = []
    for x1, y1, x2, y2 in office.lines:  # points along each wall, every 10 cm
        n = max(2, int(math.hypot(x2 - x1, y2 - y1) / 0.1))
        for f in np.linspace(0.0, 1.0, n):
            u, v = pixel(cam, (x1 + f * (x2 - x1) + ox, y1 + f * (y2 - y1) + oy, 0.0))
            if 320 < u < 0.6 * VIEWPORT["width"] and 160 < v < VIEWPORT["height"] - 60:
                in_view.append((math.hypot(u - ru, v - rv), (u, v)))
    assert in_view, "no wall in the uncovered part of the view"
    wu, wv = max(in_view)[1]  # the wall point there farthest from the robot

    def dark_near(img: np.ndarray, u: float, v: float) -> bool:
        i, j = int(v), int(u)
        patch, around = img[i - 4 : i + 5, j - 4 : j + 5], img[i - 30 : i + 31, j - 30 : j + 31]
        return bool(patch.min() < np.median(around) - 60)

    def drawn() -> bool:
        img = screenshot(p.page, "ui_main")
        grey = img.mean(axis=2)
        r, g, b = (img[..., k].astype(int) for k in range(3))
        scan_red = int(((r > 170) & (g < 110) & (b < 110)).sum())
        return bool(
            grey.std() > 10
            and dark_near(grey, wu, wv)
            and dark_near(grey, ru, rv)
            and scan_red > 50
        )

    wait_until(drawn, f"wall near {(wu, wv)}, robot near {(ru, rv)} and red scan (ui_main.png)")

    # The whole map is one click away, and following the robot one more.
    click(p.page.get_by_role("button", name="Whole map"))
    wait_until(lambda: st.facts()["view"] == "map", "the whole-map view")
    facts = st.facts()
    assert facts["scene"]["world_offset"] == [0.0, 0.0]
    wait_until(
        lambda: np.allclose(
            st.facts()["cameras"][str(p.cid)]["position"], facts["view_camera"], atol=1e-3
        ),
        "the page's camera at the whole-map view",
    )
    screenshot(p.page, "ui_whole_map")
    click(p.page.get_by_role("button", name="Follow robot"))
    wait_until(lambda: st.facts()["view"] == "follow", "the follow view again")


def test_dragging_the_stylus_forward_drives_the_robot_forward_and_shows_the_wall_force(
    browser: Any, stack_factory: Callable[..., Stack]
) -> None:
    st = stack_factory(NEAR_WALL)
    p = open_page(browser, st)
    start = st.state().pose
    try:
        t0 = drive_forward(st, p)
        st.observer.wait_for(
            lambda: st.state().pose[1] > start[1] + 0.5, TIMEOUT, "the robot 0.5 m further +Y"
        )
        moved = st.states_since(t0)
        assert all(abs(s.pose[0] - start[0]) < 0.05 for s in moved)  # straight ahead, +Y
        assert all(abs(s.pose[2] - start[2]) < 0.1 for s in moved)
        assert st.facts()["master"]["vel"][1] > 0.1  # ŷ̇ forward on the wire

        # Closing in on the wall at y = 9.8 m: the repulsive force pushes back (−Y) and is drawn.
        def arrow_back() -> bool:
            sc = st.facts()["scene"]
            (_, y0, _), (_, y1, _) = sc["force_arrow"]
            return bool(sc["force_visible"] and y1 < y0 - 0.05)

        wait_until(arrow_back, "the force arrow pointing back from the wall")
        near = st.state()
        assert near.min_clearance < 1.5 and near.force[1] < -0.05
        screenshot(p.page, "ui_drive_wall")
    finally:
        p.page.mouse.up()
    assert st.state().contacts == 0

    # Reset pose: refused by the page while the deadman is on, done by the slave once it is off.
    reset = p.page.get_by_role("button", name="Reset pose")
    assert not reset.is_enabled()
    click(p.page.get_by_role("checkbox", name="Deadman"))
    wait_until(lambda: not st.control()["deadman_on"], "the deadman off in the master")
    wait_stopped(st, "the robot at rest before the reset")
    assert st.state().pose[1] > start[1] + 0.5
    click(reset)
    wait_until(lambda: st.control()["last_reset"] is not None, "the slave's answer to the reset")
    assert st.control()["last_reset"]["done"], st.control()["last_reset"]
    t_reset = st.control()["last_reset"]["t"]
    st.observer.wait_for(lambda: bool(st.states_since(t_reset)), 5.0, "a state after the reset")
    assert st.state().pose == pytest.approx(start, abs=1e-6)
    p.page.get_by_text("The robot is back at its start pose.").wait_for(state="visible")
    wait_until(
        lambda: np.allclose(st.facts()["scene"]["robot"][:2], start[:2], atol=0.01),
        "the robot drawn back at its start pose",
    )


def test_with_the_defaults_a_held_stylus_drives_a_metre_within_8_s(
    browser: Any, stack_factory: Callable[..., Stack]
) -> None:
    """Issue 17's first five minutes: tick Deadman, drag the stylus forward and hold it."""
    st = stack_factory(OPEN_ROOM)
    p = open_page(browser, st)
    start = st.state().pose
    try:
        t0 = drive_forward(st, p, speed=0.05)
        st.observer.wait_for(
            lambda: st.state().pose[1] >= start[1] + 1.0, TIMEOUT, "the robot 1 m further"
        )
        metre = next(s for s in st.states_since(t0) if s.pose[1] >= start[1] + 1.0)
        control = st.control()
        print(f"1 m driven {metre.stamp - t0:.1f} s after the drag began")
        assert metre.stamp - t0 <= 8.0
        assert control["deadman_on"] and control["deadman"], control
        assert not any(k == "heartbeat_lapse" for t, k, _ in control["events"] if t > t0)
    finally:
        p.page.mouse.up()


def test_estop_stops_the_robot_within_200_ms_and_latches_until_reset(
    browser: Any, stack_factory: Callable[..., Stack]
) -> None:
    st = stack_factory(OPEN_ROOM)
    p1 = open_page(browser, st)
    # an onlooker: presses E-STOP while the operator keeps pushing
    p2 = open_page(browser, st, onlooker=True)
    # Its panel settled before a click by coordinates: the read-only notice is the last
    # widget a second browser gets (under load it came seconds after the websocket, and a
    # click read from the box before it could land beside the button).
    p2.page.get_by_text(f"Control held by client {p1.cid}").wait_for(timeout=TIMEOUT * 1000)
    t0 = drive_forward(st, p1, lapses_allowed=2)
    try:
        click(p2.page.get_by_role("button", name="E-STOP", exact=True))

        def no_estop() -> str:
            screenshot(p2.page, "estop_not_received")
            control = st.control()
            return (
                f"the E-stop of browser {p2.cid} at the master (clients {control['clients']}, "
                f"last events {control['events'][-6:]})"
            )

        wait_until(lambda: st.event_time("estop", p2.cid) is not None, no_estop)
        t_estop = st.event_time("estop", p2.cid)
        assert t_estop is not None and t_estop > t0
        assert_brakes_within(st, t_estop, 0.2)
        v0 = st.states_since(t_estop)[0].speed[0]
        wait_stopped(st, "the robot at rest after the E-stop", timeout=v0 / 0.6 + 2.0)
        # Still pushing forward: nothing moves while the E-stop is latched.
        t_rest = time.monotonic()
        time.sleep(1.0)  # a span of time to observe, not a synchronisation
        held = st.states_since(t_rest)
        assert len(held) > 20 and all(s.mode != "driving" and s.speed[0] < 1e-3 for s in held)
        assert st.facts()["stylus"]["dragging"] and st.control()["estop"]
        assert "E-STOP" in st.control()["reason"]  # the page says why, and what to do
        p1.page.get_by_text(f"pressed in browser {p2.cid}").wait_for(state="visible")
        screenshot(p1.page, "ui_estop")
    finally:
        p1.page.mouse.up()
    # The onlooker's part is done: closed, its page no longer competes with the operator's
    # for the CPU (a second software-WebGL page on a busy 2-core box starved the operator's
    # heartbeat through the rest of the test). The latch stays: it is the master's.
    p2.page.context.close()
    wait_until(lambda: p2.cid not in st.control()["clients"], "the onlooker gone")
    assert st.control()["estop"]

    click(p1.page.get_by_role("button", name="Reset E-stop"))
    wait_until(lambda: not st.control()["estop"], "the E-stop reset")
    assert not st.control()["deadman"]  # a fresh deadman press is needed
    grab_stylus_forward(st, p1, 0.03)
    try:
        t_reset = time.monotonic()
        time.sleep(0.8)  # observe: with the deadman off, pushing does nothing
        assert all(s.mode != "driving" for s in st.states_since(t_reset))
    finally:
        p1.page.mouse.up()
    drive_forward(st, p1, lapses_allowed=2)  # and a fresh press drives again
    p1.page.mouse.up()


def test_a_second_page_cannot_drive_while_the_first_holds_control(
    browser: Any, stack_factory: Callable[..., Stack]
) -> None:
    st = stack_factory(OPEN_ROOM)
    p1 = open_page(browser, st)
    p2 = open_page(browser, st)
    assert st.control()["controller"] == p1.cid
    page2 = p2.page
    page2.get_by_text(f"Control held by client {p1.cid}").wait_for(timeout=TIMEOUT * 1000)
    deadman2 = page2.get_by_role("checkbox", name="Deadman")
    assert deadman2.is_disabled()
    assert page2.get_by_role("button", name="Take control").is_disabled()
    screenshot(page2, "ui_read_only")

    # Page 2 tries anyway: a real click on its (disabled) deadman and a drag where the
    # stylus is drawn. Nothing may reach the robot.
    box = deadman2.bounding_box()
    assert box is not None
    t_try = time.monotonic()
    page2.mouse.click(box["x"] + 0.5 * box["width"], box["y"] + 0.5 * box["height"])
    facts = st.facts()
    stylus, cam = facts["stylus"], facts["cameras"][str(p2.cid)]
    ox, oy = stylus["origin"]
    grab = pixel(cam, (ox, oy + 0.6 * stylus["gizmo_scale"], Z_DEVICE))
    page2.mouse.move(*grab)
    page2.mouse.down()
    page2.mouse.move(grab[0], grab[1] - 60, steps=6)
    time.sleep(1.5)  # a span of time to observe, not a synchronisation
    page2.mouse.up()
    facts = st.facts()
    assert facts["control"]["controller"] == p1.cid and not facts["control"]["deadman"]
    assert facts["stylus"]["gizmo_events"] == 0 and not facts["master"]["enable"]
    tried = st.states_since(t_try)
    assert len(tried) > 30 and all(s.mode != "driving" and s.speed[0] < 1e-3 for s in tried)

    # The controller can drive (so the silence above was page 2's lack of control). Page 2
    # is closed first: hidden, it still starved the operator's page past the heartbeat's
    # 2 s ceiling three times in one drive with one core busy (tools/ci-under-load, run 3 of
    # 3 on 55fd4c6). Driving beside an open second page is the E-stop test's part.
    page2.context.close()
    wait_until(lambda: p2.cid not in st.control()["clients"], "page 2 gone")
    assert st.control()["controller"] == p1.cid
    drive_forward(st, p1, lapses_allowed=2)
    p1.page.mouse.up()


def test_closing_the_controlling_tab_stops_the_robot(
    browser: Any, stack_factory: Callable[..., Stack]
) -> None:
    st = stack_factory(OPEN_ROOM)
    p = open_page(browser, st)
    drive_forward(st, p)
    p.page.close()  # mouse still down on the stylus: no release event, only the tab leaving
    wait_until(lambda: st.event_time("control_lost", p.cid) is not None, "the master to see it")
    t_lost = st.event_time("control_lost", p.cid)
    assert t_lost is not None
    assert st.control()["controller"] is None and not st.control()["deadman"]
    assert_brakes_within(st, t_lost, 0.2)
    wait_stopped(st, "the robot at rest after the tab closed")
    assert "control released" in st.master.output()


def test_a_frozen_tab_releases_the_deadman_within_the_ceiling_and_says_why(
    browser: Any, stack_factory: Callable[..., Stack]
) -> None:
    st = stack_factory(OPEN_ROOM)
    p = open_page(browser, st)
    try:
        drive_forward(st, p)
        t_freeze = time.monotonic()
        # Hang the page's main thread past the ceiling; its websocket (a worker) stays open.
        p.page.evaluate(
            "() => { const t = performance.now(); while (performance.now() - t < "
            f"{1e3 * FREEZE_S:.0f}) {{}} }}"
        )
        t_thawed = time.monotonic()

        def left_in() -> str:
            log = [ln for ln in st.master.output().splitlines() if "heartbeat" in ln]
            return (
                f"the heartbeat lapse in the UI's facts (freeze at {t_freeze:.3f}, evaluate "
                f"returned after {t_thawed - t_freeze:.1f} s; control: {st.control()}; master "
                f"log on heartbeats: {log[-5:]})"
            )

        wait_until(lambda: (st.event_time("heartbeat_lapse", p.cid) or 0.0) > t_freeze, left_in)
        lapse = st.control()["last_lapse"]
        assert lapse is not None and lapse["client"] == p.cid
        assert st.event_time("disconnect", p.cid) is None  # still connected: not a tab close
        # By the UI's own clock: the silence that released it broke a bound no longer than
        # the ceiling, and was noticed within the watchdog's 50 ms period (and its wake-up).
        assert lapse["bound"] <= CEILING_S + 1e-9, lapse
        assert lapse["bound"] < lapse["gap"] <= lapse["bound"] + 0.1, lapse
        assert_brakes_within(st, lapse["t"], 0.2)
        wait_stopped(st, "the robot at rest after the freeze")
        # The page is back, the stylus still held: the deadman stays released, and says why.
        t_back = time.monotonic()
        time.sleep(0.8)  # observe
        assert all(s.mode != "driving" for s in st.states_since(t_back))
        assert not st.control()["deadman_on"] and st.control()["controller"] == p.cid
        assert "stopped answering" in st.control()["reason"]
        p.page.get_by_text("this page stopped answering").wait_for(state="visible")
        screenshot(p.page, "ui_heartbeat_lapse")
    finally:
        p.page.mouse.up()


def test_a_page_whose_timers_run_late_keeps_driving(
    browser: Any, stack_factory: Callable[..., Stack]
) -> None:
    """A slow page (its main thread busy 0.6 s of every second: timers late, not dead) keeps
    the deadman; the heartbeat's bound grows to fit it, under the ceiling."""
    st = stack_factory(OPEN_ROOM)
    p = open_page(browser, st)
    try:
        t0 = drive_forward(st, p, speed=0.1)
        p.page.evaluate(
            "() => { window.__slow = setInterval(() => { const t = performance.now(); "
            f"while (performance.now() - t < {SLOW_TIMER_MS}) {{}} }}, 1000); }}"
        )
        t_slow = time.monotonic()
        st.observer.wait_for(
            lambda: time.monotonic() - t_slow > 8.0, 20.0, "8 s of a slow page"
        )  # a span of time to observe, not a synchronisation
        control = st.control()
        events = [(t, k) for t, k, c in control["events"] if t > t0]
        assert control["deadman_on"] and control["deadman"], (control, events)
        assert not any(k in ("heartbeat_lapse", "deadman_off") for _, k in events), events
        assert 0.5 < control["heartbeat_longest_gap"] and control["heartbeat_bound"] <= CEILING_S
        driving = st.states_since(t_slow + 1.0)
        assert driving and all(s.mode == "driving" for s in driving)
        assert st.state().pose[1] > 2.5  # it drove on, well over a metre from 1.5 m
    finally:
        p.page.evaluate("() => clearInterval(window.__slow)")
        p.page.mouse.up()


def test_the_page_drives_amrisim_through_plant_aria(
    browser: Any, stack_factory: Callable[..., Stack], tmp_path: Path
) -> None:
    """``teleop demo --plant aria`` as the operator meets it: the page's stylus drives AMRISim
    (office.map, as the slave's world) through the slave's ARIA plant."""
    from common.world.mapfile import world_path
    from lab.amrisim import Amrisim, find
    from tests.integration.amrisim import missing

    binary = find()
    if binary is None:
        missing("stock")
    assert binary is not None
    sim = Amrisim(binary, tmp_path / "amrisim.log", map_path=world_path("office").resolve())
    sim.start()
    try:
        st = stack_factory(OPEN_ROOM, "--plant", "aria", "--aria-endpoint", sim.endpoint)
        p = open_page(browser, st)
        t0 = drive_forward(st, p)
        try:
            y0 = st.states_since(t0)[0].pose[1]
            wait_until(lambda: st.state().pose[1] > y0 + 0.5, "the robot 0.5 m along +Y")
        finally:
            p.page.mouse.up()
        s = st.state()
        assert s.plant == "aria" and s.plant_link and s.plant_hz > 0.0, s  # rate measured
        print(f"AMRISim driven from the page: y {y0:.2f} -> {s.pose[1]:.2f} m, {s.plant_hz:.1f} Hz")
    finally:
        sim.kill()  # the slave and the master are stopped by their fixture
