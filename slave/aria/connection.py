"""AriaConnection: keeps an :class:`~slave.aria.client.AriaClient` connected.

A supervisor thread connects (the whole handshake, within ``connect_timeout``), then
watches the session: EOF, a socket or serial error, or no SIP for ``sip_timeout`` marks the
link down; the client is closed (STOP and CLOSE, if anything still listens) and a new one
is connected after a back-off that doubles from ``backoff_min`` to ``backoff_max`` and
starts over after every successful connection. ``generation`` increments at every
(re)connection: a new session restarts the robot's odometry at (0, 0, 0) (AMRISim resets it
at every disconnect), so what the slave knew of the old frame is void, and the slave demands
a new deadman edge.

For the caller's 1 kHz loop: :meth:`latest`, :meth:`command` and :meth:`stop` read a few
attributes and, for a command, hand two integers to the client's writer thread under its
lock — no socket or serial I/O ever happens on the caller's thread (see
:mod:`slave.aria.writer` for why the writes live on a thread). While the link is down they
are no-ops, counted. One thread should call :meth:`command`: its counter is not locked.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from types import TracebackType

from common.config import param, validate
from common.rejects import RejectCounter
from slave.aria.client import AriaClient
from slave.aria.endpoint import Endpoint, parse_endpoint
from slave.aria.errors import AriaError
from slave.aria.laser import Scan
from slave.aria.params import AriaParams
from slave.aria.sip import Status

_log = logging.getLogger("slave.aria")


@dataclasses.dataclass(frozen=True, slots=True)
class LinkParams:
    """How the link is watched and re-established."""

    connect_timeout: float = param(10.0, 0.1, 600.0, doc="deadline of one handshake [s]")
    sip_timeout: float = param(1.0, 0.05, 60.0, doc="no SIP for this long: link down [s]")
    backoff_min: float = param(0.2, 0.0, 60.0, doc="first wait before a reconnection [s]")
    backoff_max: float = param(5.0, 0.0, 600.0, doc="longest wait between attempts [s]")
    watch_period: float = param(0.02, 0.001, 1.0, doc="how often the link is checked [s]")

    def __post_init__(self) -> None:
        validate(self, "aria_link.")


@dataclasses.dataclass(frozen=True, slots=True)
class Snapshot:
    """What the link knows now."""

    link_up: bool
    generation: int
    """Sessions so far (0: never connected); the status and scan belong to this one."""
    status: Status | None
    status_age: float
    """Seconds since the status was received (inf without one)."""
    scan: Scan | None
    scan_age: float
    """Seconds since the scan's last packet was received (inf without one)."""
    sip_period: float | None
    """Median SIP interval of the session [s]."""


class AriaConnection:
    """A self-healing link to the robot at ``endpoint``; starts connecting at once."""

    def __init__(
        self,
        endpoint: Endpoint | str,
        params: AriaParams | None = None,
        link: LinkParams | None = None,
    ) -> None:
        self.endpoint = parse_endpoint(endpoint) if isinstance(endpoint, str) else endpoint
        self.params = params if params is not None else AriaParams()
        self.link = link if link is not None else LinkParams()
        self.failures = RejectCounter(f"connection to {self.endpoint}", logger=_log)
        """Failed connection attempts and link losses, by reason (rate-limited log)."""
        self._client: AriaClient | None = None
        self._up = False
        self._generation = 0
        self._attempting = False
        self.last_failure = ""
        """Why the newest connection attempt or session failed ("" before any did)."""
        self.dropped_commands = 0
        """command()/stop() calls made while the link was down."""
        self._cond = threading.Condition()
        self._closing = threading.Event()
        self._thread = threading.Thread(target=self._supervise, name="aria-link", daemon=True)
        self._thread.start()

    @property
    def link_up(self) -> bool:
        return self._up

    @property
    def generation(self) -> int:
        return self._generation

    @property
    def client(self) -> AriaClient | None:
        """The current session while the link is up (for sim_set_pose, sim_stat, ...)."""
        return self._client if self._up else None

    def latest(self) -> Snapshot:
        """The newest status and scan, with their ages [s] (a few attribute reads)."""
        client, up, gen = self._client, self._up, self._generation
        if client is None:
            return Snapshot(up, gen, None, float("inf"), None, float("inf"), None)
        now = time.monotonic()
        st, sc = client.latest_status(), client.latest_scan()
        return Snapshot(
            up,
            gen,
            st,
            now - st.t if st is not None else float("inf"),
            sc,
            now - sc.t if sc is not None else float("inf"),
            client.sip_period,
        )

    def command(self, v: float, w: float) -> bool:
        """Forward (v [m/s], w [rad/s]) to the robot; False (and counted) while down."""
        client = self._client
        if client is None or not self._up:
            self.dropped_commands += 1
            return False
        client.command(v, w)
        return True

    def stop(self) -> bool:
        """Send VEL 0, RVEL 0 and STOP; False (and counted) while down."""
        client = self._client
        if client is None or not self._up:
            self.dropped_commands += 1
            return False
        client.stop()
        return True

    def counters(self) -> dict[str, int]:
        """Dropped commands, connection failures by reason, and the session's counters."""
        out = {"dropped_commands": self.dropped_commands, "generation": self._generation}
        out.update({f"link_{k}": n for k, n in self.failures.snapshot().items()})
        client = self._client
        if client is not None:
            out.update(client.counters())
        return out

    def wait_generation(self, above: int, timeout: float) -> bool:
        """Wait up to ``timeout`` [s] for a link up with generation > ``above``."""
        with self._cond:
            return self._cond.wait_for(lambda: self._up and self._generation > above, timeout)

    def wait_attempt(self, timeout: float) -> str:
        """Wait up to ``timeout`` [s] for the connection attempt in flight, if any, to end;
        then why the newest one failed ("" if the link is up or none has failed).

        For a caller whose wait for the link ran out: its deadline and the attempt's
        (``connect_timeout``) are alike, so on a busy box the caller's can come first and
        the reason -- nothing listens, no handshake -- would be lost.
        """
        with self._cond:
            self._cond.wait_for(lambda: self._up or not self._attempting, timeout)
            return "" if self._up else self.last_failure

    def wait_down(self, timeout: float) -> bool:
        """Wait up to ``timeout`` [s] for the link to be down."""
        with self._cond:
            return self._cond.wait_for(lambda: not self._up, timeout)

    def _set(self, up: bool, client: AriaClient | None = None) -> None:
        with self._cond:
            self._attempting = False
            if up:
                self._client, self._generation = client, self._generation + 1
            self._up = up
            self._cond.notify_all()

    def _supervise(self) -> None:
        backoff = self.link.backoff_min
        while not self._closing.is_set():
            with self._cond:
                self._attempting = True
            try:
                client = AriaClient.connect(
                    self.endpoint,
                    self.params,
                    deadline=self.link.connect_timeout,
                    cancel=self._closing,
                )
            except AriaError as e:
                closing = self._closing.is_set()  # then e says only "cancelled"
                if not closing:
                    self.failures.count("connect", str(e))  # logged before a waiter wakes
                with self._cond:
                    self._attempting = False
                    if not closing:
                        self.last_failure = str(e)
                    self._cond.notify_all()
                if closing:
                    break
                self._closing.wait(backoff)
                backoff = min(self.link.backoff_max, max(backoff * 2.0, 0.01))
                continue
            self._set(True, client)
            _log.info("robot link %s up (generation %d)", self.endpoint, self._generation)
            backoff = self.link.backoff_min
            why = self._watch(client)
            self._set(False)
            client.close()
            if why:
                self.last_failure = why
                self.failures.count("lost", why)
                self._closing.wait(backoff)

    def _watch(self, client: AriaClient) -> str:
        """Wait until the session breaks (its reason) or the connection closes ("")."""
        link = self.link
        while not self._closing.is_set():
            if client.wait_dead(link.watch_period):
                return client.error or "closed"
            st = client.latest_status()
            age = time.monotonic() - st.t if st is not None else float("inf")
            if age > link.sip_timeout:
                return f"no SIP for {age:.2f} s"
        return ""

    def close(self) -> None:
        """Stop reconnecting and close the session (STOP, CLOSE); idempotent."""
        self._closing.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(self.params.sync_timeout + 5.0)
        client = self._client
        if client is not None:
            client.close()
        self._set(False)

    def __enter__(self) -> AriaConnection:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
