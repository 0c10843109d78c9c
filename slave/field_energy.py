"""Potentials of the fields the slave's loop applies, as plain floats (the energy ledger's).

:mod:`slave.potential` gives the forces the 1 kHz loop applies; the energy ledger
(:mod:`slave.energy`) also needs the potential each force derives from, at the same points,
every tick. This module evaluates, in one pass over the particles,

* ``U_o(p)``: the sum of :func:`slave.potential.repulsive_potential` over the particles
  (eq. 16 shifted to be C¹ at the influence radius and linear below the floor), and
* ``F_s(p) = −∇U_o(p)``: the *static* resultant force, i.e. what
  :func:`slave.potential.repulsive_force_moving` gives at rest;

the attractive potential U_w of eq. (15) (quadratic core), and the potential of the virtual
obstacle's particle (same formula, its own parameters). World frame; metres, newtons,
joules. Pure: no I/O, no numpy in the per-tick paths.
"""

from __future__ import annotations

import math
from math import hypot

from slave.potential import (
    COINCIDENT_DIRECTION,
    AttractiveParams,
    RepulsiveParams,
    _constants,
)

Vec2 = tuple[float, float]


def repulsive_energy(
    px: float, py: float, particles: list[tuple[float, float]], params: RepulsiveParams
) -> tuple[float, float, float]:
    """(U_o [J], F_s,x [N], F_s,y [N]) of the particles' field at the point (px, py) [m].

    U_o is the sum of the particles' :func:`~slave.potential.repulsive_potential` and
    (F_s,x, F_s,y) = −∇U_o, which equals ``repulsive_force_moving`` at zero velocity.
    """
    c = _constants(params)
    margin, k_floor, infl, reach_sq = c.margin, c.k_floor, c.influence, c.reach_sq
    gain, gain_alpha, neg_alpha, shift = c.gain, c.gain_alpha, c.neg_alpha, c.shift
    u_shift, floor_mag = c.u_shift, c.floor_mag
    u = fx = fy = 0.0
    for qx, qy in particles:
        dx = px - qx
        dy = py - qy
        d_sq = dx * dx + dy * dy
        if d_sq >= reach_sq:
            continue
        d = math.sqrt(d_sq)
        k_raw = d - margin
        if k_raw >= infl:
            continue
        K = k_raw if k_raw > k_floor else k_floor
        e = math.exp(neg_alpha * K)
        u += gain * e / K - u_shift + shift * (K - infl)
        if k_raw < k_floor:
            u += floor_mag * (k_floor - k_raw)
        if d <= 1e-12:
            fx += floor_mag * COINCIDENT_DIRECTION[0]
            fy += floor_mag * COINCIDENT_DIRECTION[1]
            continue
        s = ((gain + gain_alpha * K) * e / (K * K) - shift) / d
        if s > 0.0:
            fx += s * dx
            fy += s * dy
    return u, fx, fy


def attractive_energy(p: Vec2, goal: Vec2 | None, params: AttractiveParams) -> float:
    """U_w [J] of eq. (15) with its quadratic core at ``p`` [m]; 0 without a goal."""
    if goal is None:
        return 0.0
    dist = hypot(p[0] - goal[0], p[1] - goal[1])
    if dist < params.radius:
        return 0.5 * params.gain / params.radius * dist * dist
    return params.gain * (dist - 0.5 * params.radius)


def repulsive_energy_1d(distance: float, params: RepulsiveParams) -> tuple[float, float]:
    """(U [J], f = −dU/d(distance) [N]) of one particle at a signed ``distance`` [m].

    The same potential as one particle of :func:`repulsive_energy` at that distance, and for
    a distance below the floor (negative too) its linear continuation with the floor force.
    """
    c = _constants(params)
    if distance >= c.reach:
        return 0.0, 0.0
    k_raw = distance - c.margin
    K = k_raw if k_raw > c.k_floor else c.k_floor
    e = math.exp(c.neg_alpha * K)
    u = c.gain * e / K - c.u_shift + c.shift * (K - c.influence)
    if k_raw < c.k_floor:
        return u + c.floor_mag * (c.k_floor - k_raw), c.floor_mag
    f = (c.gain + c.gain_alpha * K) * e / (K * K) - c.shift
    return u, f if f > 0.0 else 0.0
