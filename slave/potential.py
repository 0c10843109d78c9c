"""Potential fields acting on the robot's look-ahead point (paper §4.1, design §6).

Repulsive (eq 16, 18), one small particle obstacle per sensed point ``q``::

    K    = max(|p − q| − margin, k_min)                     pseudo-distance [m]
    U(K) = A e^{−αK} / K                                    [J]
    f(K) = −dU/dK = A (1 + αK) e^{−αK} / K²                 [N]
    F    = min(f(K) − f(K_infl), F_max) · (p − q)/|p − q|   for K < K_infl, else 0

``p`` is the point the force acts on (the look-ahead point), ``q`` the particle, both world
frame [m]. Subtracting ``f(K_infl)`` makes the force continuous, and exactly zero, at the
influence radius; the floor ``k_min`` and the cap ``F_max`` keep it finite inside the margin.

Attractive (eq 15), conic far from the goal and quadratic inside ``radius`` so that the force
is continuous and vanishes at the goal (``e = p − p_g``)::

    U_w = A_w (|e| − R/2),  F_w = −A_w e/|e|     for |e| ≥ R
    U_w = ½ (A_w/R) |e|²,   F_w = −(A_w/R) e     for |e| < R

Pure math: numpy only, no I/O, no clock. World frame; lengths in m, forces in N, energies in J.
"""

from __future__ import annotations

import dataclasses
import math
from math import hypot

import numpy as np
import numpy.typing as npt

from common.config import param, validate
from common.errors import ConfigError

FloatArray = npt.NDArray[np.float64]

#: Direction of the force when the point coincides exactly with a particle (world +x). Any
#: fixed unit vector keeps the force finite and well defined; the point is then deep inside
#: the margin, where the magnitude is the (constant) floor value.
COINCIDENT_DIRECTION: tuple[float, float] = (1.0, 0.0)

#: Up to this many particles the pure-python sum beats numpy's per-call overhead
#: (measured by ``python -m bench.bench_potential``).
SCALAR_MAX_PARTICLES = 48


@dataclasses.dataclass(frozen=True, slots=True)
class RepulsiveParams:
    """Repulsive potential of one particle obstacle, eq (16) (design §6).

    The defaults suit a 1-kg virtual mass point: the force is ≈ 0.2 N at K = 0.9 m, ≈ 4.7 N
    at K = 0.3 m, ≈ 49 N at K = 0.1 m and at most ≈ 1.25 kN at the floor K = k_min.
    """

    gain: float = param(
        0.5, 0.0, 1e6, lo_open=True, doc="A [N m^2] (U = A e^(-alpha K)/K in J for K in m)"
    )
    """A [N·m²]: strength of the particle's potential."""
    alpha: float = param(2.0, 0.0, 1e3, lo_open=True, doc="decay rate alpha [1/m]")
    """α [1/m]: exponential decay rate of the potential."""
    margin: float = param(0.40, 0.0, 10.0, doc="safety margin subtracted from the distance [m]")
    """Safety margin [m] subtracted from |p − q|, about the robot body radius."""
    k_min: float = param(0.02, 1e-6, 1.0, doc="floor of the pseudo-distance K [m]")
    """Floor of K [m]: the force stops growing once |p − q| < margin + k_min."""
    influence: float = param(
        1.0, 0.0, 100.0, lo_open=True, doc="K at and beyond which the force is exactly 0 [m]"
    )
    """K_infl [m]: the particle exerts no force from |p − q| ≥ margin + influence on."""
    braking: float = param(
        0.0, 0.0, 100.0, doc="deceleration assumed by the moving pseudo-distance [m/s^2] (0: off)"
    )
    """a_b [m/s²]: with a_b > 0, :func:`repulsive_force_moving` shortens K by the braking
    distance v_n²/(2 a_b) of the point's approach speed v_n, so the field acts early enough
    for a robot that cannot stop faster than its deceleration limit (0: the static eq. 16)."""
    max_force: float = param(
        1e4, 0.0, 1e9, lo_open=True, doc="cap of one particle's force magnitude [N]"
    )
    """Cap of one particle's force magnitude [N]. Inactive with the defaults (the floor k_min
    already bounds it, at ≈ 1.25 kN); lower it to keep numbers sane for stiff settings."""

    def __post_init__(self) -> None:
        validate(self, "repulsive.")
        if not self.influence > self.k_min:
            raise ConfigError(
                f"repulsive.influence = {self.influence!r} must exceed repulsive.k_min = "
                f"{self.k_min!r}; raise influence or lower k_min"
            )

    def magnitude_at(self, K: float) -> float:
        """Unshifted, uncapped eq (16) force magnitude f(K) [N] for pseudo-distance K [m]."""
        return self.gain * (1.0 + self.alpha * K) * math.exp(-self.alpha * K) / (K * K)

    def potential_at(self, K: float) -> float:
        """Unshifted eq (16) potential U(K) = A e^{−αK} / K [J] for pseudo-distance K [m]."""
        return self.gain * math.exp(-self.alpha * K) / K


@dataclasses.dataclass(frozen=True, slots=True)
class AttractiveParams:
    """Attractive potential towards a goal, eq (15) with a quadratic core (design §6)."""

    gain: float = param(1.0, 0.0, 1e6, doc="A_w: force magnitude outside the core [N]")
    """A_w [N]: magnitude of the pull outside the core."""
    radius: float = param(
        0.5, 0.0, 100.0, lo_open=True, doc="R: core radius, quadratic potential inside [m]"
    )
    """R [m]: inside it the pull fades linearly to zero at the goal."""

    def __post_init__(self) -> None:
        validate(self, "attractive.")


@dataclasses.dataclass(frozen=True, slots=True)
class _Constants:
    """Constants of one repulsive parameter set, computed once (see :func:`_constants`)."""

    margin: float
    k_floor: float  # floor of K with the force cap folded in [m]
    influence: float  # K_infl as the code sees it: reach − margin (≈ influence, to 1 ulp)
    reach: float  # margin + influence [m]: no force from this distance on
    gain: float
    gain_alpha: float
    neg_alpha: float
    shift: float  # f(K_infl) [N], computed exactly as the vector path computes f
    reach_sq: float  # reach² [m²]
    floor_mag: float  # the shifted magnitude at k_floor [N]
    u_shift: float  # U(K_infl) [J]


def _shifted_magnitude(K: FloatArray, c: _Constants) -> FloatArray:
    """f(K) − shift for K already clamped to [k_floor, influence] (the vector formula)."""
    mag = c.gain_alpha * K
    mag += c.gain
    mag *= np.exp(c.neg_alpha * K)
    mag /= K * K
    mag -= c.shift
    return mag


_BY_ID: dict[int, tuple[RepulsiveParams, _Constants]] = {}
_LAST: list[tuple[RepulsiveParams, _Constants] | None] = [None]
"""The entry of the last call (a one-item list: rebinding a module global with ``global`` is
a store into the module dict, compiled or not)."""


def _constants(params: RepulsiveParams) -> _Constants:
    """Constants of ``params``, cached by identity (hashing a frozen dataclass on every
    1 kHz call cost more than the look-up; the entry keeps ``params`` alive, so its id
    cannot be reused while cached)."""
    last = _LAST[0]
    if last is not None and last[0] is params:  # the same params as the last call: 1 kHz
        return last[1]
    hit = _BY_ID.get(id(params))
    if hit is None or hit[0] is not params:
        hit = (params, _compute_constants(params))
        if len(_BY_ID) > 256:
            _BY_ID.clear()
        _BY_ID[id(params)] = hit
    _LAST[0] = hit
    return hit[1]


def _compute_constants(params: RepulsiveParams) -> _Constants:
    reach = params.margin + params.influence
    c = _Constants(
        margin=params.margin,
        k_floor=params.k_min,
        influence=reach - params.margin,
        reach=reach,
        gain=params.gain,
        gain_alpha=params.gain * params.alpha,
        neg_alpha=-params.alpha,
        shift=0.0,
        reach_sq=reach * reach,
        floor_mag=0.0,
        u_shift=params.potential_at(reach - params.margin),
    )
    # The same ufunc sequence as the hot path, so f(K_infl) − shift is exactly 0 there.
    shift = float(_shifted_magnitude(np.array([c.influence]), c)[0])
    # f is strictly decreasing, so min(f(K) − shift, F_max) = f(max(K, K_cap)) − shift with
    # f(K_cap) − shift = F_max: the cap is a higher floor. Folding it in keeps the force the
    # exact negative gradient of repulsive_potential everywhere.
    k_floor = params.k_min
    if params.magnitude_at(k_floor) - shift > params.max_force:
        lo, hi = params.k_min, c.influence
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            if params.magnitude_at(mid) - shift > params.max_force:
                lo = mid
            else:
                hi = mid
        k_floor = hi
    floor_mag = params.magnitude_at(k_floor) - shift
    return dataclasses.replace(c, shift=shift, k_floor=k_floor, floor_mag=floor_mag)


def _as_particles(particles: npt.ArrayLike) -> FloatArray:
    q = np.ascontiguousarray(particles, dtype=np.float64)
    if q.ndim != 2 or q.shape[1] != 2:
        raise ValueError(f"particles must have shape (N, 2) [m], got {q.shape}")
    return q


def repulsive_magnitude(distance: npt.ArrayLike, params: RepulsiveParams) -> FloatArray:
    """Force magnitude [N] of one particle at Euclidean ``distance`` [m] (shifted and capped).

    ≥ 0; strictly decreasing for distances in margin + (k_min, influence) (below the cap);
    exactly zero from margin + influence on. Same shape as ``distance``.
    """
    c = _constants(params)
    d = np.asarray(distance, dtype=np.float64)
    K = np.minimum(np.atleast_1d(d), c.reach) - c.margin
    np.maximum(K, c.k_floor, out=K)
    return np.maximum(_shifted_magnitude(K, c), 0.0).reshape(d.shape)


def repulsive_force(
    point: npt.ArrayLike, particles: npt.ArrayLike, params: RepulsiveParams
) -> FloatArray:
    """Per-particle repulsive forces on ``point`` (eq 16, 18), shape (N, 2) [N], world frame.

    ``point`` (2,) and ``particles`` (N, 2) are world-frame positions [m]. Each force points
    from its particle towards the point (along ∇K); a point exactly on a particle gets the
    floor magnitude along :data:`COINCIDENT_DIRECTION`. Finite whenever p − q is (any
    coordinates below ~1e307 m in size), subnormal offsets included.
    """
    q = _as_particles(particles)
    c = _constants(params)
    p = np.asarray(point, dtype=np.float64)
    # Complex numbers halve the ufunc calls, which dominate the cost for small N.
    z = complex(p[0], p[1]) - q.view(np.complex128)[:, 0]
    d = np.abs(z)
    K = np.minimum(d, c.reach)  # clamped, the shifted magnitude is exactly 0 from reach on
    K -= c.margin
    np.maximum(K, c.k_floor, out=K)
    mag = _shifted_magnitude(K, c)
    np.maximum(mag, 0.0, out=mag)  # rounding just inside K_infl must not flip the direction
    hit = None if np.count_nonzero(d) == len(d) else d == 0.0
    if hit is not None:
        d[hit] = 1.0  # z is 0 there; set below
    # Unit vectors, dividing the real parts: complex/real division (and mag/d) overflow for
    # subnormal d, while |z.real|, |z.imag| ≤ d cannot.
    z.view(np.float64).reshape(len(q), 2).__itruediv__(d[:, None])
    z *= mag
    if hit is not None:
        z[hit] = mag[hit] * complex(*COINCIDENT_DIRECTION)
    return z.view(np.float64).reshape(len(q), 2)


def _repulsive_sum_scalar(px: float, py: float, q: FloatArray, c: _Constants) -> FloatArray:
    """Pure-python twin of ``repulsive_force(...).sum(axis=0)``, faster for few particles."""
    margin, k_floor, reach, reach_sq = c.margin, c.k_floor, c.reach, c.reach_sq
    gain, gain_alpha, neg_alpha, shift = c.gain, c.gain_alpha, c.neg_alpha, c.shift
    fx = fy = 0.0
    for qx, qy in q.tolist():
        dx = px - qx
        dy = py - qy
        d_sq = dx * dx + dy * dy
        if d_sq >= reach_sq:
            continue
        if d_sq > 1e-290:
            d = math.sqrt(d_sq)
            if d >= reach:
                continue
            K = d - margin
            if K < k_floor:
                K = k_floor
            # mag / d cannot overflow: mag is bounded by the cap and d > 1e-145.
            s = ((gain + gain_alpha * K) * math.exp(neg_alpha * K) / (K * K) - shift) / d
            if s > 0.0:
                fx += s * dx
                fy += s * dy
        else:  # on or within 1e-145 m of the particle: deep inside the floor
            d = hypot(dx, dy)  # exact for subnormal offsets, unlike sqrt(d_sq)
            ux, uy = (dx / d, dy / d) if d > 0.0 else COINCIDENT_DIRECTION
            fx += c.floor_mag * ux
            fy += c.floor_mag * uy
    return np.array((fx, fy))


def repulsive_force_sum(
    point: npt.ArrayLike, particles: npt.ArrayLike, params: RepulsiveParams
) -> FloatArray:
    """Resultant repulsive force F_o on ``point``, shape (2,) [N], world frame (the 1 kHz path).

    Equals ``repulsive_force(point, particles, params).sum(axis=0)`` to rounding.
    """
    q = _as_particles(particles)
    if len(q) <= SCALAR_MAX_PARTICLES:
        p = np.asarray(point, dtype=np.float64)
        return _repulsive_sum_scalar(float(p[0]), float(p[1]), q, _constants(params))
    total: FloatArray = repulsive_force(point, q, params).sum(axis=0)
    return total


def repulsive_potential(
    point: npt.ArrayLike, particles: npt.ArrayLike, params: RepulsiveParams
) -> FloatArray:
    """Per-particle potential U_s [J], shape (N,), whose −∇ is :func:`repulsive_force`.

    U_s(K) = U(K) − U(K_infl) + f(K_infl)(K − K_infl) for K < K_infl and 0 beyond (C¹ at the
    influence radius). Below the floor it keeps growing linearly as the point approaches the
    particle, matching the constant floor magnitude there.
    """
    q = _as_particles(particles)
    c = _constants(params)
    p = np.asarray(point, dtype=np.float64)
    d = np.hypot(p[0] - q[:, 0], p[1] - q[:, 1])
    k_raw = d - c.margin
    K = np.clip(k_raw, c.k_floor, c.influence)
    u = c.gain * np.exp(c.neg_alpha * K) / K - c.u_shift + c.shift * (K - c.influence)
    u += c.floor_mag * np.maximum(c.k_floor - k_raw, 0.0)
    return np.where(d < c.reach, u, 0.0)


def attractive_force(
    point: npt.ArrayLike, goal: npt.ArrayLike | None, params: AttractiveParams
) -> FloatArray:
    """Attractive force on ``point`` towards ``goal`` (eq 15, quadratic core), (2,) [N], world.

    Magnitude ``gain`` outside ``radius``, ``gain·|p − p_g|/radius`` inside, zero at the goal;
    zeros when ``goal`` is None. ``point`` and ``goal`` are world-frame positions [m].
    """
    if goal is None:
        return np.zeros(2)
    e = np.asarray(point, dtype=np.float64) - np.asarray(goal, dtype=np.float64)
    dist = hypot(float(e[0]), float(e[1]))
    if dist < params.radius:
        return -(params.gain / params.radius) * e
    return -params.gain * (e / dist)


def attractive_potential(
    point: npt.ArrayLike, goal: npt.ArrayLike | None, params: AttractiveParams
) -> float:
    """Attractive potential U_w [J]: continuous, zero at the goal, 0 when ``goal`` is None."""
    if goal is None:
        return 0.0
    e = np.asarray(point, dtype=np.float64) - np.asarray(goal, dtype=np.float64)
    dist = hypot(float(e[0]), float(e[1]))
    if dist < params.radius:
        return 0.5 * params.gain / params.radius * dist * dist
    return params.gain * (dist - 0.5 * params.radius)


def repulsive_force_moving(
    px: float,
    py: float,
    vx: float,
    vy: float,
    particles: list[tuple[float, float]],
    params: RepulsiveParams,
) -> tuple[float, float]:
    """Resultant repulsive force [N] on a point at (px, py) [m] moving at (vx, vy) [m/s].

    Eq. (16) with the pseudo-distance K = |p − q| − margin − v_n²/(2 a_b), where v_n > 0 is
    the speed of approach to particle q and a_b = ``params.braking`` (K is the distance that
    would be left after braking; receding, K is the plain pseudo-distance). The extra force
    only ever opposes an approach, so it removes energy: the field stays passive. With
    ``braking == 0`` this equals :func:`repulsive_force_sum`. The 1 kHz path: plain floats.
    """
    c = _constants(params)
    margin, k_floor, infl = c.margin, c.k_floor, c.influence
    gain, gain_alpha, neg_alpha, shift = c.gain, c.gain_alpha, c.neg_alpha, c.shift
    inv_2a = 0.5 / params.braking if params.braking > 0.0 else 0.0
    reach = c.reach + (vx * vx + vy * vy) * inv_2a
    reach_sq = reach * reach
    fx = fy = 0.0
    for qx, qy in particles:
        dx = px - qx
        dy = py - qy
        d_sq = dx * dx + dy * dy
        if d_sq >= reach_sq:
            continue
        d = math.sqrt(d_sq)
        if d <= 1e-12:
            fx += c.floor_mag * COINCIDENT_DIRECTION[0]
            fy += c.floor_mag * COINCIDENT_DIRECTION[1]
            continue
        K = d - margin
        if inv_2a:
            approach = -(vx * dx + vy * dy) / d
            if approach > 0.0:
                K -= approach * approach * inv_2a
        if K >= infl:
            continue
        if K < k_floor:
            K = k_floor
        s = ((gain + gain_alpha * K) * math.exp(neg_alpha * K) / (K * K) - shift) / d
        if s > 0.0:
            fx += s * dx
            fy += s * dy
    return fx, fy
