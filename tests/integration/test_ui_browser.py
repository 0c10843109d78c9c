"""Operator UI and browser stylus in a real Chromium (playwright, Debian chromium, loopback).

The tests share one OperatorUI on a free 127.0.0.1 port with office.map, fed a fake
State/Scan, and one controlling page (a second page joins for the read-only test).
Screenshots go to artifacts/screenshots/.
"""

from __future__ import annotations

import base64
import dataclasses
import math
import socket
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from common.messages import Scan, State, examples
from master.ui import OperatorUI
from master.viser_stylus import ViserStylus
from slave.mapfile import load_map, shipped_maps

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
DEVICE_SCALE = 0.5
"""Device pixels per CSS pixel: software WebGL renders a quarter of the pixels, ≈2.5× less CPU."""
SCREENSHOTS = Path(__file__).resolve().parents[2] / "artifacts" / "screenshots"
TIMEOUT = 30.0
"""Generous bound for anything the browser does [s] (software WebGL on a 2-core box)."""

POSE = (4.0, 3.0, 0.6)


def wait_until(cond: Callable[[], object], what: str, timeout: float = TIMEOUT) -> None:
    """Poll ``cond`` every 20 ms until it is truthy; fail naming ``what`` after ``timeout``."""
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.02)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def fake_state() -> State:
    base = examples()[2]
    assert isinstance(base, State)
    x, y, phi = POSE
    return dataclasses.replace(
        base,
        pose=POSE,
        ref_point=(x + 0.35 * math.cos(phi), y + 0.35 * math.sin(phi)),
        target=(x + 0.45 * math.cos(phi), y + 0.45 * math.sin(phi)),
        virtual_obstacle=(x - 0.4 * math.cos(phi), y - 0.4 * math.sin(phi)),
        force=(-1.2, 0.4),
    )


def fake_scan() -> Scan:
    base = examples()[3]
    assert isinstance(base, Scan)
    ranges = tuple(2.0 if i % 3 else base.range_max for i in range(len(base.ranges)))
    return dataclasses.replace(base, pose=POSE, ranges=ranges, particles=((5.5, 4.0), (4.0, 4.8)))


def report(config: pytest.Config, line: str) -> None:
    """Print ``line`` on the terminal even while pytest captures output."""
    capman = config.pluginmanager.getplugin("capturemanager")
    if capman is None:
        print(line)
        return
    with capman.global_and_fixture_disabled():
        print(f"\n{line}")


@pytest.fixture(scope="module")
def browser(pytestconfig: pytest.Config) -> Iterator[Any]:
    if not CHROMIUM.exists():
        reason = f"{CHROMIUM} not found: install Debian chromium (apt-get install -y chromium)"
        report(pytestconfig, f"SKIP browser tests: {reason}")
        pytest.skip(reason)
    from playwright.sync_api import sync_playwright

    t0 = time.monotonic()
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()
    report(pytestconfig, f"browser tests, launch to close: {time.monotonic() - t0:.1f} s")


def start_ui() -> tuple[OperatorUI, ViserStylus]:
    """An OperatorUI on a free loopback port with office.map, fed a fake State/Scan/status."""
    office = load_map(shipped_maps()["office"])
    operator_ui = OperatorUI(office, port=free_port())
    stylus = ViserStylus(operator_ui)
    operator_ui.update_state(fake_state())
    operator_ui.update_scan(fake_scan())
    operator_ui.update_status({"link": True, "rtt_p50": 2e-4, "mode": "driving"})
    return operator_ui, stylus


@dataclasses.dataclass
class Session:
    """One UI with one controlling page, shared by the single-page tests (page loads are slow)."""

    ui: OperatorUI
    stylus: ViserStylus
    page: Any
    client: Any


@pytest.fixture(scope="class")
def session(browser: Any) -> Iterator[Session]:
    operator_ui, stylus = start_ui()
    with operator_ui:
        page, client = open_page(browser, operator_ui)
        wait_until(lambda: operator_ui.controller == client.client_id, "control for the page")
        shared = Session(operator_ui, stylus, page, client)
        yield shared
        shared.page.close()
        stylus.close()


@pytest.fixture(autouse=True)
def timed(request: pytest.FixtureRequest) -> Iterator[None]:
    t0 = time.monotonic()
    yield
    report(request.config, f"{request.node.name}: {time.monotonic() - t0:.1f} s")


def open_page(browser: Any, ui: OperatorUI) -> tuple[Any, Any]:
    """A new page on the UI, loaded with its canvas and camera known; returns (page, client)."""
    before = set(ui.server.get_clients())
    page = browser.new_page(viewport=VIEWPORT, device_scale_factor=DEVICE_SCALE)
    page.set_default_timeout(TIMEOUT * 1000)
    page.goto(ui.url, timeout=TIMEOUT * 1000)
    page.wait_for_selector("canvas", timeout=TIMEOUT * 1000)
    wait_until(lambda: set(ui.server.get_clients()) - before, "the page's websocket client")
    (cid,) = set(ui.server.get_clients()) - before
    client = ui.server.get_clients()[cid]

    def camera_ready() -> bool:
        cam = client.camera
        return bool(
            cam.update_timestamp > 0
            and cam.image_width == VIEWPORT["width"]
            and np.allclose(cam.position, ui.view.camera, atol=1e-3)
        )

    wait_until(camera_ready, "the client's camera at the initial top view")
    return page, client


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


def pixel(client: Any, world: tuple[float, float, float]) -> tuple[float, float]:
    """Canvas pixel of a world point (OpenCV camera: +z forward, +y down, +x right)."""
    cam = client.camera
    w, x, y, z = (float(c) for c in cam.wxyz)
    rot = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    p = rot.T @ (np.asarray(world) - np.asarray(cam.position))
    assert p[2] > 0, "point behind the camera"
    f = 0.5 * cam.image_height / math.tan(0.5 * cam.fov)
    return 0.5 * cam.image_width + f * p[0] / p[2], 0.5 * cam.image_height + f * p[1] / p[2]


def visible_wall_pixel(client: Any, lines: np.ndarray) -> tuple[float, float]:
    """Pixel of the midpoint of the longest wall in the uncovered left part of the canvas."""
    best: tuple[float, tuple[float, float]] | None = None
    for x1, y1, x2, y2 in lines:
        u, v = pixel(client, ((x1 + x2) / 2, (y1 + y2) / 2, 0.0))
        length = math.hypot(x2 - x1, y2 - y1)
        inside = 320 < u < 0.6 * VIEWPORT["width"] and 160 < v < VIEWPORT["height"] - 60
        if inside and (best is None or length > best[0]):
            best = (length, (u, v))
    assert best is not None, "no wall in view"
    return best[1]


def screenshot(page: Any, name: str) -> np.ndarray:
    """Save ``artifacts/screenshots/<name>.png``; return it as RGB at CSS-pixel size.

    Uses the DevTools capture directly: Playwright's ``page.screenshot`` first waits for web
    fonts, which timed out on a loaded box.
    """
    import imageio.v3 as iio

    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    # One image pixel per CSS pixel (as Playwright's scale="css"): the clip is in CSS pixels.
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


class TestOperatorUI:
    """Tests sharing one UI and its controlling page (page loads take seconds in software GL).

    Each test leaves a page holding control with the deadman off and no E-stop, so they pass
    in any order.
    """

    def test_page_shows_map_robot_and_scan(self, session: Session) -> None:
        operator_ui, page, client = session.ui, session.page, session.client
        h = operator_ui.scene_handles
        office = operator_ui.map_data
        assert h["walls"].points.shape == (len(office.lines), 2, 3)
        wait_until(
            lambda: tuple(h["robot"].position[:2]) == pytest.approx(POSE[:2]), "the robot drawn"
        )
        assert h["robot"].wxyz == pytest.approx((math.cos(0.3), 0.0, 0.0, math.sin(0.3)))
        hits = sum(1 for r in fake_scan().ranges if r < fake_scan().range_max)
        wait_until(lambda: h["scan"].visible, "the scan drawn")
        assert h["scan"].points.shape == (hits, 3)
        x, y, phi = POSE
        laser = operator_ui.robot.laser_offset * np.array([math.cos(phi), math.sin(phi)])
        ranges = np.hypot(*(h["scan"].points[:, :2] - (x, y) - laser).T)
        assert np.allclose(ranges, 2.0, atol=1e-3)  # every hit 2 m from the laser, world frame
        assert h["particles"].points.shape == (2, 3)
        assert h["force"].visible and h["ref_point"].visible and h["virtual_obstacle"].visible
        wait_until(lambda: operator_ui.frames > 10, "UI frames")

        # A wall must be drawn where the camera says it is: pixels around a wall midpoint much
        # darker than their surroundings (left part of the canvas; the panel covers the right;
        # relative, because the scene fades in over many slow software-rendered frames).
        u, v = visible_wall_pixel(client, office.lines)

        def wall_drawn() -> bool:
            img = screenshot(page, "ui_main").mean(axis=2)
            i, j = int(v), int(u)
            patch, around = img[i - 4 : i + 5, j - 4 : j + 5], img[i - 30 : i + 31, j - 30 : j + 31]
            return bool(patch.min() < np.median(around) - 60 and img.std() > 10)

        wait_until(wall_drawn, f"a wall drawn near pixel {(u, v)} (see ui_main.png)")

    def test_dragging_the_stylus_forward_gives_positive_y(self, session: Session) -> None:
        stylus, page, client = session.stylus, session.page, session.client
        wait_until(lambda: stylus.gizmo_client == client.client_id, "the controller's gizmo")
        ox, oy = stylus.origin
        z = 0.06  # the device drawing's height above the map plane
        grab = pixel(client, (ox, oy + 0.6 * stylus.gizmo_scale, z))
        drop = pixel(
            client, (ox, oy + 0.6 * stylus.gizmo_scale + 0.6 * stylus.display_scale * 0.06, z)
        )
        page.mouse.move(*grab)
        page.mouse.down()
        try:
            steps = 6
            for i in range(1, steps + 1):
                f = i / steps
                page.mouse.move(
                    grab[0] + (drop[0] - grab[0]) * f, grab[1] + (drop[1] - grab[1]) * f
                )
            wait_until(lambda: stylus.read().position[1] > 0.02, "stylus y > 20 mm while dragging")
            sample = stylus.read()
            assert sample.position[1] <= 0.06 + 1e-9  # device metres, inside the 120 mm stroke
            assert abs(sample.position[0]) < 0.005  # dragged along the forward arrow only
            assert stylus.gizmo_events > 0 and stylus.dragging
            screenshot(page, "ui_drag")
        finally:
            page.mouse.up()  # a button left down would break the other tests' clicks
        wait_until(lambda: not stylus.dragging, "the release event")
        wait_until(lambda: abs(stylus.read().position[1]) < 1e-3, "the stylus back at the centre")

    def test_deadman_and_estop_controls(self, session: Session) -> None:
        operator_ui, stylus, page = session.ui, session.stylus, session.page
        assert not operator_ui.deadman and not stylus.read().deadman  # off by default
        resets: list[int] = []
        operator_ui.on_reset_pose(lambda: resets.append(1))

        click(page.get_by_role("checkbox", name="Deadman"))
        wait_until(lambda: operator_ui.deadman, "deadman on")
        assert stylus.read().deadman

        click(page.get_by_role("button", name="Reset pose"))
        wait_until(lambda: resets, "the reset-pose callback")

        click(page.get_by_role("button", name="E-STOP", exact=True))
        wait_until(lambda: operator_ui.estop_latched, "E-stop latched")
        assert not operator_ui.deadman and not stylus.read().deadman
        screenshot(page, "ui_estop")

        click(page.get_by_role("button", name="Reset E-stop"))
        wait_until(lambda: not operator_ui.estop_latched, "E-stop reset")
        assert not operator_ui.deadman  # the operator must re-arm the deadman after an E-stop

    def test_second_page_is_read_only_and_closing_the_controller_releases(
        self, browser: Any, session: Session
    ) -> None:
        """Ends with the second page holding control: it becomes the session's page."""
        operator_ui, stylus = session.ui, session.stylus
        page1, client1 = session.page, session.client
        lost = threading.Event()
        operator_ui.on_control_lost(lost.set)
        assert operator_ui.controller == client1.client_id
        if not operator_ui.deadman:
            click(page1.get_by_role("checkbox", name="Deadman"))
        wait_until(lambda: operator_ui.deadman, "deadman on")
        # Page 1 only has to stay connected now: a tiny viewport makes its WebGL frames
        # cheap, so page 2 loads faster under software rendering.
        page1.set_viewport_size({"width": 160, "height": 120})

        page2, client2 = open_page(browser, operator_ui)
        session.page, session.client = page2, client2  # the fixture closes whichever is last
        held = page2.get_by_text(f"Control held by client {client1.client_id}")
        held.wait_for(timeout=TIMEOUT * 1000)
        assert page2.get_by_role("checkbox", name="Deadman").is_disabled()
        assert page2.get_by_role("button", name="Take control").is_disabled()
        assert operator_ui.controller == client1.client_id and operator_ui.deadman

        page1.close()
        assert lost.wait(TIMEOUT), "on_control_lost did not fire"
        assert not operator_ui.deadman and operator_ui.controller is None
        assert not stylus.read().deadman

        page2.bring_to_front()  # the active page closed: make sure page 2 gets frames
        page2.get_by_text("Control: free").wait_for(timeout=TIMEOUT * 1000)
        click(page2.get_by_role("button", name="Take control"))
        wait_until(lambda: operator_ui.controller == client2.client_id, "page 2 taking control")
        assert not operator_ui.deadman  # a new controller starts with the deadman off
