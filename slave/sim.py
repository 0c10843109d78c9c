"""One robot in one world, stepped at the control rate: the slave's closed loop, no I/O.

Each 1 ms tick: shape L, integrate the hand target ŷ (leashed to y), take the latest laser
particles (a scan every 100 ms), sum the obstacle field F_o and the virtual obstacle F_v on
the look-ahead point, run the look-ahead controller, integrate the plant, and apply
MobileSim's stall: a pose whose footprint touches an obstacle is not taken, the wheels stop and
a contact is counted. With ``enable`` false the robot brakes at its deceleration limits and
ŷ is re-seated on y, so a fresh enable starts without a jump.

Passivity (docs/passivity.md): the slave is the slave end of the delayed channel
(slave/channel_end.py). Its three-port observer ``W_S = E_in,M (as received) − E_out,S``
books the power ``−F_s·v_s`` (F_s the force this tick's feedback sends, v_s = ŷ̇ received)
and the L port's ``−F_o·L̇e_φ``; when W_S would go negative the controller changes ŷ̇ (TDPA:
``v_s ← v_s + β F_s``, by exactly the deficit) and adds the change's derivative to ŷ̈. The
energy ledger (slave/energy.py) books every tick's change of the loop's storage; the tank
(slave/tank.py) pays the internal supplies from the loop's own dissipation, charges what it
cannot pay to W_S and reflects its surplus to the master (``passivity.enabled = false``
only observes).

The same class runs in the slave daemon (paced by the wall clock) and in the lockstep
scenario runner (as fast as it goes); only the caller's clock differs.
"""

from __future__ import annotations

import dataclasses
import math
from math import atan2

import numpy as np

from common.config import param, validate
from common.passivity import PassivityParams
from common.world.robot import RobotParams
from slave import channel_end as ce
from slave import energy as en
from slave import lookahead as la
from slave import target as tg
from slave import virtual_obstacle as vo
from slave.control import ControlOutput, ControlParams, brake, control
from slave.dynamics import DriveModel, PlantState, step
from slave.laser import Laser, LaserParams
from slave.perception import PerceptionParams, closest_per_sector
from slave.potential import (
    AttractiveParams,
    RepulsiveParams,
    attractive_force,
    repulsive_force_moving,
)
from slave.sweep import LaserSweep
from slave.world import World

Vec2 = tuple[float, float]
Pose = tuple[float, float, float]


DEFAULT_FIELD = RepulsiveParams(
    gain=0.3, alpha=5.0, margin=0.25, k_min=0.02, influence=0.6, braking=0.5
)
"""The obstacle field on y tuned for the P3-DX in office-sized spaces (see docs/tuning)."""


@dataclasses.dataclass(frozen=True, slots=True)
class SimParams:
    """Everything the slave's closed loop needs (one TOML table per field)."""

    dt: float = param(1e-3, 1e-4, 0.02, doc="control period [s]")
    clearance_every: int = param(10, 1, 1000, doc="ticks between clearance measurements [1]")
    laser_sweep_ticks: int = param(
        20, 1, 100, doc="ticks a scan's rays are spread over (1: whole numpy scan at once)"
    )
    """20 for the paced daemon (no tick pays for a whole scan); 1 for throughput (lockstep
    runs, benchmarks), where one vectorised scan costs ~3x less CPU than 181 single rays."""
    robot: RobotParams = dataclasses.field(default_factory=RobotParams)
    control: ControlParams = dataclasses.field(default_factory=ControlParams)
    lookahead: la.LookaheadParams = dataclasses.field(default_factory=la.LookaheadParams)
    target: tg.TargetParams = dataclasses.field(default_factory=tg.TargetParams)
    laser: LaserParams = dataclasses.field(default_factory=LaserParams)
    perception: PerceptionParams = dataclasses.field(default_factory=PerceptionParams)
    repulsive: RepulsiveParams = dataclasses.field(default_factory=lambda: DEFAULT_FIELD)
    attractive: AttractiveParams = dataclasses.field(default_factory=AttractiveParams)
    virtual_obstacle: vo.VirtualObstacleParams = dataclasses.field(
        default_factory=vo.VirtualObstacleParams
    )
    use_virtual_obstacle: bool = True
    energy_ledger: bool = True
    """Keep the energy ledger (slave/energy.py, docs/passivity.md) every tick."""
    passivity: PassivityParams = dataclasses.field(default_factory=PassivityParams)

    def __post_init__(self) -> None:
        validate(self, "sim.")

    def with_passivity(self, enabled: bool) -> SimParams:
        """A copy with the passivity controller on or off (the observers always run)."""
        return dataclasses.replace(
            self, passivity=dataclasses.replace(self.passivity, enabled=enabled)
        )


@dataclasses.dataclass(frozen=True, slots=True)
class Command:
    """A validated operator command (world frame)."""

    enable: bool
    L: float
    """look-ahead distance [m]"""
    vel: Vec2 = (0.0, 0.0)
    """ŷ̇ [m/s]"""
    acc: Vec2 = (0.0, 0.0)
    """ŷ̈ [m/s²]"""
    energy_in: float = 0.0
    """the master's channel input-energy counter E_in,M as received [J]"""


STOP = Command(False, 0.3)


@dataclasses.dataclass(frozen=True, slots=True)
class Tick:
    """What one tick produced (world frame)."""

    t: float
    pose: Pose
    speed: Vec2
    """(v [m/s], ω [rad/s])"""
    wheel_speeds: Vec2
    y: Vec2
    target: Vec2
    L: float
    force_obstacles: Vec2
    force_virtual: Vec2
    force_goal: Vec2
    virtual_obstacle: Vec2
    locked: bool
    enabled: bool
    contact: bool
    new_scan: bool
    energy_in: float = 0.0
    """E_in,S: the slave's channel input-energy counter [J]"""
    energy_observed: float = 0.0
    """W_S = E_in,M (as received) − E_out,S [J]"""
    damping: float = 0.0
    """β the slave's passivity controller added this tick [m/(N·s)]"""
    dissipated: float = 0.0
    """energy the slave's passivity controller has dissipated [J]"""


class SimRobot:
    """Mutable holder of the loop state; all maths is in the pure modules it calls."""

    def __init__(
        self,
        world: World,
        params: SimParams,
        start: Pose,
        seed: int = 0,
        goal: Vec2 | None = None,
    ) -> None:
        self.world = world
        self.params = params
        self.model = DriveModel.from_params(params.robot)
        self.gains = en.Gains.of(params.control)
        """m_v, K, B of the closed loop, for the energy ledger"""
        self.laser = Laser(world, params.laser, params.robot.laser_offset)
        self.rng = np.random.default_rng(seed)
        self.goal = goal
        self.t = 0.0
        self.ticks = 0
        self.contacts = 0
        self.contact_ticks = 0
        self.min_clearance = math.inf
        self.last_clearance = math.inf
        self.scan_ranges = np.full(len(self.laser.angles), params.laser.range_max)
        self.scan_pose: Pose = start
        self.particles = np.zeros((0, 2))
        self.laser_ticks = max(1, round(1.0 / (params.laser.rate * params.dt)))
        self.sweep = LaserSweep(self.laser, world, min(params.laser_sweep_ticks, self.laser_ticks))
        self.end = ce.initial(params.passivity)
        """the slave's channel end: observer, controller, tank (slave/channel_end.py)"""
        self.force_sent: Vec2 = (0.0, 0.0)
        """F_s of the last tick's feedback (F_o + F_v while enabled) [N, world]"""
        self.reset(start)

    name = "internal"

    def speed(self) -> tuple[float, float]:
        """(v [m/s], ω [rad/s]) now."""
        return self.state.speed(self.model)

    def fault(self) -> str:
        """The internal plant never goes away."""
        return ""

    def plant_info(self) -> tuple[str, float, float, bool]:
        """(name, rate [Hz], age of its state [s], link up): the tick is its time base."""
        return self.name, 1.0 / self.params.dt, 0.0, True

    def close(self) -> None:
        """Nothing to let go."""

    def freeze_laser(self) -> None:
        """Fault injection (``--inject-fault laser-freeze``): no new scan from now on (a sweep
        already running still completes); perception keeps the last scan's particles."""
        self.laser_ticks = 2**62

    def reset(self, pose: Pose) -> None:
        """Put the robot at rest at ``pose`` (x [m], y [m], φ [rad])."""
        if self.world.collides(*pose):
            from common.errors import TeleopError

            raise TeleopError(
                f"start pose ({pose[0]:.3f}, {pose[1]:.3f}, {math.degrees(pose[2]):.1f} deg) "
                f"puts the robot inside an obstacle of {self.world.map.name}; give a free --pose"
            )
        self.state = PlantState.at_pose(pose[0], pose[1], pose[2], self.model)
        self.look = la.initial(0.3, self.params.lookahead)
        y = self._y()
        self.target = tg.reset(y)
        self.vobs = vo.initial((pose[0], pose[1]), pose[2], self.params.virtual_obstacle)
        self._scan()
        self._ledger_reset()

    def _y(self) -> Vec2:
        phi = self.state.heading(self.model)
        L = self.look.L
        return self.state.x + L * math.cos(phi), self.state.y + L * math.sin(phi)

    def pose(self) -> Pose:
        phi = self.state.heading(self.model)
        return self.state.x, self.state.y, atan2(math.sin(phi), math.cos(phi))

    def _scan(self) -> None:
        """Take a whole scan now (at reset)."""
        if self.params.laser_sweep_ticks == 1:
            self._scan_whole(*self.pose())
            return
        self.sweep.start(*self.pose(), self.rng)
        while not self.sweep.advance():
            pass
        self._scan_done()

    def _scan_whole(self, x: float, y: float, phi: float) -> None:
        self._particles_from(self.laser.scan(x, y, phi, self.rng), (x, y, phi))

    def _scan_done(self) -> None:
        self._particles_from(self.sweep.result(), self.sweep.pose)

    def _particles_from(self, ranges: np.ndarray, pose: Pose) -> None:
        x, y, phi = pose
        self.scan_ranges = ranges
        self.scan_pose = (x, y, phi)
        sx, sy, sphi = self.laser.sensor_pose(x, y, phi)
        self.particles = closest_per_sector(
            self.scan_ranges,
            self.laser.angles,
            self.params.laser.range_max,
            (sx, sy, sphi),
            self.params.perception.sectors,
            range_min=self.params.perception.range_min,
        ).positions
        self.particle_list = [(float(a), float(b)) for a, b in self.particles.tolist()]

    def step(self, cmd: Command) -> Tick:
        """Advance one control period under ``cmd``."""
        p = self.params
        dt = p.dt
        model = self.model
        state = self.state
        phi = model.c * (state.theta_r - state.theta_l)
        cp, sp = math.cos(phi), math.sin(phi)
        wr, wl = state.omega_r, state.omega_l
        v = 0.5 * model.r * (wr + wl)
        w = model.c * (wr - wl)
        p0 = (state.x, state.y)

        new_scan = False
        if self.ticks % self.laser_ticks == 0 and self.ticks > 0:
            if p.laser_sweep_ticks == 1:
                self._scan_whole(state.x, state.y, atan2(sp, cp))
                new_scan = True
            else:
                self.sweep.start(state.x, state.y, atan2(sp, cp), self.rng)
        if self.sweep.active and self.sweep.advance():
            self._scan_done()
            new_scan = True

        # L follows the command even while disabled, so an enable edge does not start with an
        # L step that would drag the robot to re-seat y on ŷ.
        self.look = look = la.plan(self.look, cmd.L, p.lookahead, dt)
        L, Ld = look.L, look.L_dot
        y = (state.x + L * cp, state.y + L * sp)
        y_dot = ((v + Ld) * cp - L * w * sp, (v + Ld) * sp + L * w * cp)  # = Φη + L̇ e_φ
        vel_cmd = cmd.vel if cmd.enable else (0.0, 0.0)

        # The fields before the channel: the energy ledger needs them with the target step.
        fo = repulsive_force_moving(y[0], y[1], y_dot[0], y_dot[1], self.particle_list, p.repulsive)
        if p.use_virtual_obstacle:
            out_v = vo.step(self.vobs, p0, phi, v, vel_cmd, p.virtual_obstacle, dt, L)
            self.vobs = out_v.state
            fv, pv = out_v.force, out_v.position
        else:
            fv, pv = (0.0, 0.0), p0
        if self.goal is not None:
            f_g = attractive_force(y, self.goal, p.attractive)
            fg = (float(f_g[0]), float(f_g[1]))
        else:
            fg = (0.0, 0.0)
        f_s = (fo[0] + fv[0], fo[1] + fv[1]) if cmd.enable else (0.0, 0.0)

        ch = ce.step(self.end, cmd.energy_in, f_s, fo, (cp, sp), Ld, vel_cmd, cmd.enable, dt,
                     p.passivity)  # fmt: skip
        self.end = ch.end
        dd = ch.feedforward
        out: ControlOutput | None = None
        vel = acc = (0.0, 0.0)
        if cmd.enable:
            # ŷ moves with L̇ e_φ as y does: changing L (stylus deflection, eq. 19) changes
            # where the robot looks, it must not by itself move the robot.
            Ldd = look.L_ddot
            vel = (ch.flow[0] + Ld * cp, ch.flow[1] + Ld * sp)
            acc = (
                cmd.acc[0] + Ldd * cp - Ld * w * sp + dd[0],
                cmd.acc[1] + Ldd * sp + Ld * w * cp + dd[1],
            )
            self.target = tg.step(self.target, vel, acc, y, p.target, dt, y_dot)
            force = (fo[0] + fv[0] + fg[0], fo[1] + fv[1] + fg[1])
            out = control(state, self.target.ref, look, force, model, p.robot, p.control, dt)
            tau = out.tau
        else:
            self.target = tg.reset(y)
            tau = brake(state, model, p.robot, dt)

        nxt = integrated = step(state, tau, model, dt)
        nphi = model.c * (nxt.theta_r - nxt.theta_l)
        contact = self.world.collides(nxt.x, nxt.y, nphi)
        if contact:
            # MobileSim's stall: the pose is not taken and the wheels stop.
            if not self._was_contact:
                self.contacts += 1
            self.contact_ticks += 1
            nxt = PlantState(state.x, state.y, state.theta_r, state.theta_l, 0.0, 0.0)
            nphi = phi
        self._was_contact = contact
        self.state = nxt
        self.look = look_next = la.advance(look, p.lookahead, dt)
        if self.ledger is not None:  # -- energy ledger hook (slave/energy.py) --
            start = en.Point(y, y_dot, p0, (cp, sp))
            self._book(start, integrated, vel_cmd, ch.flow, vel, acc, fo, fv, fg, new_scan, out,
                       cmd.enable)  # fmt: skip
        look = look_next
        self.ticks += 1
        self.t = self.ticks * dt
        heading = atan2(math.sin(nphi), math.cos(nphi))
        if self.ticks % p.clearance_every == 0 or contact:
            self.last_clearance = 0.0 if contact else self.world.clearance(nxt.x, nxt.y, heading)
            if self.last_clearance < self.min_clearance:
                self.min_clearance = self.last_clearance

        nwr, nwl = nxt.omega_r, nxt.omega_l
        self.force_sent = f_s
        return Tick(
            self.t,
            (nxt.x, nxt.y, heading),
            (0.5 * model.r * (nwr + nwl), model.c * (nwr - nwl)),
            (nwr, nwl),
            (nxt.x + look.L * math.cos(nphi), nxt.y + look.L * math.sin(nphi)),
            self.target.ref.pos,
            look.L,
            fo,
            fv,
            fg,
            pv,
            self.vobs.engaged,
            cmd.enable,
            contact,
            new_scan,
            self.end.energy_in,
            self.end.port.observed,
            ch.coef,
            self.end.port.dissipated,
        )

    _was_contact: bool = False

    # -- energy ledger (slave/energy.py): the only code here that exists for it -------------
    ledger: en.EnergyLedger | None = None

    def _u_v(self, at: en.Point) -> float:
        """U_v [J] of the virtual obstacle with the robot at ``at``."""
        if not self.params.use_virtual_obstacle:
            return 0.0
        phi = atan2(at.e[1], at.e[0])
        return vo.potential(self.vobs, at.p0, phi, self.params.virtual_obstacle)

    def _ledger_reset(self) -> None:
        p = self.params
        if not p.energy_ledger:
            return
        start = en.point(self.state, self.look, self.model)
        args = (
            start, self.target, self.particle_list, p.repulsive, self._u_v(start), self.goal,
            p.attractive, self.gains,
        )  # fmt: skip
        self.ledger = en.initial(*args) if self.ledger is None else en.rebase(self.ledger, *args)

    def _book(
        self,
        start: en.Point,
        integrated: PlantState,
        v_s: Vec2,
        flow: Vec2,
        vel: Vec2,
        acc: Vec2,
        fo: Vec2,
        fv: Vec2,
        fg: Vec2,
        new_scan: bool,
        out: ControlOutput | None,
        enabled: bool,
    ) -> None:
        assert self.ledger is not None
        p = self.params
        end = en.point(integrated, self.look, self.model)
        # a contact stall is a new state (step); without one the plant's state is the step's
        u_v_end = self._u_v(end)
        if self.state is integrated:
            stalled, u_v_stalled = end, u_v_end
        else:
            stalled = en.point(self.state, self.look, self.model)
            u_v_stalled = self._u_v(stalled)
        u_v = (self._u_v(start), u_v_end, u_v_stalled)
        l_flow = (vel[0] - flow[0], vel[1] - flow[1]) if enabled else (0.0, 0.0)
        tick = en.TickEnergy(
            enabled, start, end, stalled, v_s, (flow[0] - v_s[0], flow[1] - v_s[1]), l_flow,
            vel, acc, self.target, fo, fv, fg, self.particle_list, new_scan, *u_v,
            self.goal, out,
        )  # fmt: skip
        self.ledger = ledger = en.book(
            self.ledger, tick, p.repulsive, p.attractive, self.gains, self.model,
            p.dt,
        )  # fmt: skip
        self.end = ce.settle(
            self.end, ledger.tick_dissipated, ledger.tick_internal, p.dt, p.passivity
        )
