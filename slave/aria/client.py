"""AriaClient: one session with an ARIA robot (a Pioneer, or AMRISim) over one byte stream.

:meth:`AriaClient.connect` runs the whole handshake on the caller's thread — SYNC0-2
(:mod:`slave.aria.handshake`), OPEN, CONFIG and its reply, ENABLE 1, the motion limits
(SETV, SETRV, SETA, SETA < 0, SETRA, SETRA < 0) and the simulator's laser — and returns once
the first SIP arrived, or raises AriaConnectError naming the endpoint by ``deadline``.

Then two threads run: the reader parses every packet into the :class:`~slave.aria.inbox.
Inbox`, which keeps the newest :class:`Status` (with its ``time.monotonic`` receive time),
the newest whole :class:`Scan`, the median SIP period and the counters; the
:class:`~slave.aria.writer.CommandWriter` owns every write. The accessors read one
attribute each and never block: a 1 kHz loop may call :meth:`latest_status` and
:meth:`command` freely. :meth:`close` (also the context manager's exit) sends VEL 0, RVEL 0,
STOP and CLOSE, on every path and once.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from types import TracebackType

from common.rejects import RejectCounter
from slave.aria import commands as c
from slave.aria.endpoint import ByteStream, Endpoint, open_stream, parse_endpoint
from slave.aria.errors import AriaConnectError, AriaError, AriaLinkError
from slave.aria.handshake import handshake
from slave.aria.inbox import Inbox
from slave.aria.laser import Scan
from slave.aria.packet import PacketReader
from slave.aria.params import AriaParams
from slave.aria.replies import Identity, RobotConfig, SimStat
from slave.aria.sip import Status
from slave.aria.writer import CommandWriter, quantise

_log = logging.getLogger("slave.aria")


class AriaClient:
    """A connected session; build it with :meth:`connect`."""

    def __init__(self, stream: ByteStream, endpoint: Endpoint, params: AriaParams) -> None:
        self.endpoint = endpoint
        self.params = params
        self.identity = Identity("", "", "")
        """What the SYNC2 echo named."""
        self.rejects = RejectCounter(f"packet from {endpoint}", logger=_log)
        self._stream = stream
        self._reader = PacketReader(self.rejects)
        self._in = Inbox(self.rejects, params.period_window)
        self._cond = self._in.cond
        self._done = threading.Event()
        self._error: str | None = None
        self._closed = False
        self._close_lock = threading.Lock()
        self._writer = CommandWriter(stream, params, self._fail)
        self._thread = threading.Thread(target=self._read_loop, name="aria-reader", daemon=True)

    @classmethod
    def connect(
        cls,
        endpoint: Endpoint | str,
        params: AriaParams | None = None,
        *,
        deadline: float = 10.0,
        cancel: threading.Event | None = None,
    ) -> AriaClient:
        """Connect and run the handshake within ``deadline`` [s] from now; setting ``cancel``
        aborts it within ``sync_timeout``."""
        ep = parse_endpoint(endpoint) if isinstance(endpoint, str) else endpoint
        p = params if params is not None else AriaParams()
        end = time.monotonic() + deadline
        client = cls(open_stream(ep, max(0.1, deadline), cancel), ep, p)
        try:
            client._start(end, cancel)
        except BaseException:
            client.close()
            raise
        return client

    def _start(self, end: float, cancel: threading.Event | None) -> None:
        p, write = self.params, self._stream.write
        self.identity, rest = handshake(
            self._stream, self.endpoint, self._reader, end, p.sync_timeout, cancel
        )
        for packet in rest:
            self._in.dispatch(packet, time.monotonic())
        self._thread.start()
        try:
            write(c.bare(c.Cmd.OPEN) + c.with_int(c.Cmd.CONFIG, 1))  # as ARIA asks for it
            with self._cond:
                self._cond.wait_for(
                    lambda: self._in.config is not None or self._done.is_set(), p.config_timeout
                )
            if self._in.config is None:
                _log.warning(
                    "%s sent no CONFIG reply within %.1f s", self.endpoint, p.config_timeout
                )
            mm, deg = round(p.max_speed * 1000), round(math.degrees(p.max_turn_rate))
            setup = [
                c.with_int(c.Cmd.ENABLE, 1),
                c.with_int(c.Cmd.SETV, mm),
                c.with_int(c.Cmd.SETRV, deg),
                c.with_int(c.Cmd.SETA, round(p.accel * 1000)),
                c.with_int(c.Cmd.SETA, -round(p.decel * 1000)),
                c.with_int(c.Cmd.SETRA, round(math.degrees(p.turn_accel))),
                c.with_int(c.Cmd.SETRA, -round(math.degrees(p.turn_decel))),
            ]
            if p.sim_laser:
                setup.append(c.sim_lrf_enable(1))
            write(b"".join(setup))
        except AriaLinkError as e:
            raise AriaConnectError(f"{e} while opening the session; is this an ARIA robot?") from e
        with self._cond:
            self._cond.wait_for(
                lambda: self._in.status is not None or self._done.is_set(),
                max(0.0, end - time.monotonic()),
            )
        if self._in.status is None:
            why = self._error or "no SIP arrived after OPEN"
            raise AriaConnectError(
                f"the robot at {self.endpoint} answered SYNC but {why} "
                f"(rejects {self.rejects.snapshot()})"
            )
        self._writer.start()
        ident = self.identity
        _log.info(
            "connected to %s: %s %s %s",
            self.endpoint,
            ident.name,
            ident.robot_class,
            ident.subclass,
        )

    # -- reader thread -------------------------------------------------------------------------

    def _read_loop(self) -> None:
        timeout = self.params.read_timeout
        while not self._done.is_set():
            try:
                data = self._stream.read(timeout)
            except AriaLinkError as e:
                self._fail(str(e))
                return
            if data:
                t = time.monotonic()
                for packet in self._reader.feed(data):
                    self._in.dispatch(packet, t)

    def _notify(self) -> None:
        self._in.notify()

    def _fail(self, why: str) -> None:
        if self._error is None and not self._closed:
            self._error = why
            _log.warning("robot link %s down: %s", self.endpoint, why)
        self._done.set()
        self._notify()

    # -- the caller's side ------------------------------------------------------------------

    @property
    def config(self) -> RobotConfig | None:
        """The newest CONFIG reply, or None if the robot sent none within ``config_timeout``."""
        return self._in.config

    @property
    def alive(self) -> bool:
        """False once the link broke or was closed."""
        return not self._done.is_set()

    @property
    def error(self) -> str | None:
        """Why the link broke (None while alive or after a clean close)."""
        return self._error

    def wait_dead(self, timeout: float) -> bool:
        """Wait up to ``timeout`` [s] for the link to break or close; True if it did."""
        return self._done.wait(timeout)

    def latest_status(self) -> Status | None:
        """The newest SIP's status (None before the first)."""
        return self._in.status

    def latest_scan(self) -> Scan | None:
        """The newest whole laser scan (None before the first)."""
        return self._in.scan

    @property
    def sip_period(self) -> float | None:
        """Median interval between SIP arrivals over the last ``period_window`` [s]."""
        return self._in.period

    def wait_status(self, after_seq: int, timeout: float) -> Status | None:
        """The first status with ``seq`` > ``after_seq`` within ``timeout`` [s], else None."""
        with self._cond:
            self._cond.wait_for(lambda: self._newer(after_seq) or self._done.is_set(), timeout)
        st = self._in.status
        return st if st is not None and st.seq > after_seq else None

    def _newer(self, seq: int) -> bool:
        st = self._in.status
        return st is not None and st.seq > seq

    def wait_scan(self, after: Scan | None, timeout: float) -> Scan | None:
        """The first scan other than ``after`` within ``timeout`` [s], else None."""
        with self._cond:
            self._cond.wait_for(lambda: self._in.scan is not after or self._done.is_set(), timeout)
        return self._in.scan if self._in.scan is not after else None

    def command(self, v: float, w: float) -> None:
        """Drive at ``v`` [m/s] and ``w`` [rad/s, counter-clockwise], clamped to the params'
        limits and rounded to the protocol's mm/s and deg/s; not finite → stop. Never blocks
        on I/O (latest wins; the writer thread sends it)."""
        q = quantise(v, w, self.params)
        if q is None:
            self._writer.nonfinite()
        else:
            self._writer.command(*q)

    def stop(self) -> None:
        """Send VEL 0, RVEL 0 and STOP now (returns at once)."""
        self._writer.stop()

    def estop(self) -> None:
        """ESTOP: stop at the firmware's top deceleration (VEL ignored until stopped)."""
        self._writer.stop()
        self._writer.send(c.bare(c.Cmd.ESTOP))

    def sim_set_pose(self, x: float, y: float, th: float) -> None:
        """Teleport the simulated robot to (x [m], y [m], θ [rad]) in the map frame (its true
        pose; the odometry does not change). Queued; returns at once."""
        self._writer.send(c.sim_set_pose(round(x * 1000), round(y * 1000), round(math.degrees(th))))

    def sim_stat(self, timeout: float = 2.0) -> SimStat:
        """Ask the simulator for its true pose; wait up to ``timeout`` [s] for the reply."""
        n = self._in.simstat[0]
        self._writer.send(c.sim_stat(1))
        with self._cond:
            self._cond.wait_for(lambda: self._in.simstat[0] > n or self._done.is_set(), timeout)
        count, stat = self._in.simstat
        if count <= n or stat is None:
            raise AriaError(
                f"{self.endpoint} sent no SIMSTAT within {timeout} s: is it a simulator?"
            )
        return stat

    def refresh_config(self, timeout: float = 2.0) -> RobotConfig:
        """Ask for CONFIG again (it reports the limits now in force); wait up to ``timeout``."""
        before = self._in.config
        self._writer.send(c.with_int(c.Cmd.CONFIG, 1))
        with self._cond:
            self._cond.wait_for(
                lambda: self._in.config is not before or self._done.is_set(), timeout
            )
        if self._in.config is before or self._in.config is None:
            raise AriaError(f"{self.endpoint} sent no CONFIG reply within {timeout} s")
        return self._in.config

    def counters(self) -> dict[str, int]:
        """Packets, SIPs, scans, writes by kind, rejects by reason, ignored packet ids."""
        out = {"packets": self._reader.packets, "scans": self._in.scans}
        st = self._in.status
        out["sips"] = 0 if st is None else st.seq + 1
        out["sips_incomplete"] = self._in.incomplete_sips
        out.update({f"sent_{k}": n for k, n in self._writer.snapshot().items()})
        out.update({f"reject_{k}": n for k, n in self.rejects.snapshot().items()})
        ignored = dict(self._in.ignored)  # one C-level copy: the reader thread adds keys
        out.update({f"ignored_0x{k:02x}": n for k, n in ignored.items()})
        return out

    def close(self) -> None:
        """Stop the robot and end the session: VEL 0, RVEL 0, STOP, CLOSE (idempotent)."""
        with self._close_lock:
            if self._closed:
                return
            self._closed = True
        self._writer.close()
        # A link already gone cannot carry it: nothing more can reach the robot then.
        with contextlib.suppress(AriaLinkError):
            self._stream.write(c.vel(0) + c.rvel(0) + c.bare(c.Cmd.STOP) + c.bare(c.Cmd.CLOSE))
        self._done.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(1.0)
        self._stream.close()
        self._notify()

    def __enter__(self) -> AriaClient:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
