"""The master daemon: a haptic device, the eq. (19) mapping and force rendering, on Zenoh.

A thin adapter around :class:`master.step.MasterStep` (the tick the lockstep runner runs
too): it paces the tick by the wall clock, hands it the newest ``feedback`` and ``state``,
sends the ``cmd`` it returns and publishes the 50 Hz status.

Threads: the main thread runs the 1 kHz loop and decodes the newest ``feedback`` and ``state``
there (validated, rejects counted). Zenoh's callback threads only note what arrived (and
when): a Python thread beside the loop that holds the GIL when the loop wakes makes it start
late. With the loop at SCHED_FIFO they, and the UI bridge's thread, run at SCHED_FIFO below
it (:class:`common.rate.BesideThreads`): an ordinary neighbour cannot preempt one of them
while it holds the GIL the loop waits for. The round trip is measured from the
``cmd_stamp`` the slave echoes (the master's own clock), and logged at 1 Hz with p50/p99.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
import time
from collections.abc import Callable

import numpy as np
import zenoh

from common import codec
from common.errors import ProtocolError, TeleopError
from common.keys import Keys, new_session_id
from common.link import Link, ShimParams
from common.messages import MasterStatus, Reset, ResetReply, State
from common.rate import BesideThreads, RateLoop, Realtime, prepare_loop
from common.rejects import RejectCounter
from common.signals import stopped_cleanly
from common.zenoh_config import open_session
from master.core import MasterCore, MasterParams, MasterTick
from master.device import HapticDevice
from master.mapping import MappedCommand
from master.messages_out import cmd_msg
from master.phase_lock import PhaseLock
from master.step import DeviceStep, MasterStep

__all__ = ["STATUS_RATE", "DeviceStep", "MasterNode"]

log = logging.getLogger("master")

STATUS_RATE = 50.0
"""``master/status`` publication rate [Hz]."""
RESET_TIMEOUT = 2.0
"""How long *Reset pose* waits for the slave's answer [s]."""
STALL_TICKS = 3
"""Ticks stalled by ``--inject-fault master-stall@SECONDS,MS``."""


class MasterNode:
    """Wires a :class:`MasterStep` to Zenoh; :meth:`run` until ``stop`` or the script ends."""

    def __init__(
        self,
        params: MasterParams,
        device: HapticDevice,
        device_step: DeviceStep,
        zenoh_config: zenoh.Config,
        robot_id: str = "p3dx",
        shim: ShimParams | None = None,
        done: Callable[[], bool] | None = None,
        realtime: bool = True,
        inject_fault: tuple[str, float, tuple[float, ...]] | None = None,
    ) -> None:
        self.params = params
        self.inject_fault = inject_fault
        """Fault-injection test hook (``--inject-fault``): (kind, seconds after start, args)."""
        self.realtime = realtime
        self.session_id = new_session_id()
        self.step = MasterStep(device, params, self.session_id)
        self.device_step = device_step
        self.keys = Keys(robot_id)
        self._session: zenoh.Session | None = None
        """The Zenoh session while :meth:`run` runs (for :meth:`request_reset`)."""
        self._reset_seq = 0
        self.reset_rejects = RejectCounter("reset reply")
        self.zenoh_config = zenoh_config
        self.shim = (shim or ShimParams()).make()
        self.link = Link(self.shim)
        self.done = done or (lambda: False)
        # a spin (off by default) yields the GIL: a feedback arriving in it is decoded before
        # the deadline and used in this tick, not the next
        self.loop = RateLoop(
            1.0 / params.rate,
            spin_s=min(params.spin_s, 1.0 / params.rate),
            yield_in_spin=True,
        )
        self.rt = Realtime(False, ())
        """What the loop's real-time set-up got (known once :meth:`run` started the loop)."""
        self.beside = BesideThreads()
        """The threads that run Python beside the loop (Zenoh callbacks, the UI bridge)."""
        self.phase_lock = PhaseLock(1.0 / params.rate, params.phase_lock)
        self._fb_slot: tuple[float, zenoh.Sample] | None = None
        """(arrival time, sample) of the newest feedback, set by Zenoh's thread."""
        self._fb_taken: tuple[float, zenoh.Sample] | None = None
        self._state_slot: zenoh.Sample | None = None
        self._state_taken: zenoh.Sample | None = None
        self.latest_state_bytes = b""
        """The newest valid ``state`` as received (forwarded to the browser UI's process)."""
        self.latest_scan_bytes = b""
        """The newest ``scan`` as received, not validated here (with :attr:`forward_scans`)."""
        self.forward_scans = False
        """Subscribe ``scan`` and keep the newest as received (:attr:`latest_scan_bytes`),
        for the browser UI's process; set before :meth:`run`."""
        self.state_listeners: list[Callable[[State], None]] = []
        self.tick_listeners: list[Callable[[MasterTick, bool], None]] = []

    # --- what the step holds, for the UI, the runners and the tests ---------------------------
    @property
    def core(self) -> MasterCore:
        return self.step.core

    @property
    def latest_state(self) -> State | None:
        return self.step.latest_state

    @property
    def release(self) -> tuple[float, str]:
        return self.step.release

    @property
    def rejects(self) -> RejectCounter:
        return self.step.rejects

    @property
    def command_filter(self) -> Callable[[MappedCommand], MappedCommand] | None:
        return self.step.command_filter

    @command_filter.setter
    def command_filter(self, f: Callable[[MappedCommand], MappedCommand] | None) -> None:
        self.step.command_filter = f

    def link_up(self, now: float) -> bool:
        """Slave token alive and feedback fresher than ``link_timeout``."""
        return self.step.link_up(now)

    def rtt_percentiles(self) -> tuple[float, float]:
        """(p50, p99) of the recent round trips [ms], NaN if none."""
        if not self.step.rtt_ms:
            return math.nan, math.nan
        arr = np.fromiter(self.step.rtt_ms, dtype=float)
        return float(np.percentile(arr, 50)), float(np.percentile(arr, 99))

    # --- Zenoh callbacks: note what arrived, nothing more -----------------------------------
    def _on_feedback(self, sample: zenoh.Sample) -> None:
        self.beside.join()
        self._fb_slot = (time.monotonic(), sample)

    def _on_state(self, sample: zenoh.Sample) -> None:
        self.beside.join()
        self._state_slot = sample

    def _on_scan(self, sample: zenoh.Sample) -> None:
        """Keep the scan as received, for the browser UI's process, which decodes and
        validates it (a scan's decode held the GIL for a few hundred µs)."""
        self.beside.join()
        self.latest_scan_bytes = sample.payload.to_bytes()

    def _on_slave_token(self, sample: zenoh.Sample) -> None:
        alive = sample.kind == zenoh.SampleKind.PUT
        if alive != self.step.slave_alive:
            log.info("slave %s %s", self.keys.robot, "up" if alive else "down")
        self.step.slave_alive = alive

    # --- what arrived, decoded in the loop ----------------------------------------------------
    def _take_feedback(self) -> float | None:
        """The newest feedback since the last tick to the step; its command age, if any."""
        slot = self._fb_slot
        if slot is None or slot is self._fb_taken:
            return None
        self._fb_taken = slot
        rx, sample = slot
        if not self.link.receiving(rx):
            return None  # a scheduled outage (--outage) cuts the link both ways
        try:
            fb = codec.decode_feedback(sample.payload.to_bytes())
        except ProtocolError as exc:
            self.rejects.reject(exc, rx)
            return None
        return self.step.feedback(fb, rx)

    def _take_state(self, now: float) -> None:
        sample = self._state_slot
        if sample is None or sample is self._state_taken:
            return
        self._state_taken = sample
        if not self.link.receiving(now):
            return
        data = sample.payload.to_bytes()
        try:
            state = codec.decode_state(data)
        except ProtocolError as exc:
            self.rejects.reject(exc, now)
            return
        self.latest_state_bytes = data
        self.step.state(state, now)
        for listener in self.state_listeners:
            listener(state)

    # --- loop --------------------------------------------------------------------------------
    def run(self, stop: threading.Event) -> int:
        with open_session(self.zenoh_config) as session:
            self._session = session
            token = session.liveliness().declare_token(self.keys.alive_master(self.session_id))
            cmd_pub = session.declare_publisher(self.keys.cmd, express=True)
            status_pub = session.declare_publisher(self.keys.master_status)
            subs = [
                session.declare_subscriber(self.keys.feedback, self._on_feedback),
                session.declare_subscriber(self.keys.state, self._on_state),
                session.liveliness().declare_subscriber(
                    self.keys.alive_slave, self._on_slave_token, history=True
                ),
            ]
            if self.forward_scans:
                subs.append(session.declare_subscriber(self.keys.scan, self._on_scan))
            log.info(
                "master session %s for robot %s, device %s",
                self.session_id,
                self.keys.robot,
                self.core.device.name,
            )
            try:
                self._loop(stop, self.link, cmd_pub, status_pub)
            finally:
                self._shutdown(session)
                for sub in subs:
                    sub.undeclare()
                token.undeclare()
                self._session = None
        log.info("%s", stopped_cleanly("master"))
        return 0

    def request_reset(self, timeout: float = RESET_TIMEOUT) -> ResetReply:
        """Ask the slave to put the robot back at its start pose (any thread but the loop's:
        it waits up to ``timeout`` [s] for the reply). The reply says whether it did and why
        not; raises TeleopError when there is no answer to tell."""
        session = self._session
        if session is None:
            raise TeleopError("reset pose: the master is not connected")
        self._reset_seq += 1
        ask = Reset(seq=self._reset_seq, stamp=time.monotonic(), session=self.session_id)
        errors: list[str] = []
        for reply in session.get(self.keys.reset, payload=codec.encode(ask), timeout=timeout):
            if reply.ok is None:
                err = reply.err
                errors.append("error" if err is None else err.payload.to_bytes().decode("replace"))
                continue
            try:
                return codec.decode_reset_reply(reply.ok.payload.to_bytes())
            except ProtocolError as exc:
                self.reset_rejects.reject(exc)
                errors.append(f"bad reply ({exc.reason})")
        raise TeleopError(
            "reset pose: " + ("; ".join(errors) or f"no slave answered within {timeout:g} s")
        )

    def _loop(
        self,
        stop: threading.Event,
        link: Link,
        cmd_pub: zenoh.Publisher,
        status_pub: zenoh.Publisher,
    ) -> None:
        dt = 1.0 / self.params.rate
        rt = prepare_loop(realtime=self.realtime)
        if rt.granted:
            self.beside.enable()
            rt = dataclasses.replace(rt, notes=(*rt.notes, self.beside.note))
        self.rt = rt
        log.info("loop: %s", ", ".join(rt.notes))
        if rt.refused:
            log.warning("real-time: %s", rt.refused)
        log_every = max(1, round(self.params.log_every * self.params.rate))
        status_every = max(1, round(self.params.rate / STATUS_RATE))
        stall_at, stall_s, stalls = math.inf, 0.0, 0
        fault_logged = -math.inf
        if self.inject_fault is not None and self.inject_fault[0] == "master-stall":
            stall_at = time.monotonic() + self.inject_fault[1]
            stall_s = self.inject_fault[2][0] / 1000.0
        step = self.step
        link.start(time.monotonic())
        while not stop.is_set() and not self.done():
            self.loop.wait()
            now = time.monotonic()
            if now >= stall_at:
                # injected load: this and the next STALL_TICKS - 1 ticks each take stall_s longer
                stalls += 1
                stall_at = math.inf if stalls >= STALL_TICKS else stall_at
                if stalls == 1:
                    log.warning(
                        "fault injected: %d ticks stalled %.1f ms", STALL_TICKS, 1e3 * stall_s
                    )
                time.sleep(stall_s)
            self._take_state(now)
            age = self._take_feedback()
            if age is not None and self.params.phase_lock.enabled:
                self.loop.shift(self.phase_lock.observe(age))
            out = step.tick(now, self.device_step, self.loop.periods)
            if out.faulted and now - fault_logged >= 5.0:  # at most one line per 5 s
                fault_logged = now
                log.warning(
                    "haptic loop overrun: two periods over %.1f x %.1f ms; device force "
                    "zeroed, ramping in again (%d such faults so far)",
                    self.params.overrun_factor,
                    1e3 * dt,
                    step.status.loop_faults,
                )
            link.put(cmd_pub, codec.encode(out.cmd), now)
            link.pump(now)
            for listener in self.tick_listeners:
                listener(out.tick, out.link_up)
            if step.seq % status_every == 0:
                status_pub.put(codec.encode(self._status(now, out.tick.engaged, out.link_up)))
            if step.seq % log_every == 0:
                self._log_status(out.tick, out.link_up)

    def _status(self, now: float, engaged: bool, up: bool) -> MasterStatus:
        return self.step.status_msg(
            now,
            engaged,
            up,
            self.loop.overruns,
            self.loop.window,
            (self.rt.granted, self.rt.refused),
        )

    def _log_status(self, tick: MasterTick, up: bool) -> None:
        p50, p99 = self.rtt_percentiles()
        st = self.latest_state
        f = tick.device_force
        w = self.loop.window
        log.info(
            "link %s | RTT p50 %.2f ms p99 %.2f ms | phase %s | loop %.0f Hz, %.1f %% late, p99 "
            "period error %.0f us, %d overruns | %s | robot %s v %.2f m/s | device force %.2f N | "
            "W_M %.3f J | rejects %s",
            "up" if up else "DOWN",
            p50,
            p99,
            self._phase_text(),
            w.rate_hz,
            100.0 * w.late_share,
            1e6 * w.period_error_p99,
            self.loop.overruns,
            "engaged" if tick.engaged else "not engaged",
            st.mode if st else "?",
            st.speed[0] if st else math.nan,
            math.sqrt(f[0] ** 2 + f[1] ** 2 + f[2] ** 2),
            self.core.channel.observed,
            self.rejects.snapshot() or "none",
        )

    def _phase_text(self) -> str:
        pl = self.phase_lock
        if not self.params.phase_lock.enabled:
            return "free"
        if not pl.locked or pl.locked_age is None:
            return f"sweeping {1e3 * pl.shifted:+.2f} ms"
        return f"locked {1e3 * pl.shifted:+.2f} ms, command age {1e3 * pl.locked_age:.2f} ms"

    def _shutdown(self, session: zenoh.Session) -> None:
        """Send enable false (straight, not through the shim) and zero the device force.

        As the slave's last messages: congestion control BLOCK, since the loop's publishers
        DROP a message when zenoh's transmit queue is full and a fresh-clone run of the
        20-shutdown test once lost the master's final command that way; ``express`` as each
        key's loop publisher, so the last message keeps its place behind the earlier ones.
        """
        step = self.step
        step.seq += 1
        stop = MappedCommand(False, self.params.mapping.L_min, (0.0, 0.0), (0.0, 0.0))
        stop_cmd = cmd_msg(
            step.seq, time.monotonic(), self.session_id, stop, self.core.channel.energy_in
        )
        block = zenoh.CongestionControl.BLOCK
        session.put(self.keys.cmd, codec.encode(stop_cmd), congestion_control=block, express=True)
        self.core.device.render((0.0, 0.0, 0.0))
        last = self._status(time.monotonic(), False, False)
        final = codec.encode(dataclasses.replace(last, force=(0.0, 0.0, 0.0)))
        session.put(self.keys.master_status, final, congestion_control=block, express=False)
        if step.rtt_all:
            arr = np.asarray(step.rtt_all)
            log.info(
                "summary: RTT p50 %.3f ms p99 %.3f ms over %d samples; %d loop overruns",
                float(np.percentile(arr, 50)),
                float(np.percentile(arr, 99)),
                step.rtt_count,
                self.loop.overruns,
            )
        self.core.device.close()
