"""The slave's closed loop on a robot behind the ARIA protocol (``teleop slave --plant aria``).

The same loop as :class:`slave.sim.SimRobot` — L shaped from the command, the hand target ŷ
leashed to y, the obstacle field from the closest point per laser sector on y, the virtual
obstacle, the channel's passivity end — with a velocity-commanded robot as the plant
(MobileSim/AMRISim, a real Pioneer): the kinematic look-ahead law of
:mod:`slave.kinematic` turns all that into (v, ω), which :class:`slave.aria.AriaConnection`
sends at most every 20 ms (the newest wins).

Between the robot's status packets (SIPs: every 100 ms stock, 20 ms with a fast build) the
loop runs at 1 kHz on the *predicted* pose: dead reckoning with the commanded velocities at
the robot's acceleration limits, corrected at each SIP and the correction blended in over
``kinematic.blend`` so the force the operator feels does not step. Odometry is placed in the
map at the session's origin (the start pose, or the last known pose after a reconnection); on
a simulator the true pose is put there too (SIM_SET_POSE).

Safety stays at the slave: any stop sends zero velocity and STOP at once (AMRISim does not
stop on its own watchdog, measured); the robot or simulator gone is a ``link_down`` fault for
the supervisor, and a reconnection needs a fresh deadman edge (the odometry restarted).
"""

from __future__ import annotations

import dataclasses
import logging
import math

import numpy as np

from common.config import param, validate
from common.errors import TeleopError
from slave import channel_end as ce
from slave import lookahead as la
from slave import target as tg
from slave import virtual_obstacle as vo
from slave.aria import AriaConnection, AriaParams, Snapshot
from slave.kinematic import KinematicParams, blend, compose, predict, velocity_command
from slave.perception import closest_per_sector
from slave.potential import repulsive_force_moving
from slave.sim import Command, SimParams, Tick
from slave.world import World

log = logging.getLogger("slave")

Vec2 = tuple[float, float]
Pose = tuple[float, float, float]

LINK_DOWN = "link_down"
"""Supervisor fault while the robot or simulator is unreachable."""
SIMULATORS = ("AMRISim", "MobileSim")
"""Robot names (SYNC2 reply) of simulators: their true pose can be set (SIM_SET_POSE)."""

ATTEMPT_GRACE = 2.0
"""How long past the connect deadline a start waits for the link's attempt to say why it
failed [s] (the attempt's own deadline is alike; on a busy box it can end later)."""


@dataclasses.dataclass(frozen=True, slots=True)
class AriaPlantParams:
    """Everything ``--plant aria`` adds (one TOML table ``aria_plant``)."""

    connect_timeout: float = param(
        10.0, 1.0, 120.0, doc="the first connection must come within this, else exit [s]"
    )
    kinematic: KinematicParams = dataclasses.field(default_factory=KinematicParams)
    aria: AriaParams = dataclasses.field(default_factory=AriaParams)

    def __post_init__(self) -> None:
        validate(self, "aria_plant.")


class _Laser:
    """The angles of the robot's laser, for the ``scan`` message (laser frame [rad])."""

    def __init__(self, angles: np.ndarray) -> None:
        self.angles = angles


class AriaRobot:
    """A robot over ARIA as the slave's closed loop; the interface of :class:`SimRobot`."""

    name = "aria"

    def __init__(
        self,
        world: World,
        params: SimParams,
        start: Pose,
        endpoint: str,
        plant: AriaPlantParams | None = None,
    ) -> None:
        self.world = world
        self.params = params
        self.plant = plant if plant is not None else AriaPlantParams()
        self.endpoint = endpoint
        robot = params.robot
        self.limits = (robot.accel, robot.decel, robot.turn_accel)
        self.conn = AriaConnection(endpoint, self.plant.aria)
        if not self.conn.wait_generation(0, self.plant.connect_timeout):
            # the attempt in flight has a deadline like ours: let it end and say why
            why = self.conn.wait_attempt(ATTEMPT_GRACE)
            if not self.conn.link_up:
                self.conn.close()
                raise TeleopError(
                    f"no ARIA robot answered at {endpoint} within "
                    f"{self.plant.connect_timeout:g} s: "
                    + (why or "check that AMRISim/MobileSim runs there (or the robot's serial "
                       "port and baud rate) and that nothing else is connected")
                )  # fmt: skip
        self.laser = _Laser(np.linspace(-math.pi / 2, math.pi / 2, 181))
        self.ticks = 0
        self.t = 0.0
        self.contacts = 0
        self.min_clearance = math.inf
        self.last_clearance = math.inf
        self.scan_ranges = np.full(181, 32.767)
        self.scan_pose: Pose = start
        self.particles = np.zeros((0, 2))
        self.particle_list: list[Vec2] = []
        self.goal: Vec2 | None = None
        self.origin: Pose = start
        """The map pose of the odometry's (0, 0, 0) this session."""
        self._generation = 0
        self._sip_seq = -1
        self._scan_t = -math.inf
        self._stalled = False
        self._command: Vec2 = (0.0, 0.0)
        self._measured: Pose = start
        self._measured_speed: Vec2 = (0.0, 0.0)
        self._shown: Pose = start
        self.simulator = False
        self.status_hz = 0.0
        self.status_age = math.inf
        self.force_sent: Vec2 = (0.0, 0.0)
        self._started = False
        self.reset(start)
        self._started = True

    # -- what SlaveStep and the node read ----------------------------------------------------

    def pose(self) -> Pose:
        x, y, phi = self._shown
        return x, y, math.atan2(math.sin(phi), math.cos(phi))

    def speed(self) -> Vec2:
        """(v [m/s], ω [rad/s]) as predicted now."""
        return self._measured_speed

    def fault(self) -> str:
        """A stop the supervisor must apply: the robot unreachable."""
        return "" if self.conn.link_up else LINK_DOWN

    def plant_info(self) -> tuple[str, float, float, bool]:
        """(name, status rate [Hz], age of the newest status [s], link up)."""
        return self.name, self.status_hz, self.status_age, self.conn.link_up

    def freeze_laser(self) -> None:
        """Fault injection: not on a real laser."""
        log.warning("laser-freeze is not injectable on --plant aria")

    def close(self) -> None:
        """Stop the robot, STOP and CLOSE the session."""
        self.conn.stop()
        self.conn.close()

    def reset(self, pose: Pose) -> None:
        """Put the robot at ``pose``: a simulator's true pose (SIM_SET_POSE) and the map
        origin of the odometry; a real robot cannot be moved, only re-origined."""
        if self._started and not self.simulator:
            raise TeleopError("a real robot cannot be put back: drive it there")
        if self.world.collides(*pose):
            raise TeleopError(
                f"start pose ({pose[0]:.3f}, {pose[1]:.3f}, {math.degrees(pose[2]):.1f} deg) "
                f"puts the robot inside an obstacle of {self.world.map.name}; give a free --pose"
            )
        snap = self.conn.latest()
        self._new_session(snap, pose)
        self.look = la.initial(0.3, self.params.lookahead)
        self.target = tg.reset(self._y(self._shown, self.look.L))
        self.vobs = vo.initial(pose[:2], pose[2], self.params.virtual_obstacle)
        self.end = ce.initial(self.params.passivity)

    def _new_session(self, snap: Snapshot, origin: Pose) -> None:
        """A (new) session: odometry restarts at 0 here; place it in the map at ``origin``."""
        self._generation = snap.generation
        client = self.conn.client
        self.simulator = client is not None and client.identity.name in SIMULATORS
        odo: Pose = (0.0, 0.0, 0.0)
        if snap.status is not None:
            odo = snap.status.pose
        if self.simulator and client is not None:
            client.sim_set_pose(*origin)
        # the odometry's current reading is the map's origin: origin ⊖ odo as the frame
        c, s = math.cos(origin[2] - odo[2]), math.sin(origin[2] - odo[2])
        self.origin = (
            origin[0] - (c * odo[0] - s * odo[1]),
            origin[1] - (s * odo[0] + c * odo[1]),
            origin[2] - odo[2],
        )
        self._measured = self._shown = origin
        self._measured_speed = (0.0, 0.0)
        self._sip_seq = snap.status.seq if snap.status is not None else -1
        log.info(
            "ARIA robot %s session %d: odometry placed at (%.2f, %.2f, %.1f deg)%s",
            self.endpoint,
            snap.generation,
            *origin[:2],
            math.degrees(origin[2]),
            " (simulator: true pose set)" if self.simulator else "",
        )

    # -- the tick -----------------------------------------------------------------------------

    def _y(self, pose: Pose, L: float) -> Vec2:
        return pose[0] + L * math.cos(pose[2]), pose[1] + L * math.sin(pose[2])

    def _observe(self, snap: Snapshot) -> bool:
        """Take a new session, status or scan from the link; True if a new scan came."""
        if snap.generation != self._generation and snap.link_up:
            self._new_session(snap, self.pose())
        st = snap.status
        self.status_age = snap.status_age
        if snap.sip_period:
            self.status_hz = 1.0 / snap.sip_period
        if st is not None and st.seq != self._sip_seq:
            self._sip_seq = st.seq
            self._measured = compose(self.origin, st.pose)
            self._measured_speed = (st.v, st.w)
            stalled = st.sip.stall_left or st.sip.stall_right
            if stalled and not self._stalled:
                self.contacts += 1
            self._stalled = stalled
        sc = snap.scan
        if sc is None or sc.t == self._scan_t:
            return False
        self._scan_t = sc.t
        pose = compose(self.origin, sc.pose)
        self.scan_ranges, self.scan_pose = sc.ranges, pose
        self.laser = _Laser(sc.angles)
        p = self.params
        self.particles = closest_per_sector(
            sc.ranges, sc.angles, 32.767, pose, p.perception.sectors,
            range_min=p.perception.range_min,
        ).positions  # fmt: skip
        self.particle_list = [(float(a), float(b)) for a, b in self.particles.tolist()]
        return True

    def step(self, cmd: Command) -> Tick:
        """One control period under ``cmd``: predict, field, kinematic law, command."""
        p, dt = self.params, self.params.dt
        new_scan = self._observe(self.conn.latest())
        # dead reckoning to now, from the last SIP, blending the correction in
        self._measured, self._measured_speed = predict(
            self._measured, self._measured_speed, self._command, self.limits, dt
        )
        tau = self.plant.kinematic.blend
        fraction = 1.0 if tau <= 0.0 else min(1.0, dt / tau)
        shown, _ = predict(self._shown, self._measured_speed, self._command, self.limits, dt)
        self._shown = blend(shown, self._measured, fraction)
        x, y0, phi = self._shown
        v, w = self._measured_speed
        cp, sp = math.cos(phi), math.sin(phi)
        self.look = look = la.plan(self.look, cmd.L, p.lookahead, dt)
        L, Ld = look.L, look.L_dot
        y = (x + L * cp, y0 + L * sp)
        y_dot = ((v + Ld) * cp - L * w * sp, (v + Ld) * sp + L * w * cp)
        vel_cmd = cmd.vel if cmd.enable else (0.0, 0.0)
        fo = repulsive_force_moving(y[0], y[1], y_dot[0], y_dot[1], self.particle_list, p.repulsive)
        if p.use_virtual_obstacle:
            out_v = vo.step(self.vobs, (x, y0), phi, v, vel_cmd, p.virtual_obstacle, dt, L)
            self.vobs = out_v.state
            fv, pv = out_v.force, out_v.position
        else:
            fv, pv = (0.0, 0.0), (x, y0)
        f_s = (fo[0] + fv[0], fo[1] + fv[1]) if cmd.enable else (0.0, 0.0)
        ch = ce.step(self.end, cmd.energy_in, f_s, fo, (cp, sp), Ld, vel_cmd, cmd.enable, dt,
                     p.passivity)  # fmt: skip
        self.end = ch.end
        if cmd.enable and self.conn.link_up:
            vel = (ch.flow[0] + Ld * cp, ch.flow[1] + Ld * sp)
            acc = (cmd.acc[0], cmd.acc[1])
            self.target = tg.step(self.target, vel, acc, y, p.target, dt, y_dot)
            ref = self.target.ref
            robot = p.robot
            self._command = velocity_command(
                y, ref.pos, ref.vel, L, Ld, (cp, sp), f_s, self.plant.kinematic,
                robot.max_speed, robot.max_turn_rate,
            )  # fmt: skip
            self.conn.command(*self._command)
        else:
            self.target = tg.reset(y)
            self._command = (0.0, 0.0)
            self.conn.stop()  # zero velocity and STOP at once (repeats are not re-sent)
        self.look = la.advance(look, p.lookahead, dt)
        self.ticks += 1
        self.t = self.ticks * dt
        heading = math.atan2(sp, cp)
        if self.ticks % p.clearance_every == 0:
            self.last_clearance = self.world.clearance(x, y0, heading)
            self.min_clearance = min(self.min_clearance, self.last_clearance)
        self.force_sent = f_s
        r = p.robot.wheel_radius
        wheel = (v + w * p.robot.half_track) / r, (v - w * p.robot.half_track) / r
        return Tick(
            self.t,
            (x, y0, heading),
            (v, w),
            wheel,
            (x + self.look.L * cp, y0 + self.look.L * sp),
            self.target.ref.pos,
            self.look.L,
            fo,
            fv,
            (0.0, 0.0),
            pv,
            self.vobs.engaged,
            cmd.enable,
            self._stalled,
            new_scan,
            self.end.energy_in,
            self.end.port.observed,
            ch.coef,
            self.end.port.dissipated,
        )
