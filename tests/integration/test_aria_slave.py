"""The slave driving AMRISim over the ARIA protocol (``teleop slave --plant aria``), real
processes on loopback: AMRISim headless, the slave, and a master (scripted, or the test).

Skipped without AMRISim (saying how to get it), failed under CI=true. Times are bounded by
the product's own clocks (the slave's state stamps, its measured status period), plus the
status period the robot answers at.
"""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from datetime import datetime
from pathlib import Path

import pytest

from common.messages import State
from tests.integration.amrisim import Amrisim, own_amrisim  # noqa: F401
from tests.integration.conftest import ROOT, Observer, Proc, longest_gap
from tests.integration.fault_helpers import DECEL, FakeMaster, drive_script, script

pytestmark = pytest.mark.integration

FREE = "-2,10,0"
"""AMROffice.map: 4.2 m from the nearest wall, facing +X with 5 m of floor ahead."""
WALL = "1,10.5,0"
"""AMROffice.map: 2.5 m from the nearest wall, which is straight ahead (+X)."""
WALL_X = 3.54
"""Where that wall is along X [m]."""
STATE_PERIOD = 0.02


@pytest.fixture(scope="module")
def sim(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    from tests.integration.amrisim import running

    yield from running("stock", tmp_path_factory.mktemp("aria-slave"))


def slave(procs, endpoint: str, sim: Amrisim, pose: str, *extra: str) -> Proc:  # type: ignore[no-untyped-def]
    return procs(
        "slave", "--world", "AMROffice", "--pose", pose, "--plant", "aria",
        "--aria-endpoint", sim.endpoint, "--listen", endpoint, *extra, name="slave",
    )  # fmt: skip


def master(procs, endpoint: str, path: Path) -> Proc:  # type: ignore[no-untyped-def]
    return procs("master", "--device", "sim", "--script", str(path), "--connect", endpoint,
                 name="master")  # fmt: skip


def states(obs: Observer) -> list[State]:
    with obs.cond:
        return [s for _, s in obs.states]


def test_the_slave_drives_amrisim_forward_and_says_which_plant_runs(
    procs, endpoint: str, observer: Observer, sim: Amrisim, tmp_path: Path
) -> None:
    slave(procs, endpoint, sim, FREE)
    observer.wait_for(lambda: bool(observer.states), 30, "slave state")
    first = observer.last_state()
    assert first.plant == "aria" and first.plant_link
    assert first.pose == pytest.approx((-2.0, 10.0, 0.0), abs=0.02)
    m = master(procs, endpoint, drive_script(tmp_path / "drive.toml", 5.0, 0.6, 0.0))
    observer.wait_for(lambda: observer.last_state().pose[0] > -1.0, 40, "1 m forward (+X)")
    st = observer.last_state()
    # the status rate it measured: AMRISim's 100 ms cycle; the age of what the loop ran on
    assert 5.0 < st.plant_hz < 20.0 and st.plant_age < 1.0, (st.plant_hz, st.plant_age)
    assert abs(st.pose[1] - 10.0) < 0.2 and st.contacts == 0
    assert m.wait(timeout=40) == 0


@pytest.mark.records_feedback
def test_pushing_into_a_wall_at_full_stroke_stops_short_with_the_force_felt(
    procs, endpoint: str, observer: Observer, sim: Amrisim, tmp_path: Path
) -> None:
    slave(procs, endpoint, sim, WALL)
    observer.wait_for(lambda: bool(observer.states), 30, "slave state")
    # the wall is ahead along world +X: the stylus pushed full forward (device +x = world +X)
    m = master(procs, endpoint, script(tmp_path / "push_x.toml",
               [(0.5, 0, 0, False), (10.0, 1.0, 0.0, True)]))  # fmt: skip
    assert m.wait(timeout=60) == 0
    seen = states(observer)
    assert max(s.speed[0] for s in seen) > 0.2  # it really drove at the wall
    assert all(s.contacts == 0 for s in seen), "the robot stalled against the wall"
    closest = max(s.pose[0] for s in seen)
    assert closest < WALL_X - 0.26 - 0.05, closest  # front (radius 0.26 m) stopped short
    pushing = [f for _, f in observer.feedback if f.force != (0.0, 0.0)]
    assert pushing and min(f.force[0] for f in pushing) < -1.0  # pushed back, -X


def test_a_full_backward_pull_never_reverses(
    procs, endpoint: str, observer: Observer, sim: Amrisim, tmp_path: Path
) -> None:
    slave(procs, endpoint, sim, FREE)
    observer.wait_for(lambda: bool(observer.states), 30, "slave state")
    # forward a little, then the stylus pulled all the way back (world -X)
    path = script(tmp_path / "back.toml",
                  [(0.5, 0, 0, False), (3.0, 0.5, 0.0, True), (6.0, -1.0, 0.0, True)])  # fmt: skip
    m = master(procs, endpoint, path)
    assert m.wait(timeout=60) == 0
    seen = states(observer)
    furthest = max(s.pose[0] for s in seen)
    assert furthest > -1.8  # it drove forward first
    after = seen[[s.pose[0] for s in seen].index(furthest) :]
    assert min(s.pose[0] for s in after) > furthest - 0.03  # at most 3 cm back (odometry)
    assert min(s.speed[0] for s in seen) > -0.02


def test_a_killed_master_stops_the_robot_within_its_budget(
    procs, endpoint: str, observer: Observer, sim: Amrisim, tmp_path: Path
) -> None:
    slave(procs, endpoint, sim, FREE)
    observer.wait_for(lambda: bool(observer.states), 30, "slave state")
    m = master(procs, endpoint, drive_script(tmp_path / "drive.toml", 30.0, 0.6, 0.0))
    observer.wait_for(lambda: observer.last_state().speed[0] >= 0.4, 40, "v ≥ 0.4 m/s")
    m.signal(signal.SIGKILL)
    killed = time.monotonic()
    observer.wait_for(
        lambda: observer.states[-1][0] > killed and observer.last_state().speed[0] < 1e-3,
        20,
        "robot stopped",
    )
    after = [s for s in states(observer) if s.stamp > killed]
    decided = next(s for s in after if s.mode != "driving")
    stopped = next(s for s in after if s.speed[0] < 1e-3)
    v = max(s.speed[0] for s in states(observer))
    cycle = 1.0 / max(decided.plant_hz, 1.0)
    late = longest_gap([s.stamp for s in after if s.stamp <= stopped.stamp]) - STATE_PERIOD
    took = stopped.stamp - killed
    bound = 0.1 + v / DECEL + 2 * cycle + STATE_PERIOD + max(0.0, late)
    print(f"stopped {took:.3f} s after the kill (bound {bound:.3f} s at {v:.2f} m/s)")
    assert took <= bound, (took, bound)


def test_amrisim_killed_and_restarted_is_link_down_then_a_new_edge(
    procs,
    endpoint: str,
    observer: Observer,
    own_amrisim: Amrisim,  # noqa: F811
) -> None:
    sim = own_amrisim
    proc = slave(procs, endpoint, sim, FREE)
    observer.wait_for(lambda: bool(observer.states), 30, "slave state")
    fm = FakeMaster(endpoint)
    try:
        engage_and_drive(fm, observer, proc, "the first drive")
        sim.kill()
        observer.wait_for(lambda: not observer.last_state().plant_link, 30, "link down")
        down = observer.last_state()
        assert down.stop_reason == "link_down" and down.mode != "driving"
        sim.start()
        observer.wait_for(lambda: observer.last_state().plant_link, 60, "link back up")
        # the deadman still held: no motion without a fresh edge
        t_up = time.monotonic()
        observer.wait_for(lambda: time.monotonic() - t_up > 2.0, 10, "2 s")  # observe
        held = [s for s in states(observer) if s.stamp > t_up]
        assert held and all(s.mode != "driving" for s in held)
        assert held[-1].stop_reason == "needs_enable_edge"
        fm.stop_stream()
        engage_and_drive(fm, observer, proc, "the drive after the restart")  # the fresh edge
    finally:
        fm.close()


def engage_and_drive(fm: FakeMaster, observer: Observer, proc: Proc, what: str) -> None:
    """A fresh deadman edge, then forward at 0.4 m/s streamed until the robot drives
    (:meth:`FakeMaster.stream_until`: engaged again after a stop the box caused); on failure
    the slave's log too."""
    try:
        fm.stream_until(observer, (0.4, 0.0), lambda: observer.last_state().speed[0] > 0.1, what)
    except AssertionError as exc:
        raise AssertionError(f"{exc}; slave log tail:\n{proc.output()[-3000:]}") from exc


def test_nothing_at_the_endpoint_exits_naming_it(closed_port: int) -> None:
    from tests.integration.conftest import free_port

    ep = f"tcp/127.0.0.1:{closed_port}"  # refused, and nobody else's while the slave tries
    t0 = time.monotonic()
    res = subprocess.run(
        [sys.executable, "-m", "lab.cli", "slave", "--plant", "aria", "--aria-endpoint", ep,
         "--listen", f"tcp/127.0.0.1:{free_port()}"],
        cwd=ROOT, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    took = time.monotonic() - t0
    assert res.returncode == 2, res.stderr[-2000:]
    # the error names the endpoint and the cause, however the deadlines fell on a busy box
    assert f"no ARIA robot answered at {ep} within 10 s: nothing listens at {ep}" in res.stderr, (
        res.stderr[-2000:]
    )
    # The spec: a clear error within 15 s of trying (the connect deadline is 10 s). Timed by
    # the slave's own log stamps, from its last line before connecting to its giving up, so
    # that a busy box's slow interpreter start (imports, the map) is not counted.
    stamps = {}
    for line in res.stderr.splitlines():
        m = re.match(r"(\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d{3}) \w+ ", line)
        if m and ("start pose" in line or "rejected connection" in line):
            key = "start" if "start pose" in line else "gave_up"
            stamps[key] = datetime.strptime(m.group(1), "%Y-%m-%d %H:%M:%S,%f")
    assert stamps.keys() == {"start", "gave_up"}, res.stderr[-2000:]
    trying = (stamps["gave_up"] - stamps["start"]).total_seconds()
    print(f"exit {res.returncode} after {took:.1f} s, {trying:.2f} s of it trying to connect")
    assert trying < 15.0


def test_the_demo_with_plant_aria_starts_amrisim_drives_it_and_ends_it(tmp_path: Path) -> None:
    """``teleop demo --plant aria --device sim``, as the README gives it: AMRISim started
    headless, the scripted demo driven through it, and AMRISim gone at the end."""
    from lab.amrisim import find
    from tests.integration.amrisim import missing
    from tests.integration.test_demo import run_scripted_demo

    if find() is None:
        missing("stock")
    out = run_scripted_demo(tmp_path, "--plant", "aria", timeout=120.0)
    started = re.search(r"demo: AMRISim pid (\d+) on (tcp/127\.0\.0\.1:\d+)", out)
    assert started is not None, out[-3000:]
    assert f"--plant aria --aria-endpoint {started[2]}" in out  # the slave drove that one
    assert not Path(f"/proc/{started[1]}").exists(), "AMRISim outlived the demo"
