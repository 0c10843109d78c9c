"""The slave's whole tick as one object: messages in, messages out, all per-tick state inside.

:class:`SlaveStep` is what the slave daemon (``slave/node.py``, paced by the wall clock, over
Zenoh) and the lockstep runner (``lab/lockstep.py``, simulated time, delay shims) both run,
so a scenario is exactly what the daemon does. Each :meth:`SlaveStep.tick`:

1. takes the tick's ``cmd`` arrivals, oldest first (:func:`slave.intake.take_newest`: the
   newest valid one acts, older ones are counted ``superseded`` unread) and the master
   liveliness events;
2. asks the :class:`~slave.supervisor.Supervisor` whether to drive, serves *Reset pose*;
3. steps the closed loop (:class:`slave.sim.SimRobot`: field, virtual obstacle, control,
   plant) once per control period that passed — a late tick takes the steps it missed, up
   to ``catchup_s`` (counted), so the robot keeps wall time;
4. returns ``feedback`` (every tick), ``state`` (at ``state_rate``) and ``scan`` (per scan).

No clock and no I/O: the caller passes ``now`` [s] and publishes what comes back.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable, Sequence

from common.config import param, validate
from common.link import ShimParams
from common.messages import Feedback, Scan, State
from common.rate import LoopWindow
from common.rejects import RejectCounter
from slave.aria_robot import AriaPlantParams
from slave.intake import Arrival, take_newest
from slave.messages_out import Mode, command_for, feedback_msg, mode_after, scan_msg, state_msg
from slave.plant import ClosedLoop
from slave.reset import ResetDesk, refusal
from slave.sim import SimParams, Tick
from slave.supervisor import SCAN_STALE, Decision, SafetyParams, Supervisor

log = logging.getLogger("slave")

Pose = tuple[float, float, float]


@dataclasses.dataclass(frozen=True, slots=True)
class SlaveConfig:
    """Everything ``teleop slave --config FILE`` can set (one TOML table per field)."""

    state_rate: float = param(50.0, 1.0, 500.0, doc="state publication rate [Hz]")
    log_every: float = param(1.0, 0.1, 3600.0, doc="status log line period [s]")
    spin_s: float = param(
        0.0, 0.0, 0.0005,
        doc="busy-wait before each tick's deadline [s]: absorbs the OS sleep overshoot "
        "(30-80 us with the real-time set-up) at the cost of that share of a CPU; 0 sleeps only",
    )  # fmt: skip
    catchup_s: float = param(
        0.05, 0.0, 1.0,
        doc="a late tick takes the plant steps it missed, up to this much plant time [s]; "
        "beyond it the plant loses time (counted as lost_steps)",
    )  # fmt: skip
    sim: SimParams = dataclasses.field(default_factory=SimParams)
    safety: SafetyParams = dataclasses.field(default_factory=SafetyParams)
    shim: ShimParams = dataclasses.field(default_factory=ShimParams)
    aria_plant: AriaPlantParams = dataclasses.field(default_factory=AriaPlantParams)
    """The ARIA robot's settings (``--plant aria``)."""

    def __post_init__(self) -> None:
        validate(self, "")


@dataclasses.dataclass(frozen=True, slots=True)
class LoopFigures:
    """How the runtime's loop keeps time, for the ``state`` message (zeros in lockstep)."""

    overruns: int = 0
    window: LoopWindow = dataclasses.field(default_factory=LoopWindow)
    realtime: bool = False


@dataclasses.dataclass(frozen=True, slots=True)
class SlaveOut:
    """What one slave tick produced."""

    feedback: Feedback
    """To publish every tick."""
    state: State | None
    """To publish (at ``state_rate``), else None."""
    scan: Scan | None
    """A new whole scan to publish, else None."""
    tick: Tick
    """The closed loop's last step."""
    decision: Decision
    mode: Mode


class SlaveStep:
    """One robot's slave tick; see the module docstring. ``start`` is where *Reset pose*
    puts the robot back (x [m], y [m], φ [rad])."""

    def __init__(self, robot: ClosedLoop, config: SlaveConfig, start: Pose) -> None:
        self.robot = robot
        self.config = config
        self.start = start
        self.supervisor = Supervisor(config.safety)
        self.rejects = RejectCounter("cmd")
        self.mode = Mode("idle", "no_master")
        self.fb_seq = self.state_seq = self.scan_seq = 0
        """Sequence numbers of the three streams (per slave run)."""
        dt = config.sim.dt
        self.state_every = max(1, round(1.0 / (config.state_rate * dt)))
        self.max_steps = 1 + round(config.catchup_s / dt)
        self.catchup_steps = 0
        """Plant steps taken beyond one per tick to keep up with the caller's clock."""
        self.lost_steps = 0
        """Plant steps not taken: missed beyond ``catchup_s``."""
        self.loop: Callable[[], LoopFigures] = LoopFigures
        """The runtime's loop figures for ``state`` (the daemon sets it)."""

    def token(self, session: str, alive: bool) -> None:
        """A master liveliness token appeared (alive) or went away."""
        self.supervisor.token(session, alive)

    def tick(
        self,
        now: float,
        arrivals: Sequence[Arrival],
        *,
        periods: int = 1,
        resets: ResetDesk | None = None,
    ) -> SlaveOut:
        """One tick at ``now`` [s]: the ``cmd`` ``arrivals`` since the last one (oldest first;
        payloads or decoded commands), ``periods`` control periods since the last tick."""
        sup, robot = self.supervisor, self.robot
        fault = robot.fault()
        if fault != sup.external_stop:  # the plant went away or came back
            sup.fault(fault)
        if arrivals:
            take_newest(arrivals, sup, self.rejects, now)
        decision = sup.decide(now)
        if resets is not None and resets.pending:  # one attribute read a tick
            resets.serve(lambda session: self._reset(decision, session))
        steps = min(periods, self.max_steps)
        self.catchup_steps += steps - 1
        self.lost_steps += periods - steps
        command = command_for(decision)
        before = robot.ticks
        new_scan = False
        for _ in range(steps):
            tick = robot.step(command)
            new_scan = new_scan or tick.new_scan
        self._update_mode(decision.drive, decision.stop_reason, tick, now)
        scan = None
        if new_scan:
            sup.scan(now)
            self.scan_seq += 1
            scan = scan_msg(self.scan_seq, now, robot)
        self.fb_seq += 1
        fb = feedback_msg(self.fb_seq, now, tick, decision.cmd)
        state = None
        if robot.ticks // self.state_every != before // self.state_every:
            state = self.state_msg(now, tick, decision.controller)
        return SlaveOut(fb, state, scan, tick, decision, self.mode)

    def state_msg(self, now: float, tick: Tick, controller: str) -> State:
        """The ``state`` of ``tick`` (also the daemon's last, at shutdown)."""
        figures = self.loop()
        self.state_seq += 1
        return state_msg(
            self.state_seq,
            now,
            tick,
            self.robot,
            self.mode,
            controller,
            self.rejects.snapshot(),
            figures.overruns,
            figures.window,
            (self.catchup_steps, self.lost_steps),
            figures.realtime,
            self.robot.plant_info(),
        )

    def shutdown(self, now: float) -> tuple[Feedback, State]:
        """The last messages: the robot braking, force 0, mode ``stopped (shutdown)``."""
        tick = self.robot.step(command_for(Decision(False, None, "shutdown", "")))
        self.fb_seq += 1
        fb = feedback_msg(self.fb_seq, now, tick, None)
        self.mode = Mode("stopped", "shutdown")
        return fb, self.state_msg(now, tick, "")

    def _update_mode(self, drive: bool, reason: str, tick: Tick, now: float) -> None:
        if reason and reason != self.mode.reason:
            if reason == SCAN_STALE:
                last = self.supervisor.last_scan
                log.warning(
                    "robot stopping: scan stale (no laser scan for more than %.2f s: the newest,"
                    " scan %d, is %.3f s old)",
                    self.config.safety.scan_timeout,
                    self.scan_seq,
                    now - last if last is not None else math.inf,
                )
            else:
                log.info("robot stopping: %s", reason)
        self.mode = mode_after(drive, reason, tick)

    def _reset(self, decision: Decision, session: str) -> str:
        """Put the robot back at its start pose if ``session`` may (before this tick's step
        under ``decision``); or say why not."""
        cmd = decision.cmd
        driving = decision.drive and cmd is not None and cmd.enable
        v, w = self.robot.speed()
        why = refusal(session, self.supervisor.controller, driving, v, w)
        if why:
            log.info("reset pose refused to master session %s: %s", session, why)
            return why
        self.robot.reset(self.start)
        log.info(
            "pose reset to (%.2f, %.2f, %.1f deg) by master session %s",
            *self.start[:2],
            math.degrees(self.start[2]),
            session,
        )
        return ""
