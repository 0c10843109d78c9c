"""The slave's energy ledger: storage H every tick and each supply booked on its own.

The closed loop of design §6 makes the look-ahead point y a virtual mass m_v tied to the
hand target ŷ by the spring K = m_v k_P and the damper B = m_v k_D of eq. (14), with the
feed-forward ŷ̈ and the field forces F acting on it (ÿ = u). In the frame of ŷ (error
e = ŷ − y) the feed-forward cancels the frame's acceleration, which gives the storage

    H = ½ m_v |ŷ̇ − ẏ|² + ½ K |ŷ − y|² + U_o(y) + U_v(P0) + U_w(y)                    [J]

(U_o the particles' field, static part; U_v the virtual obstacle's, a function of the axle
midpoint P0; U_w the goal's) and, in continuous time with ÿ = u + c (c: what the actuator
limits cut),

    Ḣ = −F_s·v_s − F_s·δ − F_o·L̇e_φ − F_w·ŷ̇ + m_v ė·(d ŷ̇/dt − ŷ̈) − m_v c·ė − B|ė|² + F_b·ẏ

(F_s = F_o + F_v the force sent, v_s the ŷ̇ received, δ = β F_s the slave's passivity
controller, L̇e_φ the L port, F_b = F_o − ∇U_o the braking part of the moving field). A tick
books each term with the discrete form that makes the balance exact to O(dt³) (midpoint
velocities), plus every discrete event as its own supply: a scan's new particles and the
virtual obstacle's updates (ΔU at fixed y), the leash, a contact stall, the brake while
disabled, a pose reset. ``sampling`` is what the 1 kHz sample-and-hold itself adds (field
and spring forces held over a tick while y moves, the plant's torques held while η and φ
change); each of its parts has its own formula, see :func:`book`. What is left,

    unbooked = H(t) − H(0) − Σ supplies,

is the residual the ledger cannot explain (the trapezoid error of the y displacement and
rounding when nothing is missing). docs/passivity.md has the derivation. Pure: frozen state,
``book`` returns a new ledger. World frame; SI units.
"""

from __future__ import annotations

import dataclasses
import math
from math import hypot

from slave.control import ControlOutput, ControlParams, Lookahead
from slave.dynamics import DriveModel, PlantState
from slave.field_energy import attractive_energy, repulsive_energy
from slave.potential import AttractiveParams, RepulsiveParams
from slave.target import TargetState

Vec2 = tuple[float, float]

SUPPLIES = (
    "channel", "controller", "l_port", "goal", "scan", "lock", "feedforward", "limits",
    "leash", "contact", "brake", "reset", "damper", "field_braking", "sampling",
)  # fmt: skip
"""The ledger's supply columns, in the order of :attr:`EnergyLedger.supplies` [J]."""


@dataclasses.dataclass(frozen=True, slots=True)
class Point:
    """The look-ahead point of a plant state: y [m] and ẏ [m/s], P0 [m] and e_φ (world)."""

    y: Vec2
    yd: Vec2
    p0: Vec2
    e: Vec2


def point(state: PlantState, look: Lookahead, model: DriveModel) -> Point:
    """y = P0 + L e_φ and ẏ = (v + L̇) e_φ + L ω e_φ⊥ of ``state`` with ``look``."""
    phi = model.c * (state.theta_r - state.theta_l)
    cp, sp = math.cos(phi), math.sin(phi)
    v = 0.5 * model.r * (state.omega_r + state.omega_l)
    w = model.c * (state.omega_r - state.omega_l)
    L, Ld = look.L, look.L_dot
    return Point(
        (state.x + L * cp, state.y + L * sp),
        ((v + Ld) * cp - L * w * sp, (v + Ld) * sp + L * w * cp),
        (state.x, state.y),
        (cp, sp),
    )


@dataclasses.dataclass(frozen=True, slots=True)
class TickEnergy:
    """What one slave tick did, as the ledger needs it (world frame)."""

    enabled: bool
    start: Point
    """y, ẏ at the tick's start (the plant state it started from, L and L̇ of the tick)"""
    end: Point
    """after the plant step, before a contact stall"""
    stalled: Point
    """after the stall (``end`` itself, the same object, without contact)"""
    v_s: Vec2
    """ŷ̇ as received (zero while disabled) [m/s]"""
    delta: Vec2
    """the slave's passivity controller's change of ŷ̇, β F_s [m/s]"""
    l_flow: Vec2
    """L̇ e_φ added to ŷ̇ [m/s]"""
    w_pre: Vec2
    """ŷ̇ handed to the target step (v_s + δ + L̇e_φ) [m/s]"""
    a_pre: Vec2
    """ŷ̈ handed to the target step [m/s²]"""
    target: TargetState
    """ŷ, ŷ̇, ŷ̈ after the step (leashed)"""
    f_o: Vec2
    """field force applied (moving pseudo-distance) [N]"""
    f_v: Vec2
    """virtual obstacle force applied [N]"""
    f_g: Vec2
    """goal force applied [N]"""
    particles: list[tuple[float, float]]
    new_scan: bool
    u_v_start: float
    """U_v at the start's P0 with the virtual obstacle's state of this tick [J]"""
    u_v_end: float
    """U_v at the end's P0 [J]"""
    u_v_stalled: float
    goal: Vec2 | None
    control: ControlOutput | None
    """None while disabled"""


@dataclasses.dataclass(frozen=True, slots=True)
class EnergyLedger:
    """Storage and booked supplies since the start [J]; see the module docstring."""

    h0: float
    h: float
    """H at the end of the last tick"""
    target_pos: Vec2
    target_vel: Vec2
    u_o: float
    """U_o at the last tick's end point, with the particles of that tick [J]"""
    f_static: Vec2
    """−∇U_o there [N]"""
    u_v: float
    u_g: float
    goal: Vec2 | None
    supplies: tuple[float, ...]
    """cumulative supplies by :data:`SUPPLIES` [J]"""
    unbooked_max: float = 0.0
    """largest |H − H0 − Σ supplies| so far [J]"""
    ticks: int = 0
    tick_internal: float = 0.0
    """this tick's supplies other than the channel's ports, the dissipation and a reset [J]"""
    tick_dissipated: float = 0.0
    """this tick's dissipation by the PD damper and the braking field (≥ 0 mostly) [J]"""

    @property
    def booked(self) -> float:
        return math.fsum(self.supplies)

    @property
    def unbooked(self) -> float:
        """H − H(0) − Σ supplies [J]."""
        return self.h - self.h0 - self.booked

    def supply(self, name: str) -> float:
        return self.supplies[SUPPLIES.index(name)]


@dataclasses.dataclass(frozen=True, slots=True)
class Gains:
    """m_v [kg], K = m_v k_P [N/m], B = m_v k_D [N·s/m] of the closed loop."""

    m: float
    k: float
    b: float

    @classmethod
    def of(cls, params: ControlParams) -> Gains:
        m = params.virtual_mass
        return cls(m, m * params.kp, m * params.kd)


def _storage_pd(g: Gains, w: Vec2, yd: Vec2, pos: Vec2, y: Vec2) -> float:
    dx, dy = w[0] - yd[0], w[1] - yd[1]
    ex, ey = pos[0] - y[0], pos[1] - y[1]
    return 0.5 * g.m * (dx * dx + dy * dy) + 0.5 * g.k * (ex * ex + ey * ey)


def initial(
    start: Point,
    target: TargetState,
    particles: list[tuple[float, float]],
    rep: RepulsiveParams,
    u_v: float,
    goal: Vec2 | None,
    att: AttractiveParams,
    g: Gains,
) -> EnergyLedger:
    """A ledger whose H(0) is the storage of this state."""
    u_o, fx, fy = repulsive_energy(start.y[0], start.y[1], particles, rep)
    u_g = attractive_energy(start.y, goal, att)
    h = _storage_pd(g, target.ref.vel, start.yd, target.ref.pos, start.y) + u_o + u_v + u_g
    zero = tuple(0.0 for _ in SUPPLIES)
    return EnergyLedger(h, h, target.ref.pos, target.ref.vel, u_o, (fx, fy), u_v, u_g, goal, zero)


def rebase(
    ledger: EnergyLedger,
    start: Point,
    target: TargetState,
    particles: list[tuple[float, float]],
    rep: RepulsiveParams,
    u_v: float,
    goal: Vec2 | None,
    att: AttractiveParams,
    g: Gains,
) -> EnergyLedger:
    """The ledger after a pose reset: the jump of H is booked as ``reset``."""
    fresh = initial(start, target, particles, rep, u_v, goal, att, g)
    sup = list(ledger.supplies)
    sup[SUPPLIES.index("reset")] += fresh.h - ledger.h
    return dataclasses.replace(fresh, h0=ledger.h0, supplies=tuple(sup))


def _dot(a: Vec2, b: Vec2) -> float:
    return a[0] * b[0] + a[1] * b[1]


def _sub(a: Vec2, b: Vec2) -> Vec2:
    return a[0] - b[0], a[1] - b[1]


def _mid(a: Vec2, b: Vec2) -> Vec2:
    return 0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])


def book(
    ledger: EnergyLedger,
    tick: TickEnergy,
    rep: RepulsiveParams,
    att: AttractiveParams,
    g: Gains,
    model: DriveModel,
    dt: float,
) -> EnergyLedger:
    """The ledger after one tick of ``dt`` [s] (see the module docstring for the terms)."""
    s0, s1, s2 = tick.start, tick.end, tick.stalled
    y0 = s0.y
    # -- events at the start point: new particles, the virtual obstacle's step, a new goal
    u_o, f_st = ledger.u_o, ledger.f_static
    scan = 0.0
    if tick.new_scan:
        u_new, fx, fy = repulsive_energy(y0[0], y0[1], tick.particles, rep)
        scan = u_new - u_o
        u_o, f_st = u_new, (fx, fy)
    lock = tick.u_v_start - ledger.u_v
    goal = 0.0
    u_g = ledger.u_g
    if tick.goal != ledger.goal:
        u_g_new = attractive_energy(y0, tick.goal, att)
        goal = u_g_new - u_g
        u_g = u_g_new
    h_events = ledger.h + scan + lock + goal

    ref = tick.target.ref
    pos1, w = ref.pos, ref.vel
    u_o1, fx1, fy1 = repulsive_energy(s1.y[0], s1.y[1], tick.particles, rep)
    u_g1 = attractive_energy(s1.y, tick.goal, att)
    h_end = _storage_pd(g, w, s1.yd, pos1, s1.y) + u_o1 + tick.u_v_end + u_g1

    channel = controller = l_port = feedforward = limits = leash = 0.0
    brake = damper = braking = sampling = 0.0
    if not tick.enabled or tick.control is None:
        brake = h_end - h_events  # not the closed loop: the stop owns the whole change
    else:
        m, k, b = g.m, g.k, g.b
        w_prev, pos0 = ledger.target_vel, ledger.target_pos
        d0 = _sub(w_prev, s0.yd)  # ė at the boundary, before the ŷ̇ update
        r = _sub(w, s0.yd)  # after it
        d1 = _sub(w, s1.yd)  # after the plant step
        rd = _mid(r, d1)  # midpoint of ė over the plant step
        dr = _mid(d0, r)  # midpoint of ė over the ŷ̇ update
        dy = _sub(s1.y, y0)
        e0 = _sub(pos0, y0)
        e_free = (e0[0] + w[0] * dt, e0[1] + w[1] * dt)
        e1 = _sub(pos1, y0)
        e2 = _sub(pos1, s1.y)
        w_cut = _sub(w, tick.w_pre)
        a_cut = _sub(ref.acc, tick.a_pre)
        f_s = (tick.f_o[0] + tick.f_v[0], tick.f_o[1] + tick.f_v[1])
        # ports: the power of each force on the hand target's motion
        channel = -_dot(f_s, tick.v_s) * dt
        controller = -_dot(f_s, tick.delta) * dt
        l_port = -_dot(tick.f_o, tick.l_flow) * dt
        goal -= _dot(tick.f_g, tick.w_pre) * dt
        leash = -_dot((f_s[0] + tick.f_g[0], f_s[1] + tick.f_g[1]), w_cut) * dt
        # ŷ̇ changes against the feed-forward that should have produced them
        feedforward = m * (_dot(dr, _sub(tick.w_pre, w_prev)) - _dot(rd, tick.a_pre) * dt)
        leash += m * (_dot(dr, w_cut) - _dot(rd, a_cut) * dt)
        leash += 0.5 * k * (_dot(e1, e1) - _dot(e_free, e_free))
        damper = -b * _dot(rd, r) * dt
        # the actuator limits: c = Φ(μ − μ_raw), as an acceleration of y
        out = tick.control
        c_vec = _cut(out, s0, model)
        limits = -m * _dot(rd, c_vec) * dt
        # sample-and-hold: the held spring, field and torques against the exact changes
        ydd = (out.u[0] + c_vec[0], out.u[1] + c_vec[1])
        eps = (s1.yd[0] - s0.yd[0] - ydd[0] * dt, s1.yd[1] - s0.yd[1] - ydd[1] * dt)
        spring_zoh = k * (
            _dot(_mid(e0, e_free), w) * dt - _dot(_mid(e1, e2), dy) - _dot(rd, e1) * dt
        )
        f_b = _sub(tick.f_o, f_st)
        braking = _dot(f_b, dy)
        field_zoh = (u_o1 - u_o) + _dot(f_st, dy)
        dy_l = (dy[0] - tick.l_flow[0] * dt, dy[1] - tick.l_flow[1] * dt)
        vo_zoh = (tick.u_v_end - tick.u_v_start) + _dot(tick.f_v, dy_l)
        goal_zoh = (u_g1 - u_g) + _dot(tick.f_g, dy)
        plant_zoh = -m * _dot(rd, eps)
        sampling = spring_zoh + field_zoh + vo_zoh + goal_zoh + plant_zoh

    contact = 0.0
    u_o_next, f_next = u_o1, (fx1, fy1)
    u_v_next, u_g_next = tick.u_v_end, u_g1
    if s2 is not s1:  # stalled by a contact (the caller passes ``end`` itself otherwise)
        u_o2, fx2, fy2 = repulsive_energy(s2.y[0], s2.y[1], tick.particles, rep)
        u_g2 = attractive_energy(s2.y, tick.goal, att)
        h_stalled = _storage_pd(g, w, s2.yd, pos1, s2.y) + u_o2 + tick.u_v_stalled + u_g2
        contact = h_stalled - h_end
        h_end = h_stalled
        u_o_next, f_next, u_v_next, u_g_next = u_o2, (fx2, fy2), tick.u_v_stalled, u_g2

    tick_sup = (
        channel, controller, l_port, goal, scan, lock, feedforward, limits, leash, contact,
        brake, 0.0, damper, braking, sampling,
    )  # fmt: skip
    supplies = tuple([a + s for a, s in zip(ledger.supplies, tick_sup, strict=True)])
    booked = math.fsum(supplies)
    worst = max(ledger.unbooked_max, abs(h_end - ledger.h0 - booked))
    internal = scan + lock + goal + feedforward + limits + leash + contact + brake + sampling
    return EnergyLedger(
        ledger.h0,
        h_end,
        pos1,
        w,
        u_o_next,
        f_next,
        u_v_next,
        u_g_next,
        tick.goal,
        supplies,
        worst,
        ledger.ticks + 1,
        internal,
        -(damper + braking),
    )


def _cut(out: ControlOutput, s0: Point, model: DriveModel) -> Vec2:
    """Φ(μ − μ_raw): what the actuator limits took off the commanded ÿ [m/s²]."""
    dr = out.mu[0] - out.mu_raw[0]
    dl = out.mu[1] - out.mu_raw[1]
    dv = 0.5 * model.r * (dr + dl)
    dw = model.c * (dr - dl)
    # L ω̇ e_φ⊥ with L = |y − P0|
    L = hypot(s0.y[0] - s0.p0[0], s0.y[1] - s0.p0[1])
    cp, sp = s0.e
    return dv * cp - L * dw * sp, dv * sp + L * dw * cp
