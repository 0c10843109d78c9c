"""Test doubles for the fault suite: the test process plays the master or the slave over Zenoh.

Both build their messages with the daemons' own builders (``master/messages_out.py``,
``slave/messages_out.py``), so schema changes reach them. Everything binds 127.0.0.1 only.
"""

from __future__ import annotations

import dataclasses
import functools
import threading
import time
from collections.abc import Callable
from pathlib import Path

import zenoh

from common import codec
from common.codec import decode_status
from common.keys import Keys, new_session_id
from common.messages import Cmd, MasterStatus, Scan
from common.zenoh_config import make_config
from master.mapping import MappedCommand
from master.messages_out import cmd_msg
from slave.sim import Command, SimParams, SimRobot, Tick
from slave.supervisor import SafetyParams
from tests.integration.conftest import Observer, free_port

DECEL = 0.6  # m/s², p3dx
OPEN_ROOM = "5.5,1.5,90"  # office.map: 8 m of open room ahead (+Y)
FORWARD = (0.0, 0.5)  # world m/s along +Y, the open room's free direction


FIRST_PRESS_S = 0.5
"""Script time of the first deadman press [s], for every script that drives. The master's
scripted operator starts its clock when the link is first up (master/sim/scripted_device.py), so a
press half a second in is an edge however long the slave took to appear. (Before it did, a
press before link-up was held through it, by design no edge, and 2 s were needed.)"""


def script(path: Path, segments: list[tuple[float, float, float, bool]]) -> Path:
    """An operator script of (duration s, x, y, deadman) segments."""
    text = "novice = false\nseed = 1\n"
    for duration, x, y, deadman in segments:
        text += (
            f"\n[[segments]]\nduration = {duration}\nx = {x}\ny = {y}\n"
            f"deadman = {'true' if deadman else 'false'}\n"
        )
    path.write_text(text)
    return path


def drive_script(path: Path, seconds: float, x: float, y: float) -> Path:
    """Deadman released until :data:`FIRST_PRESS_S`, then held at (``x``, ``y``) for
    ``seconds``."""
    return script(path, [(FIRST_PRESS_S, 0.0, 0.0, False), (seconds, x, y, True)])


def rss_kib(pid: int, field: str = "VmRSS") -> int:
    """``field`` (VmRSS, VmHWM) of process ``pid`` from /proc [KiB]."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise AssertionError(f"no {field} in /proc/{pid}/status")


def stranger_config(endpoint: str) -> zenoh.Config:
    """A peer with zenoh's own defaults (shared memory on, 1 GiB messages) that connects to
    ``endpoint``: what any local process could open, not one of our daemons' configs."""
    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"peer"')
    cfg.insert_json5("listen/endpoints", "[]")
    cfg.insert_json5("connect/endpoints", f'["{endpoint}"]')
    cfg.insert_json5("scouting/multicast/enabled", "false")
    return cfg


def shm_mappings(pid: int) -> list[str]:
    """The zenoh shared-memory segments (``/dev/shm/*.zenoh``) mapped by process ``pid``."""
    lines = Path(f"/proc/{pid}/maps").read_text().splitlines()
    return sorted({line.split()[-1] for line in lines if line.endswith(".zenoh")})


def master_zenoh_config(path: Path, slave_ep: str, observer_ep: str) -> Path:
    """A master json5 config connecting to ``slave_ep`` and to ``observer_ep``, where a
    :class:`FaultObserver` listens for the master's ``cmd`` and status (peers do not forward).

    The master connects to the observer, not the other way round: its session opens with both
    links up, before its loop starts, so the observer hears every command from the first.
    (Connected by the observer, the link to a master still starting up came up to 14 s late
    on a busy box, after a scheduled outage it was to see.)"""
    path.write_text(
        f'{{ mode: "peer", connect: {{ endpoints: ["{slave_ep}", "{observer_ep}"] }}, '
        "listen: { endpoints: [] } }\n"
    )
    return path


class FaultObserver(Observer):
    """Observer that also records scans and, once :meth:`watch_master` connected it to the
    master's own endpoint, the commands it sends and its status."""

    def __init__(self, endpoint: str, robot: str = "p3dx") -> None:
        super().__init__(endpoint, robot)
        self.scans: list[tuple[float, Scan]] = []
        self.cmds: list[tuple[float, Cmd]] = []
        self.status: list[tuple[float, MasterStatus]] = []
        self.subs.append(
            self.session.declare_subscriber(
                self.keys.scan, self.recorder(codec.decode_scan, self.scans)
            )
        )
        self.master_sessions: list[zenoh.Session] = []

    def listen_for_master(self) -> str:
        """Listen on a free loopback port for a master to connect (:func:`master_zenoh_config`)
        and record its commands and status; the endpoint."""
        ep = f"tcp/127.0.0.1:{free_port()}"
        self._watch(zenoh.open(make_config("peer", listen=[ep], connect=[])))
        return ep

    def watch_master(self, master_ep: str) -> None:
        """Connect to ``master_ep`` (a master's or a router's) and record the master's
        commands and status."""
        self._watch(zenoh.open(make_config("peer", listen=[], connect=[master_ep])))

    def _watch(self, ms: zenoh.Session) -> None:
        self.master_sessions.append(ms)
        self.subs += [
            # the fault tests put garbage on cmd too
            ms.declare_subscriber(
                self.keys.cmd, self.recorder(codec.decode_cmd, self.cmds, skip_bad=True)
            ),
            ms.declare_subscriber(
                self.keys.master_status, self.recorder(decode_status, self.status)
            ),
        ]

    def close(self) -> None:
        super().close()
        for ms in self.master_sessions:
            ms.close()

    def states_since(self, t: float) -> list:  # type: ignore[type-arg]
        with self.cond:
            return [s for _, s in self.states if s.stamp > t]

    def status_since(self, t: float) -> list[MasterStatus]:
        with self.cond:
            return [s for _, s in self.status if s.stamp > t]

    def wait_until(self, t: float) -> None:
        """Let time pass until ``t`` (monotonic s): a deliberate silence, not a sync point.
        If a slave is heard, also until its state stamped ``t`` or later has arrived, so what
        was sent by then is here (a busy box delivers late)."""
        heard = bool(self.states)

        def done() -> bool:
            return time.monotonic() >= t and (not heard or self.states[-1][1].stamp >= t)

        self.wait_for(done, t - time.monotonic() + 20.0, f"t = {t} (and a state stamped then)")


BOX_STOPS = ("cmd_timeout", "link_down", "needs_enable_edge")
"""Stops a busy box can cause while a test drives: its sender, or the delivery of its commands,
stalled past the slave's 100 ms watchdog (then ``needs_enable_edge`` until a new edge), or an
ARIA robot's status past the link's 1 s (``link_down``, then a new session)."""


class BoxStops:
    """The first of :data:`BOX_STOPS` in a slave state stamped after this object was made
    ("" while none), read incrementally: each call looks only at the states that arrived
    since the last one. (``drive_until`` asks at every put, 500 times a second, while the
    observer's callback needs the same lock to record the next state: a rescan of every
    state since the test began, each time, grows with the test, under that lock.)"""

    def __init__(self, observer: Observer) -> None:
        self.observer = observer
        with observer.cond:
            self._next = len(observer.states)
        self.since = time.monotonic()  # a state stamped after this arrives after _next
        self.reason = ""

    def __call__(self) -> str:
        if not self.reason:
            with self.observer.cond:
                new = self.observer.states[self._next :]
                self._next += len(new)
            found = (s.stop_reason for _, s in new if s.stamp > self.since)
            self.reason = next((r for r in found if r in BOX_STOPS), "")
        return self.reason


def either(a: Callable[[], object], b: Callable[[], object]) -> Callable[[], bool]:
    return lambda: bool(a()) or bool(b())


class FakeMaster:
    """The test as a master session: its own liveliness token and a ``cmd`` publisher."""

    def __init__(
        self,
        endpoint: str,
        robot: str = "p3dx",
        session_id: str | None = None,
        *,
        express: bool = True,
    ) -> None:
        """``express=False`` lets Zenoh batch a burst of puts into a few writes: about a
        third of the CPU per put of express ones here (``python -m bench.bench_put``)."""
        self.keys = Keys(robot)
        self.session_id = session_id or new_session_id()
        self.session = zenoh.open(make_config("peer", listen=[], connect=[endpoint]))
        self.token = self.session.liveliness().declare_token(
            self.keys.alive_master(self.session_id)
        )
        self.pub = self.session.declare_publisher(
            self.keys.cmd, express=express, congestion_control=zenoh.CongestionControl.BLOCK
        )
        self.seq = 0
        self.last_put = 0.0
        self.max_gap = 0.0
        """Longest time between two puts of the last :meth:`send_for` [s] (a sender stalled
        past the slave's 100 ms watchdog explains a stop the test did not ask for)."""
        self._stream: threading.Thread | None = None
        self._stop = threading.Event()

    def make(
        self, enable: bool, vel: tuple[float, float] = (0.0, 0.0), seq: int | None = None
    ) -> Cmd:
        """The next command (or one with ``seq``), stamped now."""
        if seq is None:
            self.seq += 1
            seq = self.seq
        return cmd_msg(
            seq, time.monotonic(), self.session_id, MappedCommand(enable, 0.3, vel, (0.0, 0.0))
        )

    def put(self, payload: bytes | Cmd) -> None:
        data = codec.encode(payload) if isinstance(payload, Cmd) else payload
        self.pub.put(data)
        self.last_put = time.monotonic()

    def send_for(
        self,
        seconds: float,
        enable: bool,
        vel: tuple[float, float] = (0.0, 0.0),
        rate: float = 500.0,
        until: Callable[[], bool] | None = None,
    ) -> Cmd:
        """Send fresh commands at ``rate`` for ``seconds`` (or until ``until()``); the last."""
        t_end = time.monotonic() + seconds
        k = 0
        t0 = time.monotonic()
        cmd = self.make(enable, vel)
        self.max_gap, previous = 0.0, None
        while True:
            cmd = self.make(enable, vel)
            self.put(cmd)
            if previous is not None:
                self.max_gap = max(self.max_gap, self.last_put - previous)
            previous = self.last_put
            if time.monotonic() >= t_end or (until is not None and until()):
                return cmd
            k += 1
            time.sleep(max(0.0, t0 + k / rate - time.monotonic()))

    def drive_until(
        self,
        observer: Observer,
        vel: tuple[float, float],
        until: Callable[[], bool],
        seconds: float = 15.0,
        attempts: int = 3,
    ) -> Cmd:
        """Engage, then send ``vel`` until ``until()``; the last command sent.

        This sender is the test process and the slave a daemon beside it, both of which a
        busy box can starve: a gap between this test's commands, or in their delivery to the
        slave, longer than the slave's watchdog rightly stops the robot, and only a new edge
        moves it again. Then, and only then (a gap over the watchdog in this sender, or a
        stop of :data:`BOX_STOPS` the slave published meanwhile), the drive starts again with
        a fresh edge (each printed), up to ``attempts`` times; a drive that fails without
        either fails at once."""
        watchdog = SafetyParams().cmd_timeout
        for k in range(1, attempts + 1):
            self.engage(observer)
            stop = BoxStops(observer)
            last = self.send_for(seconds, True, vel, until=either(until, stop))
            if until():
                return last
            if self.max_gap >= watchdog:
                why = f"this test's sender stalled {1e3 * self.max_gap:.0f} ms"
            elif stop():
                why = (
                    f"the slave stopped ({stop()}) with this test's commands at most "
                    f"{1e3 * self.max_gap:.0f} ms apart: their delivery stalled"
                )
            else:
                break
            print(
                f"drive {k}: {why}, over the slave's {1e3 * watchdog:.0f} ms watchdog; "
                "driving again with a new edge"
            )
        st = observer.last_state()
        raise AssertionError(
            f"the robot did not get there in {seconds} s (longest gap between this test's "
            f"commands {1e3 * self.max_gap:.0f} ms); slave: {st.mode} ({st.stop_reason}), "
            f"v {st.speed[0]:.3f} m/s"
        )

    def stream_until(
        self,
        observer: Observer,
        vel: tuple[float, float],
        until: Callable[[], bool],
        what: str,
        seconds: float = 30.0,
        attempts: int = 3,
    ) -> None:
        """Engage, then stream ``vel`` (:meth:`start_stream`, left running) until ``until()``.

        A stop of :data:`BOX_STOPS` meanwhile rightly needs another edge: engaged again
        (printed), up to ``attempts`` times; otherwise, or after the last, fail saying what
        the slave did."""
        for k in range(1, attempts + 1):
            self.engage(observer)
            stop = BoxStops(observer)
            self.start_stream(True, vel)
            try:
                observer.wait_for(either(until, stop), seconds, what)
            except AssertionError as exc:
                st = observer.last_state()
                raise AssertionError(
                    f"{exc}; last state: mode {st.mode}, stop_reason {st.stop_reason}, "
                    f"plant_link {st.plant_link}, speed {st.speed}"
                ) from exc
            if until():
                return
            self.stop_stream()
            print(f"{what}, attempt {k}: stopped by {stop()} (the box); again")
        raise AssertionError(f"{what}: stopped by the box {attempts} times")

    def engage(self, observer: Observer) -> None:
        """The deadman edge: :meth:`release`, then enable true for 50 ms."""
        self.release(observer)
        self.send_for(0.05, True, FORWARD)

    def release(self, observer: Observer, timeout: float = 20.0) -> None:
        """Send enable false until the slave's state shows this session in control and
        stopped by the deadman: the "off" half of an edge, applied.

        Awaited, not timed: the first commands of a new session can go nowhere while Zenoh
        is still telling it about the slave's subscriber. A fixed 0.3 s of releases was all
        lost that way twice in CI on a loaded 2-core box, and the robot never drove."""

        def released() -> bool:
            st = observer.last_state()
            return st.controller == self.session_id and st.stop_reason == "deadman"

        self.send_for(timeout, False, until=released)
        if not released():
            st = observer.last_state()
            raise AssertionError(
                f"the slave applied no release of session {self.session_id} in {timeout} s "
                f"(last state: controller {st.controller!r}, stop_reason {st.stop_reason!r}, "
                f"rejects {st.rejects}; {self.seq} commands sent)"
            )

    def start_stream(self, enable: bool, vel: tuple[float, float], rate: float = 500.0) -> None:
        """Keep sending in a background thread until :meth:`stop_stream`."""
        self._stop.clear()
        self._stream = threading.Thread(
            target=lambda: self.send_for(1e9, enable, vel, rate, until=self._stop.is_set),
            daemon=True,
        )
        self._stream.start()

    def stop_stream(self) -> None:
        self._stop.set()
        if self._stream is not None:
            self._stream.join(timeout=5)

    def close(self) -> None:
        self.stop_stream()
        self.pub.undeclare()
        self.token.undeclare()
        self.session.close()


@functools.cache
def _base_tick() -> Tick:
    from common.world.mapfile import load_map, shipped_maps
    from slave.world import World

    params = SimParams()
    world = World(load_map(shipped_maps()["office"]), params.robot)
    robot = SimRobot(world, params, (5.5, 1.5, 1.5708))
    return robot.step(Command(False, 0.3))


def feedback_tick(force: tuple[float, float]) -> Tick:
    """A real slave Tick (so new fields keep their defaults) carrying ``force`` as F_o."""
    return dataclasses.replace(
        _base_tick(), force_obstacles=force, force_virtual=(0.0, 0.0), enabled=True
    )


class FakeSlave:
    """The test as a slave: listens on ``endpoint``, holds ``alive/slave``, echoes commands.

    A background thread publishes ``feedback`` at 1 kHz; ``payload`` (settable at any time)
    returns the bytes for one tick (None: publish nothing, i.e. stale feedback).
    """

    def __init__(self, endpoint: str, robot: str = "p3dx") -> None:
        self.keys = Keys(robot)
        self.session = zenoh.open(make_config("peer", listen=[endpoint], connect=[]))
        self.token = self.session.liveliness().declare_token(self.keys.alive_slave)
        self.pub = self.session.declare_publisher(self.keys.feedback, express=True)
        self.sub = self.session.declare_subscriber(self.keys.cmd, self._on_cmd)
        self.last_cmd: Cmd | None = None
        self.seq = 0
        self.payload: Callable[[], bytes | None] = lambda: None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _on_cmd(self, sample: zenoh.Sample) -> None:
        self.last_cmd = codec.decode_cmd(sample.payload.to_bytes())

    def feedback(self, force: tuple[float, float]) -> bytes:
        from slave.messages_out import feedback_msg

        self.seq += 1
        fb = feedback_msg(self.seq, time.monotonic(), feedback_tick(force), self.last_cmd)
        return codec.encode(fb)

    def _run(self) -> None:
        t0 = time.monotonic()
        k = 0
        while not self._stop.is_set():
            data = self.payload()
            if data is not None:
                self.pub.put(data)
            k += 1
            time.sleep(max(0.0, t0 + k / 1000.0 - time.monotonic()))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.sub.undeclare()
        self.pub.undeclare()
        self.token.undeclare()
        self.session.close()
