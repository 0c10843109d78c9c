"""Master and slave as real processes over Zenoh on loopback (issue: daemons)."""

from __future__ import annotations

import math
import os
import re
import signal
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest
import zenoh

from common import SCHEMA_VERSION, codec
from common.keys import Keys
from common.messages import Reset, ResetReply
from common.rate import BESIDE_PRIORITY
from slave.node import SlaveConfig
from tests.integration.conftest import Observer, longest_gap, shutdown_seconds, state_periods
from tests.integration.fault_helpers import FIRST_PRESS_S, FORWARD, FakeMaster, drive_script, script

pytestmark = pytest.mark.integration

DECEL = 0.6  # m/s², p3dx
FACING_WALL = "5.5,7.5,90"  # office.map: facing +Y, the hallway wall at y ≈ 9.8 m
OPEN_ROOM = "5.5,1.5,90"  # office.map: 8 m of open room ahead (+Y)
STATE_PERIOD = 1.0 / SlaveConfig().state_rate
"""The slave's state period [s] (20 ms)."""


def start_slave(procs, endpoint: str, pose: str, *extra: str):
    return procs(
        "slave", "--world", "office", "--pose", pose, "--listen", endpoint, *extra, name="slave"
    )


def start_master(procs, endpoint: str, script_path: Path | str, *extra: str):
    return procs(
        "master",
        "--device",
        "sim",
        "--script",
        str(script_path),
        "--connect",
        endpoint,
        *extra,
        name="master",
    )


@pytest.mark.records_feedback
def test_push_toward_a_wall_forces_point_away_and_robot_stops_short(
    procs, endpoint: str, observer: Observer
) -> None:
    start_slave(procs, endpoint, FACING_WALL)
    observer.wait_for(lambda: bool(observer.states), 20, "slave state")
    master = start_master(procs, endpoint, "push_wall")
    assert master.wait(timeout=40) == 0, master.output()
    states = [s for _, s in observer.states]
    assert max(s.speed[0] for s in states) > 0.3  # it really drove at the wall
    assert states[-1].contacts == 0
    assert max(s.pose[1] for s in states) < 9.8 - 0.21 - 0.05  # front stopped short
    pushing = [f for _, f in observer.feedback if f.force != (0.0, 0.0)]
    assert pushing, "no force reached the master"
    fy = np.array([f.force[1] for f in pushing])
    assert fy.min() < -1.0  # a clear push back, away from the wall (−Y)
    assert np.mean(fy[fy != 0.0] < 0.0) > 0.9


@pytest.mark.records_feedback
def test_kill_minus_9_master_stops_the_robot_and_a_new_master_needs_an_edge(
    procs, endpoint: str, observer: Observer, tmp_path: Path
) -> None:
    start_slave(procs, endpoint, OPEN_ROOM)
    observer.wait_for(lambda: bool(observer.states), 20, "slave state")
    drive = drive_script(tmp_path / "drive.toml", 30.0, 0.0, 0.6)
    master = start_master(procs, endpoint, drive)
    observer.wait_for(lambda: observer.last_state().speed[0] >= 0.4, 20, "v ≥ 0.4 m/s")
    v = observer.last_state().speed[0]
    master.signal(signal.SIGKILL)
    killed = time.monotonic()
    observer.wait_for(
        lambda: observer.states[-1][0] > killed and observer.last_state().speed[0] < 1e-3,
        5,
        "robot stopped",
    )
    with observer.cond:
        states = [s for _, s in observer.states]
        fbs = [f for _, f in observer.feedback]
    after = [s for s in states if s.stamp > killed]
    decided = next(s for s in after if s.mode != "driving")
    stopped = next(s for s in after if s.speed[0] < 1e-3)
    v = max([v] + [s.speed[0] for s in after])  # it may still speed up until the decision
    # Timed by the slave's own clocks (issue 16: no test asserts the machine's speed). The
    # watchdog: from the slave's tick that applied the master's last command (its first
    # feedback echoing it) to the first state that is not driving, at most the 100 ms command
    # timeout (the token DELETE may come sooner), plus the 20 ms state period we see it
    # through, plus the longest gap between the slave's own ticks meanwhile (a late loop
    # decides late, and says so in its stamps). The braking, in plant time: v / decel.
    last = max(f.cmd_seq for f in fbs if f.stamp < decided.stamp)
    t_applied = min(f.stamp for f in fbs if f.cmd_seq == last)
    late = longest_gap([f.stamp for f in fbs if t_applied <= f.stamp <= decided.stamp])
    watchdog = decided.stamp - t_applied
    braking = stopped.plant_time - decided.plant_time
    periods = state_periods(states, decided)  # > 1 if the box dropped states on the way
    figures = (
        f"watchdog {1e3 * watchdog:.0f} ms (slave ticks at most {1e3 * late:.1f} ms apart, "
        f"seen through {periods} state period(s)), braking {braking:.3f} s of plant time "
        f"from v = {v:.2f} m/s"
    )
    print(figures)
    assert watchdog <= 0.1 + STATE_PERIOD * periods + late, figures
    assert braking <= 1.1 * v / DECEL + STATE_PERIOD, figures
    assert observer.last_state().contacts == 0
    held = script(tmp_path / "held.toml", [(4.0, 0.0, 0.8, True)])  # deadman held from the start
    start_master(procs, endpoint, held)
    t0 = time.monotonic()
    observer.wait_for(lambda: time.monotonic() - t0 > 3.0, 20, "3 s")
    held_states = [s for _, s in observer.states if s.stamp > t0 + 0.5]  # slave stamps
    assert held_states and max(s.speed[0] for s in held_states) < 1e-3


def test_deadman_release_while_deflected_stops_and_stays_stopped(
    procs, endpoint: str, observer: Observer, tmp_path: Path
) -> None:
    start_slave(procs, endpoint, OPEN_ROOM)
    observer.wait_for(lambda: bool(observer.states), 20, "slave state")
    path = script(
        tmp_path / "release.toml",
        [(FIRST_PRESS_S, 0, 0, False), (3.0, 0.0, 0.7, True), (3.0, 0.0, 0.7, False)],
    )
    master = start_master(procs, endpoint, path)
    observer.wait_for(lambda: observer.last_state().speed[0] > 0.2, 20, "driving")
    assert master.wait(timeout=30) == 0
    last = observer.last_state()
    assert last.speed[0] < 1e-3 and last.mode in ("stopped", "idle")
    # and it stayed stopped through the last second of the deflected, released segment
    end = last.stamp  # the slave's own stamps, not this observer's arrival times
    tail = [s for _, s in observer.states if end - 1.5 < s.stamp < end - 0.5]
    assert tail and all(s.speed[0] < 1e-3 for s in tail)


def malformed(rng: np.random.Generator, i: int) -> bytes:
    good = {
        "v": SCHEMA_VERSION,
        "seq": i,
        "stamp": 1.0,
        "session": "attacker",
        "enable": True,
        "L": 0.3,
        "vel": [0.5, 0.0],
        "acc": [0.0, 0.0],
        "energy_in": 0.0,
    }
    kind = i % 9
    if kind == 0:
        return rng.bytes(int(rng.integers(1, 200)))
    if kind == 1:
        return msgpack.packb(good)[: int(rng.integers(1, 20))]
    if kind == 2:
        return msgpack.packb({**good, "v": SCHEMA_VERSION + 1})
    if kind == 3:
        return msgpack.packb({**good, "L": math.nan})
    if kind == 4:
        return msgpack.packb({**good, "vel": [math.inf, 0.0]})
    if kind == 5:
        return msgpack.packb({**good, "enable": "yes"})
    if kind == 6:
        return msgpack.packb({**good, "vel": list(range(5000))})
    if kind == 7:
        return msgpack.packb({**good, "extra": 1})
    bad = dict(good)
    del bad["acc"]
    return msgpack.packb(bad)


def test_10000_malformed_commands_are_counted_and_change_nothing(
    procs, endpoint: str, observer: Observer
) -> None:
    start_slave(procs, endpoint, OPEN_ROOM)
    observer.wait_for(lambda: bool(observer.states), 20, "slave state")
    # the loop's own overrun rate on this machine, without traffic, printed beside the flood's
    # (a figure, not a test: bench/bench_flood.py measures what a flood costs the loop)
    t_base = time.monotonic()
    base0 = observer.last_state()
    observer.wait_for(lambda: time.monotonic() - t_base > 1.0, 20, "baseline")
    before = observer.last_state()
    base_rate = (before.overruns - base0.overruns) / max(1.0, before.plant_time - base0.plant_time)
    rng = np.random.default_rng(0)
    pub = observer.session.declare_publisher(
        Keys().cmd, congestion_control=zenoh.CongestionControl.BLOCK
    )
    n = 10_000
    t_flood = time.monotonic()
    for i in range(n):
        pub.put(malformed(rng, i))
        if i % 10 == 9:
            time.sleep(0.005)  # paced at ~2 kHz, twice the command rate (10 kHz: issue 7)
    pub.undeclare()
    observer.wait_for(
        lambda: sum(observer.last_state().rejects.values()) >= n, 20, "all rejects counted"
    )
    after = observer.last_state()
    assert sum(after.rejects.values()) == n
    assert set(after.rejects) <= {
        "not_msgpack",
        "bad_version",
        "not_finite",
        "bad_type",
        "too_large",
        "extra_key",
        "missing_key",
        "bad_length",
        "out_of_range",
        "not_a_map",
    }
    assert math.dist(after.pose[:2], before.pose[:2]) < 1e-6
    assert after.speed == (0.0, 0.0)
    flood_rate = (after.overruns - before.overruns) / (1000.0 * (time.monotonic() - t_flood))
    print(f"overruns per tick: {base_rate:.4f} idle, {flood_rate:.4f} in the flood")
    # the loop went on through the flood: its plant clock kept up with the wall clock
    assert after.plant_time - before.plant_time > 0.5 * (after.stamp - before.stamp)


def rtt_summary(text: str) -> tuple[float, float, int]:
    m = re.search(r"summary: RTT p50 ([\d.]+) ms p99 ([\d.]+) ms over (\d+) samples", text)
    assert m, text[-2000:]
    return float(m.group(1)), float(m.group(2)), int(m.group(3))


def test_delay_shim_50ms_each_way_shows_in_the_measured_rtt(
    procs, endpoint: str, observer: Observer, tmp_path: Path
) -> None:
    start_slave(procs, endpoint, OPEN_ROOM, "--delay-ms", "50")
    observer.wait_for(lambda: bool(observer.states), 20, "slave state")
    path = drive_script(tmp_path / "still.toml", 3.0, 0.0, 0.0)
    master = start_master(procs, endpoint, path, "--delay-ms", "50")
    assert master.wait(timeout=30) == 0
    p50, p99, n = rtt_summary(master.output())
    print(f"RTT with 50 ms each way: p50 {p50:.2f} ms, p99 {p99:.2f} ms, {n} samples")
    # Both delays are in every round trip: none can be shorter. What the box adds on top is a
    # benchmark figure (bench/bench_link.py); 50 ms of it would be a broken shim, not a slow box.
    assert 100.0 <= p50 <= 150.0
    assert n > 1000


def thread_priorities(pid: int) -> dict[int, tuple[int, int]]:
    """(policy without reset-on-fork, priority) of each thread of process ``pid``."""
    out = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            policy = os.sched_getscheduler(int(task.name)) & ~os.SCHED_RESET_ON_FORK
            out[int(task.name)] = (policy, os.sched_getparam(int(task.name)).sched_priority)
        except OSError:  # the thread ended meanwhile
            pass
    return out


@pytest.mark.records_feedback
def test_the_masters_callback_threads_run_below_its_realtime_loop_not_beside_the_box(
    procs, endpoint: str, observer: Observer, tmp_path: Path
) -> None:
    """A thread holding the master's GIL must not be preempted by a busy neighbour while the
    loop waits for it (docs/performance.md): the feedback callback's thread is SCHED_FIFO
    below the loop, wherever the loop got SCHED_FIFO."""
    start_slave(procs, endpoint, OPEN_ROOM)
    observer.wait_for(lambda: bool(observer.states), 20, "slave state")
    master = start_master(procs, endpoint, drive_script(tmp_path / "still.toml", 30.0, 0.0, 0.0))
    observer.wait_for(lambda: any(f.cmd_seq > 0 for _, f in observer.feedback[-50:]), 20, "cmds")
    observer.wait_for(lambda: "loop: " in master.output(), 10, "the master's loop set-up line")
    if "SCHED_FIFO refused" in master.output():
        print("the master got no SCHED_FIFO here (not root): its helpers stay as they are")
        assert all(p == os.SCHED_OTHER for p, _ in thread_priorities(master.p.pid).values())
        return
    assert "beside it at SCHED_FIFO priority" in master.output()
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:  # the callback thread joins on its next feedback
        prios = thread_priorities(master.p.pid)
        if (os.SCHED_FIFO, BESIDE_PRIORITY) in prios.values():
            break
        time.sleep(0.05)
    print(f"master threads (policy, priority): {sorted(prios.values())}")
    assert list(prios.values()).count((os.SCHED_FIFO, 10)) == 1  # the loop
    assert (os.SCHED_FIFO, BESIDE_PRIORITY) in prios.values()  # its Zenoh callback thread
    master.stop()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGHUP])
def test_a_stop_signal_to_both_exits_0_within_2_s(
    procs, endpoint: str, observer: Observer, tmp_path: Path, sig: signal.Signals
) -> None:
    slave = start_slave(procs, endpoint, OPEN_ROOM)
    observer.wait_for(lambda: bool(observer.states), 20, "slave state")
    path = drive_script(tmp_path / "long.toml", 60.0, 0.0, 0.5)
    master = start_master(procs, endpoint, path)
    observer.wait_for(lambda: observer.last_state().speed[0] > 0.1, 20, "driving")
    for proc in (master, slave):
        proc.signal(sig)
        assert proc.wait(timeout=10) == 0, proc.output()[-2000:]
        # within 2 s of the signal, by the daemon's own clock (the interpreter's start-up and
        # teardown are the box's, not the shutdown's)
        assert shutdown_seconds(proc.output(), sig.name) <= 2.0, proc.output()[-2000:]


def test_a_second_master_cannot_drive_and_is_told_who_holds_control(
    procs, endpoint: str, observer: Observer, tmp_path: Path
) -> None:
    start_slave(procs, endpoint, OPEN_ROOM)
    observer.wait_for(lambda: bool(observer.states), 20, "slave state")
    # the first master holds control well past the second one's run (SIGTERM ends it)
    first = start_master(procs, endpoint, drive_script(tmp_path / "first.toml", 60.0, 0.0, 0.0))
    observer.wait_for(lambda: observer.last_state().controller != "", 20, "a controller")
    holder = observer.last_state().controller
    second = start_master(procs, endpoint, drive_script(tmp_path / "second.toml", 3.0, 0.0, 1.0))
    assert second.wait(timeout=30) == 0
    assert observer.last_state().controller == holder
    late = [s for _, s in observer.states]
    assert max(s.speed[0] for s in late) < 1e-3  # the second master's full stroke did nothing
    assert f"controlled by master session {holder}" in second.output()
    assert observer.last_state().rejects.get("foreign_session", 0) > 100
    first.signal(signal.SIGTERM)
    assert first.wait(timeout=5) == 0


def ask_reset(fm: FakeMaster, seq: int) -> ResetReply:
    """A *Reset pose* request of ``fm``'s session to the slave, as the master sends it."""
    ask = Reset(seq=seq, stamp=time.monotonic(), session=fm.session_id)
    replies = [
        r.ok
        for r in fm.session.get(fm.keys.reset, payload=codec.encode(ask), timeout=5.0)
        if r.ok is not None
    ]
    assert len(replies) == 1, f"{len(replies)} replies to reset {seq}"
    reply = codec.decode_reset_reply(replies[0].payload.to_bytes())
    assert reply.seq == seq
    return reply


def test_reset_pose_puts_the_robot_back_only_for_its_controller_and_only_at_rest(
    procs, endpoint: str, observer: Observer
) -> None:
    slave = start_slave(procs, endpoint, OPEN_ROOM)
    observer.wait_for(lambda: bool(observer.states), 20, "slave state")
    start = observer.last_state().pose
    driver, other = FakeMaster(endpoint), FakeMaster(endpoint)
    try:
        driver.stream_until(
            observer, FORWARD, lambda: observer.last_state().speed[0] > 0.2, "driving"
        )
        refused = ask_reset(other, 1)  # someone else holds control
        assert not refused.done and driver.session_id in refused.reason
        refused = ask_reset(driver, 1)  # its own robot, but driving
        assert not refused.done and "deadman" in refused.reason
        assert refused.pose[1] > start[1]  # where the robot is: not moved back
        driver.stop_stream()
        driver.start_stream(False, (0.0, 0.0))  # deadman released, still in control
        observer.wait_for(lambda: abs(observer.last_state().speed[0]) < 1e-3, 20, "at rest")
        moved = observer.last_state().pose
        assert moved[1] - start[1] > 0.05  # it drove: the reset has something to undo
        done = ask_reset(driver, 2)
        assert done.done and done.reason == ""
        assert done.pose == pytest.approx(start, abs=1e-9)
        t_reset = time.monotonic()
        observer.wait_for(
            lambda: any(s.stamp > t_reset for _, s in observer.states), 20, "a state after"
        )
        assert observer.last_state().pose == pytest.approx(start, abs=1e-9)
        assert "pose reset to" in slave.output()
        # A request that is not a Reset gets an error reply and is counted.
        bad = list(driver.session.get(driver.keys.reset, payload=b"\xc1junk", timeout=5.0))
        assert len(bad) == 1 and bad[0].err is not None
        assert b"not_msgpack" in bad[0].err.payload.to_bytes()
        infos = [r.ok for r in driver.session.get(driver.keys.info, timeout=5.0) if r.ok]
        assert codec.decode_info(infos[0].payload.to_bytes()).rejects["reset_not_msgpack"] == 1
    finally:
        driver.close()
        other.close()
