"""The fault suite of issue 7: real daemons on loopback, each test asserts what the robot and
the device do. The test process plays the master (or the slave) where it must craft traffic.

Time budgets are measured by the daemons' own clocks (issue 16): every bound is the specified
one plus the period of the stream we observe it through plus how late the daemon's own loop
ran meanwhile, read from its own stamps (:func:`longest_gap`), never a fixed allowance for how
fast the box is. Distances are integrated in plant time (``State.plant_time``).
Where a kill -9 of the master, the deadman, the 10 000-malformed flood, SIGTERM and a second
master are already covered by tests/integration/test_daemons.py, they are not repeated here.
"""

from __future__ import annotations

import functools
import gc
import itertools
import math
import re
import signal
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest
import zenoh

from common import codec
from common.keys import Keys
from common.messages import Cmd, MasterStatus, State
from master.force_render import ForceRenderParams
from master.node import STATUS_RATE
from tests.integration.conftest import Proc, free_port, longest_gap, shutdown_seconds, state_periods
from tests.integration.fault_helpers import (
    DECEL,
    FIRST_PRESS_S,
    FORWARD,
    OPEN_ROOM,
    FakeMaster,
    FakeSlave,
    FaultObserver,
    drive_script,
    master_zenoh_config,
    rss_kib,
    script,
    shm_mappings,
    stranger_config,
)

pytestmark = pytest.mark.integration

STATE_PERIOD = 0.02
"""The slave's state period [s] (50 Hz)."""
STATUS_PERIOD = 1.0 / STATUS_RATE
"""The master's status period [s]."""
RENDER = ForceRenderParams()


@pytest.fixture
def obs(endpoint: str):  # type: ignore[no-untyped-def]
    o = FaultObserver(endpoint)
    yield o
    o.close()


def start_slave(procs, endpoint: str, *extra: str) -> Proc:  # type: ignore[no-untyped-def]
    return procs(
        "slave",
        "--world",
        "office",
        "--pose",
        OPEN_ROOM,
        "--listen",
        endpoint,
        *extra,
        name="slave",
    )


def start_master(  # type: ignore[no-untyped-def]
    procs,
    endpoint: str,
    path: Path,
    obs: FaultObserver,
    *extra: str,
    zenoh_file: Path | None = None,
) -> Proc:
    """A real master running script ``path``, connecting to ``endpoint``; ``obs`` also listens
    to its cmd and status. Its zenoh config is written to ``zenoh_file`` (default: beside
    ``path``)."""
    zcfg = master_zenoh_config(
        zenoh_file or path.with_suffix(".json5"), endpoint, obs.listen_for_master()
    )
    proc = procs(
        "master",
        "--device",
        "sim",
        "--script",
        str(path),
        "--zenoh-config",
        str(zcfg),
        *extra,
        name="master",
    )
    return proc


def pose_at(states: list[State], t: float) -> tuple[float, float, float]:
    """Robot (x, y, v) at slave time ``t``, interpolated between the 50 Hz states."""
    before = [s for s in states if s.stamp <= t][-1]
    dt = t - before.stamp
    v = before.speed[0]
    phi = before.pose[2]
    return before.pose[0] + v * dt * math.cos(phi), before.pose[1] + v * dt * math.sin(phi), v


class DeliveryStalledError(AssertionError):
    """The robot stopped before it applied the command after which a test's silence began."""


def assert_stops_in_budget(
    obs: FaultObserver, t_last: float, last_seq: int, reason: str
) -> dict[str, float]:
    """The slave stops ``cmd_timeout`` + one period after it applied its last command (seq
    ``last_seq``, put at ``t_last``, monotonic s; all processes read the same CLOCK_MONOTONIC)
    and travels at most v·0.1 s + v²/(2·decel) (+10 %) from there, v the speed it stops from;
    returns what was measured.

    Timed from the slave's own tick that applied the command (its first feedback echoing
    ``last_seq``), not from the sender's put: the watchdog is the slave's, and delivery is
    the box's (CI once saw the stop 173 ms after the put against a 151 ms budget)."""
    obs.wait_for(
        lambda: (
            any(s.mode != "driving" for s in obs.states_since(t_last))
            and obs.last_state().speed[0] < 1e-3
        ),
        10,
        "robot at rest",
    )
    with obs.cond:
        states = [s for _, s in obs.states]
        echoed = [f for _, f in obs.feedback if 0 <= f.cmd_seq <= last_seq]
    # (the newest command up to last_seq the slave applied: the sender's last one, unless
    # the transport lost that one)
    newest = max(f.cmd_seq for f in echoed)
    t_applied = min(f.stamp for f in echoed if f.cmd_seq == newest)
    drove = [s.stamp for s in states if s.stamp <= t_last and s.mode == "driving"]
    t_drove = drove[-1] if drove else t_last
    early = [s for s in states if t_drove < s.stamp < t_applied and s.mode != "driving"]
    if early:
        raise DeliveryStalledError(
            f"the slave stopped ({early[0].stop_reason}) before it applied command {newest} "
            f"(applied {1e3 * (t_applied - t_last):.0f} ms after it was put): the box stalled "
            "the slave or the commands' delivery past the watchdog before the silence began"
        )
    first_stop = next(s for s in states if s.stamp > t_applied and s.mode != "driving")
    assert first_stop.stop_reason == reason, first_stop
    # decision ≤ 100 ms + 1 ms period after the last command; we see it through 20 ms states;
    # plus how late the slave's own ticks ran meanwhile (its feedback stamps)
    with obs.cond:
        ticks = [f.stamp for _, f in obs.feedback if t_applied <= f.stamp <= first_stop.stamp]
    late = longest_gap(ticks)
    delay = first_stop.stamp - t_applied
    transport = t_applied - t_last
    periods = state_periods(states, first_stop)  # > 1 if the box dropped states on the way
    figures = (
        f"stop decided {1e3 * delay:.0f} ms after the command applied (slave ticks at most "
        f"{1e3 * late:.1f} ms apart; delivery took {1e3 * transport:.1f} ms; seen through "
        f"{periods} state period(s))"
    )
    assert delay <= 0.1 + 0.001 + STATE_PERIOD * periods + late, figures
    x0, y0, _ = pose_at(states, t_applied)
    # v: the speed it stops from (it may still accelerate at 0.3 m/s² during the timeout)
    v = max(s.speed[0] for s in states if s.stamp >= t_applied - 0.02)
    rest = obs.last_state()
    travel = math.hypot(rest.pose[0] - x0, rest.pose[1] - y0)
    # in plant time: v while the watchdog runs, then braking at the decel limit (+10 %)
    before = [s for s in states if s.stamp <= t_applied][-1]
    coasting = first_stop.plant_time - before.plant_time
    bound = 1.1 * (v * coasting + v * v / (2 * DECEL))
    assert travel <= bound, (travel, bound, v, figures)
    assert rest.contacts == 0
    return {"delay": delay, "transport": transport, "travel": travel, "bound": bound, "v": v}


def test_one_command_then_silence_stops_in_budget_and_needs_a_new_edge(
    procs, endpoint: str, obs: FaultObserver
) -> None:
    start_slave(procs, endpoint)
    obs.wait_for(lambda: bool(obs.states), 20, "slave state")
    m = FakeMaster(endpoint)
    try:
        for attempt in range(1, 4):
            last = m.drive_until(obs, FORWARD, lambda: obs.last_state().speed[0] >= 0.4)
            t_last = m.last_put
            obs.wait_until(t_last + 3.0)  # 3 s of silence
            try:
                got = assert_stops_in_budget(obs, t_last, last.seq, "cmd_timeout")
                break
            except DeliveryStalledError as exc:
                if attempt == 3:
                    raise
                print(f"silence {attempt}: {exc}; again")
        print(
            f"silence: stop decided {1e3 * got['delay']:.0f} ms after the last cmd "
            f"(delivered in {1e3 * got['transport']:.1f} ms); "
            f"travel {got['travel']:.3f} m ≤ {got['bound']:.3f} m at v {got['v']:.2f} m/s"
        )
        with obs.cond:
            after = [f for _, f in obs.feedback if f.stamp > t_last + 0.2]  # the slave's stamps
        # it echoes the last command until control is released (1 s), then none (−1) ...
        assert after and {f.cmd_seq for f in after} <= {last.seq, -1}
        assert after[0].cmd_seq == last.seq
        assert all(f.force == (0.0, 0.0) for f in after)  # ... and tells the master force 0
        # commands resume with the deadman still held: no auto-resume ...
        t_back = time.monotonic()
        m.send_for(1.0, True, FORWARD)
        late = obs.states_since(t_back + 0.1)
        assert late and all(s.speed[0] < 1e-3 for s in late)
        assert late[-1].stop_reason == "needs_enable_edge"
        # ... until a fresh edge (drive_until: a release, then enable true)
        m.drive_until(obs, FORWARD, lambda: obs.last_state().speed[0] > 0.1, 10.0)
    finally:
        m.close()


def repress_script(path: Path, release_at: float, y: float, then: float) -> Path:
    """Deadman released at start, held (stylus at ``y``) from :data:`FIRST_PRESS_S` to
    ``release_at`` [s], released 0.5 s, then pressed again (the new edge) for ``then`` [s]."""
    return script(
        path,
        [
            (FIRST_PRESS_S, 0, 0, False),
            (release_at - FIRST_PRESS_S, 0.0, y, True),
            (0.5, 0, 0, False),
            (then, 0.0, y, True),
        ],
    )


def assert_held_without_edge(
    obs: FaultObserver, t_cmds: float, t_still: float, t_end: float
) -> None:
    """Deadman still held but no new edge: the master's commands after ``t_cmds`` say enable
    false and the robot is at rest from ``t_still`` to ``t_end`` [s, monotonic]."""
    obs.wait_until(t_end)
    with obs.cond:  # by the master's own send stamps: under load the observer hears them late
        cmds = [c for _, c in obs.cmds if t_cmds < c.stamp < t_end]
    assert cmds and not any(c.enable for c in cmds)
    still = [s for s in obs.states_since(t_still) if s.stamp < t_end]
    assert still and all(s.speed[0] < 1e-3 for s in still)


def test_link_cut_for_2_s_mid_motion_stops_and_does_not_resume_without_an_edge(
    procs, endpoint: str, obs: FaultObserver, tmp_path: Path
) -> None:
    start_slave(procs, endpoint)
    obs.wait_for(lambda: bool(obs.states), 20, "slave state")
    # the master's shim cuts its link both ways from 8 s to 10 s after its loop starts (the
    # robot drives from about 1 s; a busy box may take seconds more to link the two and this
    # observer to the master); the scripted hand keeps the deadman held until 14 s, then
    # releases and presses again
    path = repress_script(tmp_path / "cut.toml", 14.0, 0.6, 6.0)
    t_start = time.monotonic()
    start_master(procs, endpoint, path, obs, "--outage", "8,2")

    def gap_since(t: float) -> float:
        """Longest silence on cmd after t [s], by the master's own send stamps: the arrival
        times at this observer hid the outage once, its callback running > 2 s behind on a
        loaded box (the backlog filled the silence)."""
        with obs.cond:
            ts = [c.stamp for _, c in obs.cmds if c.stamp > t]
        return max((b - a for a, b in itertools.pairwise(ts)), default=0.0)

    obs.wait_for(lambda: obs.last_state().speed[0] > 0.2, 20, "driving")
    t_drive = time.monotonic()
    try:
        obs.wait_for(lambda: gap_since(t_start) > 1.5, 30, "the cut, and the link back")
    except AssertionError as exc:
        with obs.cond:
            n = len(obs.cmds)
        raise AssertionError(
            f"{exc}: this observer heard {n} of the master's commands, longest gap "
            f"{gap_since(t_start):.3f} s"
        ) from None
    assert gap_since(t_drive) > 1.5, (
        f"the robot drove only {t_drive - t_start:.1f} s after the master started, after its "
        "link was cut: nothing to stop"
    )
    with obs.cond:
        sent = [(c.stamp, c.seq) for _, c in obs.cmds if c.stamp > t_drive]
    # the gap in the master's own send stamps is its scheduled outage, by its own clock
    ts = [t0 for t0, _ in sent]
    i = max(range(1, len(ts)), key=lambda k: ts[k] - ts[k - 1])
    t_cut, t_back = ts[i - 1], ts[i]
    late = longest_gap(ts[: i - 1] + ts[i:])  # the master's own loop around the outage
    assert 2.0 - 0.002 <= t_back - t_cut <= 2.0 + 0.002 + late, (t_back - t_cut, late)
    got = assert_stops_in_budget(obs, t_cut, sent[i - 1][1], "cmd_timeout")
    print(
        f"cut: stop {1e3 * got['delay']:.0f} ms after the last cmd; travel "
        f"{got['travel']:.3f} m ≤ {got['bound']:.3f} m at v {got['v']:.2f} m/s"
    )
    # the master saw the link go down (link_timeout 0.25 s) and zeroed the force; it is not
    # engaged after it (statuses stamped by the master, 0.2 s after its link timeout)
    during = [s for s in obs.status_since(t_cut + 0.45) if s.stamp < t_back - 0.05]
    assert during and all(not s.link_up and not s.engaged for s in during)
    assert all(s.force == (0.0, 0.0, 0.0) for s in during)
    # link back, deadman still held: commands say enable false and nothing moves for 3 s
    assert_held_without_edge(obs, t_back + 0.05, t_back, t_back + 3.0)
    # the fresh press (release at 10 s, press at 10.5 s) drives again
    obs.wait_for(lambda: obs.last_state().speed[0] > 0.1, 15, "driving after the new edge")
    assert obs.last_state().contacts == 0


def test_delayed_reordered_duplicated_and_replayed_commands_never_apply_twice_or_backward(
    procs, endpoint: str, obs: FaultObserver
) -> None:
    start_slave(procs, endpoint)
    obs.wait_for(lambda: bool(obs.states), 20, "slave state")
    m = FakeMaster(endpoint)
    try:
        m.engage(obs)
        seq0 = m.seq  # the command in force when the mix starts
        obs.wait_for(lambda: obs.feedback[-1][1].cmd_seq == seq0, 20, "engage echoed")
        t_echo = time.monotonic()
        obs.wait_for(lambda: obs.last_state().stamp > t_echo, 20, "a state after the echo")
        before = obs.last_state().rejects
        t0 = time.monotonic()
        rng = np.random.default_rng(7)
        history: list[bytes] = []  # every payload sent, for replays
        sent: list[int] = []  # seq of each put, in order (one TCP session: arrival order)
        held: list[tuple[float, bytes, int]] = []  # delayed: (due, payload, seq)

        def put(data: bytes, seq: int) -> None:
            m.put(data)
            sent.append(seq)

        for _ in range(1500):
            cmd = m.make(True, FORWARD)
            data = codec_encode(cmd)
            history.append(data)
            r = rng.random()
            if r < 0.1:  # delayed by 20–200 ms: arrives after newer ones
                held.append((time.monotonic() + rng.uniform(0.02, 0.2), data, cmd.seq))
            elif r < 0.2:  # reordered: the next one overtakes it
                nxt = m.make(True, FORWARD)
                history.append(codec_encode(nxt))
                put(history[-1], nxt.seq)
                put(data, cmd.seq)
            elif r < 0.3:  # duplicated
                put(data, cmd.seq)
                put(data, cmd.seq)
            else:
                put(data, cmd.seq)
            if rng.random() < 0.05:  # a replay of an old capture
                k = int(rng.integers(0, len(history)))
                put(history[k], seq_of(history[k]))
            now = time.monotonic()
            for item in [h for h in held if h[0] <= now]:
                held.remove(item)
                put(item[1], item[2])
            time.sleep(0.002)
        for _, data, seq in held:
            put(data, seq)
        final = m.make(True, FORWARD)  # newest by seq and by arrival: it must be in force
        put(codec_encode(final), final.seq)
        expected_stale = 0
        newest = -1
        for seq in sent:
            if seq <= newest:
                expected_stale += 1
            newest = max(newest, seq)
        obs.wait_for(lambda: obs.last_state().stamp > m.last_put + 0.05, 20, "a state after")
        after = obs.last_state().rejects
        stale = after.get("stale_seq", 0) - before.get("stale_seq", 0)
        superseded = after.get("superseded", 0) - before.get("superseded", 0)
        with obs.cond:
            fbs = sorted((f for _, f in obs.feedback if f.stamp > t0), key=lambda f: f.seq)
        # a feedback lost on a loaded box can hide one applied command: allow one per gap
        lost = int(np.sum(np.diff([f.seq for f in fbs]) - 1))
        echoes = [f.cmd_seq for f in fbs]
        assert all(b >= a for a, b in itertools.pairwise(echoes))  # never backward
        assert echoes[-1] == newest == final.seq  # the newest one is the one in force
        # Every put is accounted for exactly once: applied (echoed in its tick's feedback),
        # rejected stale (it was the newest of its tick but not newer than one applied), or
        # superseded unread (a newer one arrived in the same tick). Anything applied twice
        # or backward would break the sum.
        applied = {e for e in echoes if e > seq0}
        counted = len(applied) + stale + superseded
        assert counted <= len(sent) <= counted + lost, (len(applied), stale, superseded, lost)
        assert 0 < stale <= expected_stale
        print(
            f"{len(sent)} puts: {len(applied)} applied, {stale} stale, {superseded} superseded "
            f"({expected_stale} not newer than one sent before; {lost} feedbacks lost)"
        )
    finally:
        m.close()


def codec_encode(cmd: Cmd) -> bytes:
    return codec.encode(cmd)


def seq_of(data: bytes) -> int:
    return int(msgpack.unpackb(data)["seq"])


class ScanLostError(AssertionError):
    """The observer lacks the slave's newest scan: the box dropped the message on its way
    (the slave's publishers DROP when Zenoh's queue is full, a loop must not block), so the
    stop cannot be timed from it."""


def test_frozen_laser_stops_the_robot_within_the_scan_timeout_and_says_why(
    procs, tmp_path: Path
) -> None:
    for attempt in range(3):
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        obs = FaultObserver(endpoint)
        try:
            frozen_laser_stop(procs, endpoint, obs, tmp_path / f"try{attempt}")
            return
        except ScanLostError as exc:
            print(f"attempt {attempt + 1}: {exc}; again with a new pair")
        finally:
            obs.close()
    pytest.fail("the observer lacked the slave's newest scan in 3 runs")


def frozen_laser_stop(  # type: ignore[no-untyped-def]
    procs, endpoint: str, obs: FaultObserver, tmp_path: Path
) -> None:
    # frozen 3 s after the robot first drives (the slave counts from then, so a master slow
    # to come up on a busy box still finds the robot up to speed when the laser stops)
    tmp_path.mkdir()
    slave = start_slave(procs, endpoint, "--inject-fault", "laser-freeze@3")
    obs.wait_for(lambda: bool(obs.states), 20, "slave state")
    path = drive_script(tmp_path / "drive.toml", 30.0, 0.0, 0.5)
    master = start_master(procs, endpoint, path, obs)
    obs.wait_for(
        lambda: obs.last_state().stop_reason == "scan_stale" and obs.last_state().speed[0] < 1e-3,
        20,
        "stopped for a stale scan",
    )
    # the slave's warning names its newest scan: the stop is timed from that one's stamp
    said = re.search(r"scan stale .*the newest, scan (\d+), is ([\d.]+) s old", slave.output())
    assert said is not None, slave.output()[-2000:]
    newest, age = int(said[1]), float(said[2])
    with obs.cond:
        scans = {sc.seq: sc.stamp for _, sc in obs.scans}
        states = [s for _, s in obs.states]
    if newest not in scans:
        master.stop()
        slave.stop()
        raise ScanLostError(
            f"scan {newest} never arrived (the last that did: {max(scans, default=None)})"
        )
    t_scan = scans[newest]
    was = [s for s in states if s.stamp <= t_scan]
    assert was[-1].mode == "driving" and was[-1].speed[0] > 0.2  # it was driving then
    first = next(s for s in states if s.stamp > t_scan and s.mode != "driving")
    assert first.stop_reason == "scan_stale"
    delay = first.stamp - t_scan
    # stale after scan_timeout = 0.5 s, seen through the 20 ms state period (one more for each
    # state between the last driving one and the first stopped one that did not arrive), plus
    # how late the slave's own ticks ran meanwhile (its feedback stamps)
    with obs.cond:
        ticks = [f.stamp for _, f in obs.feedback if t_scan <= f.stamp <= first.stamp]
    late = longest_gap(ticks)
    periods = state_periods(states, first)
    bound = 0.5 + 0.001 + STATE_PERIOD * periods + late
    figures = (
        f"delay {delay:.4f} s, bound {bound:.4f} s ({periods} state periods, ticks up to "
        f"{late:.4f} s apart); the slave's own age of the scan {age:.3f} s"
    )
    assert 0.5 - 0.001 <= delay <= bound, figures
    # the slave decided at its first tick past the timeout (its log rounds to 1 ms)
    assert 0.5 - 0.0005 <= age <= 0.5 + 0.0005 + late, figures
    print(f"laser frozen: stop decided {1e3 * delay:.0f} ms after the last scan ({figures})")
    t_stop = time.monotonic()
    obs.wait_until(t_stop + 1.0)  # commands keep coming, deadman held: it stays stopped
    tail = obs.states_since(t_stop)
    assert tail and all(s.speed[0] < 1e-3 and s.stop_reason == "scan_stale" for s in tail)
    assert obs.last_state().contacts == 0
    assert "fault injected: laser frozen" in slave.output()


def overrun_rate(obs: FaultObserver, seconds: float) -> float:
    """Share of the slave's ticks that overran over the next ``seconds`` (printed beside a
    fault's, never asserted: how late a loop runs is the box's, bench/ measures it)."""
    t0, s0 = time.monotonic(), obs.last_state()
    obs.wait_until(t0 + seconds)
    s1 = obs.last_state()
    return (s1.overruns - s0.overruns) / ((s1.stamp - s0.stamp) * 1000.0)


def test_a_10_khz_command_flood_keeps_the_loop_and_only_the_newest_command_acts(
    procs, endpoint: str, obs: FaultObserver
) -> None:
    start_slave(procs, endpoint)
    obs.wait_for(lambda: bool(obs.states), 20, "slave state")
    base = overrun_rate(obs, 1.0)
    # The sender must not take the slave's CPU on a 2-core box: with express puts it took a
    # core and the slave measured 11.4 % late ticks in CI. Batched puts (FakeMaster) still
    # deliver every command as its own sample (checked below).
    m = FakeMaster(endpoint, express=False)
    try:
        # The deadman edge's "on" half is the flood itself: a pause between an engage and the
        # flood longer than the slave's 100 ms command timeout stops the robot, which then
        # waits for a new edge (a CI run saw v = 0 all through the flood that way).
        m.release(obs)
        s0 = obs.last_state()
        t0 = time.monotonic()
        n = rearms = 0
        gap, last = 0.0, t0
        # A CI run saw this sender pause 146 ms (the test process also decodes the 1 kHz
        # feedback): past the slave's 100 ms command timeout the robot rightly stops and waits
        # for a new edge. So no GC pauses while flooding, and a pause of half the timeout is
        # followed by 10 ms of deadman-off commands at 1 kHz, the edge's "off" half (the
        # supervisor needs one in each of two ticks; within a tick the newest command wins),
        # counted and printed.
        gc.disable()
        try:
            while time.monotonic() - t0 < 3.0:  # 10 kHz, paced by the clock
                if time.monotonic() - last > 0.05:
                    m.send_for(0.01, False, rate=1000.0)
                    rearms += 1
                due = int((time.monotonic() - t0) * 10_000)
                while n < due:
                    m.put(m.make(True, FORWARD))
                    n += 1
                gap, last = max(gap, m.last_put - last), m.last_put
                time.sleep(0.0005)
        finally:
            gc.enable()
        t_end = time.monotonic()
        rate = n / (t_end - t0)
        last_seq = m.seq
        obs.wait_for(lambda: obs.feedback[-1][1].cmd_seq == last_seq, 20, "newest echoed")
        s1 = obs.last_state()
        flood = (s1.overruns - s0.overruns) / ((s1.stamp - s0.stamp) * 1000.0)
        with obs.cond:
            echoes = [f.cmd_seq for _, f in obs.feedback if t0 + 0.5 < f.stamp < t0 + 2.5]
        steps = np.diff(np.unique(echoes))
        ticks = 1000.0 * (s1.plant_time - s0.plant_time)
        per_tick = n / max(ticks, 1.0)
        print(
            f"flood {rate:.0f} cmd/s, {per_tick:.1f} a slave tick ({rearms} re-arms after a "
            f"pause, longest {gap:.3f} s): "
            f"overruns {100 * base:.1f} % idle, {100 * flood:.1f} % "
            f"flooded; echoed seq advances {steps.mean():.1f} per change"
        )
        # The sender aims at 10 kHz; a loaded box slows it, and the test is about what the
        # slave does with whatever flood arrives: several commands per slave tick.
        assert per_tick >= 2.0, f"{n} commands over {ticks:.0f} slave ticks: no flood"
        # the loop went on: its plant clock kept up with its wall clock through the flood
        assert s1.plant_time - s0.plant_time > 0.5 * (s1.stamp - s0.stamp)
        # the slave drains every arrival each tick and applies only the newest (the older
        # ones are superseded unread): the echoed seq moves ahead by about the commands per
        # tick at a time, never back
        assert steps.min() >= 1 and steps.mean() >= 0.5 * per_tick, (steps.mean(), per_tick)
        assert all(b >= a for a, b in itertools.pairwise(echoes))
        assert not {"stale_seq", "foreign_session"} & set(s1.rejects)
        # and the flood really reached it, one sample per command (not coalesced on the way):
        # at ≈ 10 per tick most of them are superseded by a newer one of the same tick
        superseded = s1.rejects.get("superseded", 0) - s0.rejects.get("superseded", 0)
        assert superseded >= 0.5 * n, f"{superseded} of {n} commands superseded"
        # and it drove meanwhile. Judged on the states of the flood itself: by the time the
        # test has seen the newest seq echoed the robot may have stopped (100 ms without a
        # command), as a CI run saw (v = 0 in the state at hand, the test's feedback callbacks
        # behind its state ones after the flood).
        flooded = [st for st in obs.states_since(t0 + 0.5) if st.stamp <= t_end]
        modes = sorted({(st.mode, st.stop_reason) for st in flooded})
        assert flooded and max(st.speed[0] for st in flooded) > 0.2, (
            f"no drive in the flood: modes {modes}, longest pause between puts {gap:.3f} s, "
            f"{rearms} re-arms"
        )
    finally:
        m.close()


def test_2_mb_and_100_mb_cmd_payloads_are_dropped_without_a_memory_spike(
    procs, endpoint: str, obs: FaultObserver, tmp_path: Path
) -> None:
    slave = start_slave(procs, endpoint)
    obs.wait_for(lambda: bool(obs.states), 20, "slave state")
    path = drive_script(tmp_path / "slow.toml", 40.0, 0.0, 0.15)
    start_master(procs, endpoint, path, obs)
    obs.wait_for(lambda: obs.last_state().mode == "driving", 20, "driving")
    base = overrun_rate(obs, 2.0)
    rss0, hwm0 = rss_kib(slave.p.pid), rss_kib(slave.p.pid, "VmHWM")
    s0 = obs.last_state()
    # a stranger with zenoh's defaults: shared memory on, so a put over 3 KiB would make the
    # slave map its 16 MiB pool if the slave accepted shared memory (it does not: TUNING)
    attacker = zenoh.open(stranger_config(endpoint))
    pub = attacker.declare_publisher(Keys().cmd, congestion_control=zenoh.CongestionControl.BLOCK)
    t_attack = time.monotonic()
    for size in (2_000_000, 100_000_000):
        blob = b"\x00" * size
        pub.put(blob)
        del blob
    pub.put(b"\x00" * 100_000)  # under the transport limit: the explicit check counts it
    obs.wait_for(lambda: obs.last_state().rejects.get("too_large", 0) >= 1, 20, "too_large counted")
    t_done = time.monotonic()
    s1 = obs.last_state()
    rss1, hwm1 = rss_kib(slave.p.pid), rss_kib(slave.p.pid, "VmHWM")
    shm = shm_mappings(slave.p.pid)
    pub.undeclare()
    attacker.close()
    attack = (s1.overruns - s0.overruns) / ((s1.stamp - s0.stamp) * 1000.0)
    print(
        f"2 MB + 100 MB on cmd: slave RSS {rss0 / 1024:.1f} -> {rss1 / 1024:.1f} MiB, peak "
        f"{hwm0 / 1024:.1f} -> {hwm1 / 1024:.1f} MiB; overruns {100 * base:.1f} % before, "
        f"{100 * attack:.1f} % during; took {t_done - t_attack:.2f} s"
    )
    assert s1.rejects.get("too_large", 0) == 1  # the big two never reached decoding
    assert not shm, f"the slave mapped a stranger's shared memory: {shm}"
    assert hwm1 - hwm0 < 20 * 1024  # no spike: far below the 2 MB + 100 MB sent
    # The loop kept publishing (zenoh reads the 100 MB off the socket before it drops it, which
    # costs CPU: how much is the box's, printed above) and the legitimate master kept control
    # all along
    during = [s for s in obs.states_since(t_attack) if s.stamp < t_done]
    gap = longest_gap([s.stamp for s in during])
    print(f"longest gap between states in the attack: {gap:.3f} s")
    assert during and {s.controller for s in during} == {s0.controller} and s0.controller
    # ... and its commands still arrive: the echoed seq reaches one sent after the attack
    obs.wait_for(lambda: bool(obs.status_since(t_done)), 20, "master status")
    sent_after = obs.status_since(t_done)[0].echo_seq
    obs.wait_for(lambda: obs.status[-1][1].echo_seq > sent_after + 500, 20, "end-to-end delivery")
    assert obs.last_state().mode == "driving"


def bad_feedback(fake: FakeSlave, kind: int) -> bytes:
    """A feedback payload with NaN, ∞ or 1e9 N in its force (msgpack carries them fine)."""
    obj = msgpack.unpackb(fake.feedback((20.0, 0.0)))
    obj["force"] = [(math.nan, math.inf, 1e9)[kind % 3], 0.0]
    return msgpack.packb(obj)


def assert_force_path_bounds(statuses: list[MasterStatus]) -> None:
    """Every tick: |F| ≤ 3.3 N, finite, |ΔF| ≤ the impulse limit (window maxima of the status)."""
    assert statuses
    for s in statuses:
        assert all(math.isfinite(c) for c in s.force), s
        assert s.force_peak <= RENDER.max_force + 1e-9, s
        assert s.force_step <= RENDER.max_step + 1e-9, s


def ramp_times(statuses: list[MasterStatus], t0: float, full: float) -> tuple[float, float]:
    """Seconds after ``t0`` at which |F| first reached 20 % and 90 % of ``full``."""

    def first(frac: float) -> float:
        return next(s.stamp for s in statuses if s.stamp > t0 and norm(s.force) >= frac * full) - t0

    return first(0.2), first(0.9)


def assert_ramped(r20: float, r90: float) -> None:
    """The force came in over ~1 s (``engage_ramp``), not as a step.

    The 20 → 90 % span is judged, not the 20 % time alone: ``t0`` is the first status seen
    after the event, and a status can be stamped up to a loop stall after it (CI once saw the
    20 % point 99.9 ms after the first engaged status). An ideal ramp spans 0.7 s; a step spans
    one status period (20 ms); the bound leaves 0.3 s for stalls and status granularity.
    """
    assert r90 - r20 >= 0.4 and r90 >= 0.7, (r20, r90)


def norm(v: tuple[float, float, float]) -> float:
    return math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2)


def start_master_on_fake_slave(  # type: ignore[no-untyped-def]
    procs, endpoint: str, tmp_path: Path, obs: FaultObserver, *extra: str, config: str = ""
) -> Proc:
    # link_timeout 2 s: the 0.5 s of rejected feedback below fades the force (stale) without
    # dropping the link, so the re-ramp after it is seen without a new deadman edge
    cfg = tmp_path / "master.toml"
    cfg.write_text("link_timeout = 2.0\n" + config)
    # --no-passivity: the fake slave books no channel energy (its counter stays 0), so the
    # master's channel controller would rightly damp away every force that moves the stylus;
    # these tests are about the renderer's bounds, the passivity layer has its own
    path = drive_script(tmp_path / "hold.toml", 40.0, 0.0, 0.0)
    return start_master(procs, endpoint, path, obs, "--config", str(cfg), "--no-passivity", *extra)


def test_any_feedback_keeps_the_device_force_bounded_finite_and_ramped(
    procs, endpoint: str, tmp_path: Path
) -> None:
    fake = FakeSlave(endpoint)
    obs = FaultObserver(endpoint)
    try:
        fake.payload = lambda: fake.feedback((20.0, 0.0))  # 2 N at the device (scale 0.1)
        # This test is about the feedback path. On a slow box the master's loop misses 1.5 ms
        # twice in a row several times a second (56 faults in 5 s seen here), and each such loop
        # fault restarts the ramp, so full force never came; the loop fault has its own test
        # (below) at the default factor.
        start_master_on_fake_slave(procs, endpoint, tmp_path, obs, config="overrun_factor = 6.0\n")
        obs.wait_for(lambda: any(s.engaged for _, s in obs.status), 20, "engaged")
        t_engage = next(s.stamp for _, s in obs.status if s.engaged)
        obs.wait_for(lambda: norm(obs.status[-1][1].force) >= 1.99, 20, "full force")
        r20, r90 = ramp_times([s for _, s in obs.status], t_engage, 2.0)
        assert_ramped(r20, r90)
        # the largest valid force (1e6 N world) is clamped to 3.3 N
        fake.payload = lambda: fake.feedback((1e6, 0.0))
        obs.wait_for(lambda: norm(obs.status[-1][1].force) >= 3.29, 20, "clamped force")
        # NaN, ∞ and 1e9 N: rejected by the codec, so the feedback goes stale and fades
        k = iter(range(10**9))
        t_bad = time.monotonic()
        fake.payload = lambda: bad_feedback(fake, next(k))
        obs.wait_for(
            lambda: (
                obs.status[-1][1].force == (0.0, 0.0, 0.0)
                and {"not_finite", "out_of_range"} <= set(obs.status[-1][1].rejects)
            ),
            20,
            "the force faded, the bad feedback counted",
        )
        print(f"faded {obs.status[-1][1].stamp - t_bad:.2f} s after the bad feedback began")
        # good feedback again: the force ramps in from zero
        t_good = time.monotonic()
        fake.payload = lambda: fake.feedback((20.0, 0.0))
        obs.wait_for(lambda: norm(obs.status[-1][1].force) >= 1.99, 20, "force back")
        r20, r90 = ramp_times(obs.status_since(t_good), t_good, 2.0)
        assert_ramped(r20, r90)
        # stale (silence): faded to zero after stale_after + stale_ramp
        t_quiet = time.monotonic()
        fake.payload = lambda: None
        obs.wait_for(lambda: obs.status[-1][1].force == (0.0, 0.0, 0.0), 20, "faded when stale")
        # not before the feedback was stale (the master's clock: its status stamps)
        first_zero = next(s for s in obs.status_since(t_quiet) if s.force == (0.0, 0.0, 0.0))
        assert first_zero.stamp - t_quiet >= RENDER.stale_after, first_zero.stamp - t_quiet
        assert_force_path_bounds([s for _, s in obs.status])
        peak = max(s.force_peak for _, s in obs.status)
        step = max(s.force_step for _, s in obs.status)
        print(
            f"force path: peak {peak:.3f} N, largest step {1e3 * step:.1f} mN/tick; ramp "
            f"20 %/90 % at {r20:.2f}/{r90:.2f} s"
        )
    finally:
        obs.close()
        fake.close()


STALL_AT_S = 4.0
"""When fault 8's injected stall comes, seconds after the master's loop starts."""


def test_a_haptic_loop_overrun_zeroes_the_force_and_raises_a_fault(
    procs, endpoint: str, tmp_path: Path
) -> None:
    fake = FakeSlave(endpoint)
    obs = FaultObserver(endpoint)
    try:
        fake.payload = lambda: fake.feedback((20.0, 0.0))
        # 3 ticks stalled by 5 ms each, STALL_AT_S after the loop starts
        start_master_on_fake_slave(
            procs, endpoint, tmp_path, obs, "--inject-fault", f"master-stall@{STALL_AT_S:g},5"
        )
        obs.wait_for(lambda: any(s.engaged for _, s in obs.status), 20, "engaged")

        def by_seq() -> list[MasterStatus]:  # zenoh may run the callbacks on several threads
            with obs.cond:
                return sorted((s for _, s in obs.status), key=lambda s: s.seq)

        def raised_at(statuses: list[MasterStatus]) -> int | None:
            """The status that raised the stall's loop fault: the first raising one (after
            one that had not), once the stall is due, with the stall's mark of at least two
            overruns more within three statuses (they may straddle two status windows).

            On a slow box natural loop faults come too, up to 4 a second here: the very
            first status may carry one, CI saw one raised 3.1 s in, and one raised 3.9 s in
            with no new overrun at all. The loop started about ``seq`` status periods before
            the first status seen (later if it skipped ticks, so ``due`` errs early, by
            0.5 s)."""
            if not statuses:
                return None
            first = statuses[0]
            due = first.stamp - first.seq / STATUS_RATE + STALL_AT_S - 0.5
            return next(
                (
                    k
                    for k in range(1, len(statuses))
                    if statuses[k].stamp >= due
                    and statuses[k].fault == "loop_overrun"
                    and statuses[k].faults > statuses[k - 1].faults
                    and max(s.overruns for s in statuses[k : k + 3]) >= statuses[k - 1].overruns + 2
                ),
                None,
            )

        obs.wait_for(lambda: raised_at(by_seq()) is not None, 20, "loop fault")
        statuses = by_seq()
        i = raised_at(statuses)
        assert i is not None
        raised = statuses[i]
        t_fault = raised.stamp
        obs.wait_until(t_fault + 1.5)
        after = obs.status_since(t_fault - 0.021)
        # the force went to zero (within max_force / max_step ticks) and then ramped back in;
        # timed by the master's status stamps, plus how late its loop ran meanwhile
        zero = next(s for s in after if s.force_min == 0.0)
        zero_at = zero.stamp - t_fault
        late = longest_gap([s.stamp for s in after if s.stamp <= zero.stamp])
        assert zero_at <= RENDER.max_force / RENDER.max_step / 1000 + STATUS_PERIOD + late, (
            zero_at,
            late,
        )
        # Ramping back in, not latched at zero: 0.05 N of the 2 N comes 25 ms into the 1 s
        # ramp. On a busy box natural overruns of the master's loop raise the fault again and
        # restart the ramp (CI saw faults=6 within 1.5 s, and once not 0.25 s without one in
        # 10 s), so this waits for the ramp to start, not for a level; the whole ramp after a
        # fault is fault 7's test, whose master runs at a 6x factor for that reason.
        t_zero = t_fault + zero_at
        obs.wait_for(
            lambda: any(norm(s.force) > 0.05 for s in obs.status_since(t_zero)), 10, "force back"
        )
        assert_force_path_bounds(statuses + obs.status_since(t_fault - 0.021))
        print(
            f"stall: fault raised, force zero {1e3 * zero_at:.0f} ms later, overruns "
            f"{raised.overruns}"
        )
    finally:
        obs.close()
        fake.close()


def test_a_slave_watchdog_stop_disengages_the_master_until_a_new_press(
    procs, endpoint: str, obs: FaultObserver, tmp_path: Path
) -> None:
    start_slave(procs, endpoint)
    obs.wait_for(lambda: bool(obs.states), 20, "slave state")
    # deadman held 0.3-12 s, released 0.5 s, pressed again; the master's loop stalls at 5 s
    # (3 ticks of 120 ms: gaps over the slave's 100 ms command watchdog)
    path = repress_script(tmp_path / "stall.toml", 12.0, 0.3, 10.0)
    master = start_master(procs, endpoint, path, obs, "--inject-fault", "master-stall@5,120")
    obs.wait_for(lambda: obs.last_state().mode == "driving", 20, "driving")
    obs.wait_for(lambda: obs.last_state().stop_reason == "cmd_timeout", 15, "cmd watchdog")
    t_stop = next(s.stamp for s in obs.states_since(0.0) if s.stop_reason == "cmd_timeout")
    # the master sees the stop and disengages, the stylus button still held
    obs.wait_for(
        lambda: any(not s.engaged for s in obs.status_since(t_stop)), 20, "master disengaged"
    )
    t_dis = next(s.stamp for s in obs.status_since(t_stop) if not s.engaged)
    print(f"the master disengaged {1e3 * (t_dis - t_stop):.0f} ms after the slave's stop")
    assert_held_without_edge(obs, t_dis + 0.05, t_stop + 1.0, t_stop + 4.0)
    statuses = [s for s in obs.status_since(t_dis) if s.stamp < t_stop + 4.0]
    assert statuses and all(s.link_up and not s.engaged for s in statuses)
    quiet = [s for s in obs.states_since(t_stop + 1.0) if s.stamp < t_stop + 4.0]
    assert all(s.mode != "driving" for s in quiet)
    # the operator is told the slave stopped it, with the reason in the newest state the
    # master read: cmd_timeout, or needs_enable_edge when the master's loop was still
    # stalled as that state went by (the stall's next command came without an edge; seen
    # under load, 2026-12-24) — both this watchdog stop, both published by the slave
    told = re.findall(r"the slave stopped the robot \((\w+)\)", master.output())
    published = {s.stop_reason for s in obs.states_since(t_stop - 0.001)}
    assert told and told[0] in {"cmd_timeout", "needs_enable_edge"} & published, (told, published)
    # the script's release (12 s) and press (12.5 s) drive again
    obs.wait_for(lambda: obs.last_state().speed[0] > 0.1, 15, "driving after the new press")
    assert obs.last_state().contacts == 0


def restart_script(tmp_path: Path) -> Path:
    """Deadman held to 24 s, released 0.5 s, pressed again (the new edge) to 42.5 s.

    The new edge must come after the restarted peer is up: with both cores busy a slave
    took until ~25 s of wall time after the master's start to come back, past a press at
    16.5 s of script time (ci-under-load, 2026-12-23)."""
    return repress_script(tmp_path / "restart.toml", 24.0, 0.4, 18.0)


def assert_restart_outcome(
    obs: FaultObserver, t_down: float, echo_before: int, master: Proc, via_router: bool = False
) -> None:
    """After the peer went down at ``t_down``: link down and force 0 on the master; back up,
    nothing moves until the new edge; then it drives and the echoed stamps prove delivery."""
    if via_router:  # the status cannot reach us while the router is down: read the log
        deadline = time.monotonic() + 5
        while "slave p3dx down" not in master.output():
            assert time.monotonic() < deadline + 15, master.output()[-2000:]
            time.sleep(0.05)
    else:
        obs.wait_for(lambda: not obs.status[-1][1].link_up, 20, "master sees the link down")
        with obs.cond:
            down = next(s for _, s in obs.status if s.stamp > t_down and not s.link_up)
            stamps = [s.stamp for _, s in obs.status if t_down - 0.1 <= s.stamp <= down.stamp]
        # within link_timeout (0.25 s; the slave's token DELETE is sooner) of the kill, plus the
        # status period and how late the master's loop ran meanwhile (its status stamps), plus
        # 0.1 s for the last feedback, sent before the kill, to have reached the master
        late = longest_gap(stamps)
        assert down.stamp - t_down <= 0.25 + STATUS_PERIOD + late + 0.1, (down.stamp - t_down, late)
        # the force drains at the impulse limit (≤ 66 ms of the master's ticks)
        obs.wait_for(
            lambda: obs.status[-1][1].force == (0.0, 0.0, 0.0) and not obs.status[-1][1].engaged,
            20,
            "force zero and disengaged",
        )
    obs.wait_for(
        lambda: obs.status[-1][0] > t_down + 0.5 and obs.status[-1][1].link_up, 20, "link back up"
    )
    t_up = time.monotonic()
    since = obs.status_since(t_down)
    if not via_router:
        since = since[next(i for i, s in enumerate(since) if not s.link_up) :]
    first_back = next(s for s in since if s.link_up)
    assert first_back.force == (0.0, 0.0, 0.0) and not first_back.engaged
    # up again but the deadman still held: not engaged, enable false on the wire, at rest
    # (wait for a state of the new peer, and for a status and a cmd sent after t_up)
    obs.wait_for(
        lambda: (
            bool(obs.states_since(t_up))
            and bool(obs.status_since(t_up))
            and any(c.stamp > t_up for _, c in obs.cmds)
        ),
        10,
        "state of the new peer, master status and cmd after it",
    )
    with obs.cond:
        statuses = [s for _, s in obs.status if s.stamp > t_up]
        cmds = [c for _, c in obs.cmds if c.stamp > t_up]  # the master's stamps, not arrivals
    assert statuses and not any(s.engaged for s in statuses)
    assert cmds and not any(c.enable for c in cmds)
    assert all(s.speed[0] < 1e-3 for s in obs.states_since(t_up))
    # the new edge (script: released at 24 s, pressed at 24.5 s) drives again. The script
    # runs in the master's loop ticks: a CI box ran that loop at 610-790 Hz, which put the
    # press ~24 s of wall time after the master's start, past a 20 s wait begun at t_up
    obs.wait_for(lambda: obs.last_state().speed[0] > 0.1, 45, "driving after the new edge")
    assert any(s.engaged for s in obs.status_since(t_up))
    # delivery end to end: the echoed cmd seq moves past what was echoed before the restart,
    # with round trips measured from the echoed stamps
    last = obs.status[-1][1]
    assert last.echo_seq > echo_before and 0.0 < last.rtt_ms
    assert obs.last_state().contacts == 0


def test_slave_restart_during_motion_needs_a_new_edge_and_shows_delivery(
    procs, endpoint: str, obs: FaultObserver, tmp_path: Path
) -> None:
    slave = start_slave(procs, endpoint)
    obs.wait_for(lambda: bool(obs.states), 20, "slave state")
    master = start_master(procs, endpoint, restart_script(tmp_path), obs)
    obs.wait_for(lambda: obs.last_state().speed[0] > 0.2, 20, "driving")
    echo_before = obs.status[-1][1].echo_seq
    slave.signal(signal.SIGKILL)
    t_down = time.monotonic()
    slave.wait(5)
    start_slave(procs, endpoint)
    assert_restart_outcome(obs, t_down, echo_before, master)


def test_router_restart_during_motion_needs_a_new_edge_and_shows_delivery(
    procs, tmp_path: Path
) -> None:
    from tests.integration.test_router import wait_output

    def start_router() -> Proc:
        router = procs("router", "--listen", router_ep, name="router")
        wait_output(router, "listening on", 30)
        return router

    router_ep = f"tcp/127.0.0.1:{free_port()}"
    router = start_router()
    client = ("--mode", "client", "--connect", router_ep)
    procs("slave", "--world", "office", "--pose", OPEN_ROOM, *client, name="slave")
    obs = FaultObserver(router_ep)
    try:
        # through the router, the observer hears the master's cmd and status without help
        obs.watch_master(router_ep)
        path = restart_script(tmp_path)
        master = procs("master", "--device", "sim", "--script", str(path), *client, name="master")
        obs.wait_for(lambda: bool(obs.states) and obs.last_state().speed[0] > 0.2, 30, "driving")
        obs.wait_for(lambda: bool(obs.status), 20, "master status")
        echo_before = obs.status[-1][1].echo_seq
        router.signal(signal.SIGKILL)
        t_down = time.monotonic()
        router.wait(5)
        start_router()
        assert_restart_outcome(obs, t_down, echo_before, master, via_router=True)
    finally:
        obs.close()


def has_state(o: FaultObserver) -> bool:
    return bool(o.states)


def pair_driving(o: FaultObserver) -> bool:
    return (
        bool(o.states)
        and o.last_state().mode == "driving"
        and bool(o.status)
        and o.status[-1][1].engaged
    )


def stop_sent(o: FaultObserver) -> bool:
    return bool(o.cmds) and not o.cmds[-1][1].enable


def slave_shut(o: FaultObserver) -> bool:
    return o.last_state().stop_reason == "shutdown"


@pytest.mark.solo  # its two pairs of daemons are the load: beside other tests, they starve
def test_clean_shutdown_under_load_20_times_exits_fast_and_sends_zero_last(
    procs, tmp_path: Path
) -> None:
    """20 shutdowns of each daemon while driving, two slave+master pairs at a time."""
    path = drive_script(tmp_path / "long.toml", 60.0, 0.0, 0.5)
    exits: list[float] = []
    for round_ in range(10):
        # both slaves start at once, then both masters: the pairs' start-ups overlap
        slaves = []
        for _ in range(2):
            ep = f"tcp/127.0.0.1:{free_port()}"
            slaves.append((ep, start_slave(procs, ep), FaultObserver(ep)))
        try:
            pairs = []
            for k, (ep, slave, obs) in enumerate(slaves):
                # the master's scripted release (0.3 s) must reach a live slave: under load
                # the slave's start-up outlasted it and the held button never made an edge
                obs.wait_for(functools.partial(has_state, obs), 30, "slave state")
                master = start_master(
                    procs, ep, path, obs, zenoh_file=tmp_path / f"m{round_}-{k}.json5"
                )
                pairs.append((slave, master, obs))
            for _, _, obs in pairs:
                obs.wait_for(functools.partial(pair_driving, obs), 40, "driving")
            for slave, master, obs in pairs:
                for proc in (master, slave):
                    proc.signal(signal.SIGTERM)
                    assert proc.wait(timeout=10) == 0, proc.output()[-2000:]
                    # within 2 s by the daemon's own clock (interpreter teardown is the box's)
                    exits.append(shutdown_seconds(proc.output(), "SIGTERM"))
                    assert exits[-1] <= 2.0, proc.output()[-2000:]
                # the last command was enable false with zero velocity, the last status force 0
                obs.wait_for(functools.partial(stop_sent, obs), 20, "last cmd")
                last_cmd = obs.cmds[-1][1]
                assert not last_cmd.enable and last_cmd.vel == (0.0, 0.0)
                assert obs.status[-1][1].force == (0.0, 0.0, 0.0)
                # the slave's last feedback said force 0 and its last state "stopped"
                obs.wait_for(functools.partial(slave_shut, obs), 20, "last state")
                assert obs.feedback[-1][1].force == (0.0, 0.0)
                assert obs.last_state().mode == "stopped"
        finally:
            for _, _, obs in slaves:
                obs.close()
    print(f"20 + 20 shutdowns: exit p50 {np.median(exits):.2f} s, max {max(exits):.2f} s")


def test_a_loaded_slave_loop_still_brakes_in_wall_time(procs, endpoint: str, obs: FaultObserver):
    """Every tick 1.5 ms slower (a loop at ~400 Hz on a loaded box): the plant takes the steps
    the loop missed (State.catchup_steps), so the robot brakes at its 0.6 m/s² in wall time,
    not 2.5x slower as it did with one plant step per tick (issue 17)."""
    start_slave(procs, endpoint, "--inject-fault", "slow-ticks@0,1.5")
    obs.wait_for(lambda: bool(obs.states), 20, "slave state")
    m = FakeMaster(endpoint)
    try:
        m.drive_until(obs, FORWARD, lambda: obs.last_state().speed[0] >= 0.45, 20.0)
        v = obs.last_state().speed[0]
        t_release = time.monotonic()
        m.start_stream(False, (0.0, 0.0))
        obs.wait_for(
            lambda: (
                any(s.mode != "driving" for s in obs.states_since(t_release))
                and obs.last_state().speed[0] < 1e-3
            ),
            20,
            "robot at rest",
        )
        after = obs.states_since(t_release)
        decided = next(s for s in after if s.mode != "driving")
        stopped = next(s for s in after if s.speed[0] < 1e-3)
        with obs.cond:
            ticks = [f.stamp for _, f in obs.feedback if decided.stamp <= f.stamp <= stopped.stamp]
        late = longest_gap(ticks)
        wall = stopped.stamp - decided.stamp
        plant = stopped.plant_time - decided.plant_time
        figures = (
            f"braking from {v:.2f} m/s: {wall:.3f} s of wall time, {plant:.3f} s of plant time; "
            f"{stopped.catchup_steps} catch-up steps, {len(ticks)} loop ticks, ticks at most "
            f"{1e3 * late:.1f} ms apart"
        )
        print(figures)
        assert stopped.catchup_steps > 0.5 * len(ticks), figures  # the loop really ran late
        assert stopped.lost_steps == 0, figures
        assert abs(wall - plant) <= STATE_PERIOD + 2 * late, figures  # plant kept wall time
        assert wall <= 1.1 * v / DECEL + STATE_PERIOD + late, figures
    finally:
        m.close()
