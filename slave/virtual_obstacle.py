"""The virtual obstacle behind the robot and its lock (paper eq. 20–21, design §7).

A repulsive particle P_v acts on the robot so that it is never driven backward (the look-ahead
controller's zero dynamics are unstable in reverse, design §4). Its pseudo-distance is the
distance from the axle midpoint P0 to P_v (paper: "the distance of the virtual obstacle to the
center mass"). While unlocked it follows the robot out of the field's reach,

    P_follow = P0 − k_v e_φ,

and once locked it becomes a wall behind the robot: its pseudo-distance is how far P0 is from
the lock's axle midpoint P0_l, along the robot's heading, plus σ k_v,

    K = σ k_v + (P0 − P0_l) · e_φ,

so that backing up by d in *any* heading brings it d closer (eq. 21's point P_lock =
P0_l − σ k_v e_φl is the same for the heading of the lock; a point would stop resisting once
the zero dynamics turn the robot, and let it back up sideways past it).

**Lock with hysteresis.** With s = (ŷ̇ · e_φ) / (|ŷ̇| + v_ε) ∈ (−1, 1) the normalised forward
component of the command (eq. 21's ``atan(y_r/x_r)`` is undefined at x_r = 0 and mirrors left
and right; s is smooth everywhere), the lock engages once s < ``engage_below`` (clearly
backward) *and* the robot has slowed below ``hold_speed`` (locking while still rolling forward
would make the particle chase the robot). It releases only after its force has faded to zero
and the command has pointed clearly forward (s > ``release_above``) for ``release_dwell``: a
zero command, a jittering stylus at the centre or a short overshoot do not toggle it.

**Force ramped by a gain.** Eq. 21 blends the particle's *position* between P_follow and
P_lock with the command; a particle that swings in does work on the robot (0.133 J at 0.135 m
each time) and a step of the switch is a step of force. Here the particle stays at P_lock and
its force is scaled by a gain ρ ∈ [0, 1] that follows how hard the command points backward,
ρ* = clip(−(ŷ̇ · e_φ) / ``full_speed``, 0, 1), at a rate of at most 1/``ramp_time`` per second:
the force never steps (≤ f(σk_v)·dt/ramp_time a tick, far below the master renderer's impulse
limit), a zero command fades it out (a faint backward overshoot of the stylus gives a faint
force, not the whole 2.7 N that would push the robot forward), and the energy ρ changes
(U_v dρ) is booked by the slave's energy ledger.

**A gradient where it acts.** The potential ``U_v = ρ U(K)`` is a function of the robot's
configuration (P0, φ), not of y = P0 + L e_φ: a potential in y would move with L, which the
operator changes with the stylus (eq. 19), and let the robot back up by ΔL whenever L grows.
The force applied at y is the one that does the same work as −∇U_v on every motion the wheels
allow (v along e_φ, ω about P0): with f = −dU/dK and the lateral offset l = (P0 − P0_l)·e_φ⊥,
K̇ = v + l ω and

    F_v = ρ f (e_φ + (l / L) e_φ⊥),   so   F_v · ẏ = −dU_v/dt + F_v · L̇ e_φ.
Pure: ``step`` returns a new state.
"""

from __future__ import annotations

import dataclasses
import math
from math import hypot

from common.config import param, validate
from slave.field_energy import repulsive_energy_1d
from slave.potential import RepulsiveParams

Vec2 = tuple[float, float]


def _default_field() -> RepulsiveParams:
    # f(σ k_v = 0.06 m) ≈ 2.7 N, 6.1 N 2 cm closer and 11 N 3 cm closer (what the loop pulls
    # with before the leash is taut: the lock holds within 3 cm even without the no-reverse
    # floor); zero beyond 0.30 m (< k_v).
    return RepulsiveParams(gain=0.01, alpha=2.0, margin=0.0, k_min=0.005, influence=0.30)


@dataclasses.dataclass(frozen=True, slots=True)
class VirtualObstacleParams:
    """Geometry, lock and ramp of the virtual obstacle."""

    follow_distance: float = param(0.45, 0.01, 5.0, doc="k_v: P_follow behind P0 [m]")
    sigma: float = param(
        2.0 / 15.0, 0.0, 1.0, lo_open=True, hi_open=True, doc="σ: lock at σ k_v [1]"
    )
    speed_epsilon: float = param(0.02, 1e-6, 1.0, doc="v_ε regularising s near |ŷ̇| = 0 [m/s]")
    hold_speed: float = param(0.02, 0.0, 1.0, doc="engage the lock below this speed [m/s]")
    engage_below: float = param(
        -0.5, -1.0, 0.0, hi_open=True, doc="engage once the command's s is below this [1]"
    )
    release_above: float = param(
        0.5, 0.0, 1.0, hi_open=True, doc="release once s stays above this, force faded [1]"
    )
    release_dwell: float = param(0.3, 0.0, 10.0, doc="how long s must stay above it [s]")
    full_speed: float = param(
        0.25, 0.0, 5.0, lo_open=True, doc="full force once ŷ̇ points back this fast [m/s]"
    )
    ramp_time: float = param(0.15, 0.0, 10.0, lo_open=True, doc="force gain 0 -> 1 in [s]")
    field: RepulsiveParams = dataclasses.field(default_factory=_default_field)
    """repulsive field of the particle (margin 0: K is the distance P0–P_v)"""

    def __post_init__(self) -> None:
        validate(self, "virtual_obstacle.")
        reach = self.field.margin + self.field.influence
        if self.follow_distance <= reach:
            from common.errors import ConfigError

            raise ConfigError(
                f"virtual_obstacle.follow_distance = {self.follow_distance!r} must exceed the "
                f"field's reach margin + influence = {reach!r}: following must exert no force"
            )


@dataclasses.dataclass(frozen=True, slots=True)
class VirtualObstacleState:
    """Lock state (world frame)."""

    anchor: Vec2
    """P0_l, the axle midpoint at the lock [m] (while unlocked: P_follow)"""
    engaged: bool
    """True while the lock is held"""
    gain: float = 0.0
    """ρ ∈ [0, 1]: the share of the particle's force applied"""
    quiet: float = 0.0
    """how long the force has been zero with the command clearly forward [s]"""


@dataclasses.dataclass(frozen=True, slots=True)
class VirtualObstacleOutput:
    state: VirtualObstacleState
    position: Vec2
    """P_v [m], world frame: P_follow, or the wall's point K behind P0 while locked"""
    weight: float
    """1 − ρ ∈ [0, 1]: 1 no force (following or faded), 0 the lock's full force"""
    force: Vec2
    """F_v [N], world frame, to be applied at y"""


def forwardness(vel: Vec2, phi: float, params: VirtualObstacleParams) -> float:
    """s ∈ (−1, 1): the command's forward component in the robot frame, normalised."""
    along = vel[0] * math.cos(phi) + vel[1] * math.sin(phi)
    return along / (hypot(vel[0], vel[1]) + params.speed_epsilon)


def initial(p0: Vec2, phi: float, params: VirtualObstacleParams) -> VirtualObstacleState:
    return VirtualObstacleState(
        _behind(p0, math.cos(phi), math.sin(phi), params.follow_distance), False
    )


def distance(
    state: VirtualObstacleState, p0: Vec2, cp: float, sp: float, params: VirtualObstacleParams
) -> float:
    """K = σ k_v + (P0 − P0_l) · e_φ [m] of a locked state."""
    ax, ay = state.anchor
    return params.sigma * params.follow_distance + (p0[0] - ax) * cp + (p0[1] - ay) * sp


def step(
    state: VirtualObstacleState,
    p0: Vec2,
    phi: float,
    v: float,
    vel_cmd: Vec2,
    params: VirtualObstacleParams,
    dt: float = 1e-3,
    L: float = 0.3,
) -> VirtualObstacleOutput:
    """Update the lock for robot pose (P0 [m], φ [rad]), speed v [m/s] and command ŷ̇ [m/s]
    over a tick of ``dt`` [s]; the force acts at y = P0 + ``L`` e_φ (L [m] > 0)."""
    s = forwardness(vel_cmd, phi, params)
    cp, sp = math.cos(phi), math.sin(phi)
    engaged, anchor, rho, quiet = state.engaged, state.anchor, state.gain, state.quiet
    if not engaged and s < params.engage_below and v <= params.hold_speed:
        engaged, anchor, rho, quiet = True, p0, 0.0, 0.0
    if engaged:
        back = -(vel_cmd[0] * cp + vel_cmd[1] * sp)
        target = min(max(back / params.full_speed, 0.0), 1.0)
        rate = dt / params.ramp_time
        rho += min(max(target - rho, -rate), rate)
        quiet = quiet + dt if rho <= 0.0 and s > params.release_above else 0.0
        if quiet >= params.release_dwell:
            engaged, rho, quiet = False, 0.0, 0.0
    if not engaged:  # P_v = P_follow, outside the field's reach by construction
        follow = _behind(p0, cp, sp, params.follow_distance)
        return VirtualObstacleOutput(VirtualObstacleState(follow, False), follow, 1.0, (0.0, 0.0))
    nxt = VirtualObstacleState(anchor, True, rho, quiet)
    K = distance(nxt, p0, cp, sp, params)
    wall = _behind(p0, cp, sp, K)
    if rho <= 0.0:
        return VirtualObstacleOutput(nxt, wall, 1.0, (0.0, 0.0))
    f = rho * repulsive_energy_1d(K, params.field)[1]
    lat = ((p0[0] - anchor[0]) * -sp + (p0[1] - anchor[1]) * cp) / L
    return VirtualObstacleOutput(nxt, wall, 1.0 - rho, (f * (cp - lat * sp), f * (sp + lat * cp)))


def potential(
    state: VirtualObstacleState, p0: Vec2, phi: float, params: VirtualObstacleParams
) -> float:
    """U_v = ρ U(K) [J] of the state at axle midpoint ``p0`` [m], heading φ [rad] (0 unlocked)."""
    if not state.engaged or state.gain <= 0.0:
        return 0.0
    K = distance(state, p0, math.cos(phi), math.sin(phi), params)
    return state.gain * repulsive_energy_1d(K, params.field)[0]


def _behind(p0: Vec2, cp: float, sp: float, distance: float) -> Vec2:
    return p0[0] - distance * cp, p0[1] - distance * sp
