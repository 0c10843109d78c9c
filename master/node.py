"""The master daemon: a haptic device, the eq. (19) mapping and force rendering, on Zenoh.

Threads: Zenoh's callback thread decodes and validates ``feedback`` (rejects counted there)
and stores the newest with its arrival time; the main thread runs the 1 kHz loop: step the
device, map it, publish ``cmd``, render the latest force. The round trip is measured from the
``cmd_stamp`` the slave echoes (the master's own clock), and logged at 1 Hz with p50/p99.
"""

from __future__ import annotations

import collections
import logging
import math
import threading
import time
from collections.abc import Callable

import numpy as np
import zenoh

from common import codec
from common.errors import ProtocolError
from common.keys import Keys, new_session_id
from common.link import Link, ShimParams
from common.messages import Feedback, State
from common.rate import RateLoop, prepare_loop
from common.rejects import RejectCounter
from common.zenoh_config import open_session
from master.core import MasterCore, MasterParams, MasterTick
from master.device import DeviceSample, HapticDevice
from master.mapping import MappedCommand
from master.messages_out import cmd_msg, rtt_ms

log = logging.getLogger("master")

DeviceStep = Callable[[float], DeviceSample]
"""Advance the device by dt [s] and read it (the simulated Omni steps its physics here)."""


class MasterNode:
    """Wires a :class:`MasterCore` to Zenoh; :meth:`run` until ``stop`` or the script ends."""

    def __init__(
        self,
        params: MasterParams,
        device: HapticDevice,
        device_step: DeviceStep,
        zenoh_config: zenoh.Config,
        robot_id: str = "p3dx",
        shim: ShimParams | None = None,
        done: Callable[[], bool] | None = None,
        realtime: bool = False,
    ) -> None:
        self.params = params
        self.realtime = realtime
        self.core = MasterCore(device, params)
        self.device_step = device_step
        self.keys = Keys(robot_id)
        self.session_id = new_session_id()
        self.zenoh_config = zenoh_config
        self.shim = (shim or ShimParams()).make()
        self.done = done or (lambda: False)
        self.rejects = RejectCounter("feedback")
        self.loop = RateLoop(1.0 / params.rate)
        self.seq = 0
        self.latest: tuple[Feedback, float] | None = None
        self.latest_state: State | None = None
        self._told_holder = ""
        self.rtt_ms: collections.deque[float] = collections.deque(maxlen=5000)
        self.rtt_all: list[float] = []
        self.slave_alive = False
        self.last_rx = -math.inf
        self.state_listeners: list[Callable[[State], None]] = []
        self.tick_listeners: list[Callable[[MasterTick, bool], None]] = []

    # --- Zenoh callbacks --------------------------------------------------------------------
    def _on_feedback(self, sample: zenoh.Sample) -> None:
        now = time.monotonic()
        try:
            fb = codec.decode_feedback(sample.payload.to_bytes())
        except ProtocolError as exc:
            self.rejects.reject(exc, now)
            return
        rtt = rtt_ms(now, fb.cmd_seq, fb.cmd_stamp)
        if rtt is not None:
            self.rtt_ms.append(rtt)
            self.rtt_all.append(rtt)
        self.latest = (fb, now)

    def _on_state(self, sample: zenoh.Sample) -> None:
        try:
            state = codec.decode_state(sample.payload.to_bytes())
        except ProtocolError as exc:
            self.rejects.reject(exc)
            return
        self.latest_state = state
        holder = state.controller
        if holder and holder != self.session_id and holder != self._told_holder:
            log.warning(
                "robot %s is controlled by master session %s: this master (%s) cannot drive "
                "it until that session releases control or disappears",
                self.keys.robot,
                holder,
                self.session_id,
            )
        self._told_holder = holder
        for listener in self.state_listeners:
            listener(state)

    def _on_slave_token(self, sample: zenoh.Sample) -> None:
        alive = sample.kind == zenoh.SampleKind.PUT
        if alive != self.slave_alive:
            log.info("slave %s %s", self.keys.robot, "up" if alive else "down")
        self.slave_alive = alive

    # --- loop --------------------------------------------------------------------------------
    def run(self, stop: threading.Event) -> int:
        with open_session(self.zenoh_config) as session:
            token = session.liveliness().declare_token(self.keys.alive_master(self.session_id))
            cmd_pub = session.declare_publisher(self.keys.cmd, express=True)
            subs = [
                session.declare_subscriber(self.keys.feedback, self._on_feedback),
                session.declare_subscriber(self.keys.state, self._on_state),
                session.liveliness().declare_subscriber(
                    self.keys.alive_slave, self._on_slave_token, history=True
                ),
            ]
            log.info(
                "master session %s for robot %s, device %s",
                self.session_id,
                self.keys.robot,
                self.core.device.name,
            )
            try:
                self._loop(stop, Link(self.shim), cmd_pub)
            finally:
                self._shutdown(cmd_pub)
                for sub in subs:
                    sub.undeclare()
                token.undeclare()
        log.info("master stopped cleanly")
        return 0

    def link_up(self, now: float) -> bool:
        """Slave token alive and feedback fresher than ``link_timeout``."""
        return self.slave_alive and now - self.last_rx <= self.params.link_timeout

    def _loop(self, stop: threading.Event, link: Link, cmd_pub: zenoh.Publisher) -> None:
        dt = 1.0 / self.params.rate
        log.info("loop: %s", ", ".join(prepare_loop(realtime=self.realtime)))
        log_every = max(1, round(self.params.log_every * self.params.rate))
        last_fb_seq = -1
        while not stop.is_set() and not self.done():
            self.loop.wait()
            now = time.monotonic()
            latest = self.latest
            if latest is not None and latest[0].seq != last_fb_seq:
                fb, rx = latest
                last_fb_seq = fb.seq
                self.last_rx = rx
                self.core.feedback(fb.force, rx)
            sample = self.device_step(dt)
            up = self.link_up(now)
            tick = self.core.tick(now, sample, up)
            self.seq += 1
            cmd = cmd_msg(self.seq, now, self.session_id, tick.command)
            link.put(cmd_pub, codec.encode(cmd), now)
            link.pump(now)
            for listener in self.tick_listeners:
                listener(tick, up)
            if self.seq % log_every == 0:
                self._log_status(tick, up)

    def rtt_percentiles(self) -> tuple[float, float]:
        """(p50, p99) of the recent round trips [ms], NaN if none."""
        if not self.rtt_ms:
            return math.nan, math.nan
        arr = np.fromiter(self.rtt_ms, dtype=float)
        return float(np.percentile(arr, 50)), float(np.percentile(arr, 99))

    def _log_status(self, tick: MasterTick, up: bool) -> None:
        p50, p99 = self.rtt_percentiles()
        st = self.latest_state
        f = tick.device_force
        log.info(
            "link %s | RTT p50 %.2f ms p99 %.2f ms | loop %.0f Hz, %d overruns | %s | "
            "robot %s v %.2f m/s | device force %.2f N | rejects %s",
            "up" if up else "DOWN",
            p50,
            p99,
            self.loop.rate_hz,
            self.loop.overruns,
            "engaged" if tick.engaged else "not engaged",
            st.mode if st else "?",
            st.speed[0] if st else math.nan,
            math.sqrt(f[0] ** 2 + f[1] ** 2 + f[2] ** 2),
            self.rejects.snapshot() or "none",
        )

    def _shutdown(self, cmd_pub: zenoh.Publisher) -> None:
        """Send enable false (straight, not through the shim) and zero the device force."""
        self.seq += 1
        stop = MappedCommand(False, self.params.mapping.L_min, (0.0, 0.0), (0.0, 0.0))
        stop_cmd = cmd_msg(self.seq, time.monotonic(), self.session_id, stop)
        cmd_pub.put(codec.encode(stop_cmd))
        self.core.device.render((0.0, 0.0, 0.0))
        if self.rtt_all:
            arr = np.asarray(self.rtt_all)
            log.info(
                "summary: RTT p50 %.3f ms p99 %.3f ms over %d samples; %d loop overruns",
                float(np.percentile(arr, 50)),
                float(np.percentile(arr, 99)),
                len(arr),
                self.loop.overruns,
            )
        self.core.device.close()
