"""Eq. (19) and the rate-control rules of paper §5 (design §5): stylus → robot command.

Axes: the device frame is static and aligned with the world ("reference") frame: device +x
(right) → world +X, device +y (forward, away from the operator) → world +Y; z is ignored.

With d the horizontal stylus displacement from the workspace centre and x_M the stroke:

* look-ahead distance ``L = α_x·x_m + β·x_M`` with ``x_m = min(|d|, x_M)``, so L ≥ β·x_M > 0;
* hand-target velocity ``ŷ̇ = k_v·d_eff`` (rate control, ``k_v = max_speed / x_M``), where
  ``d_eff`` is zero inside the dead zone and grows linearly from its edge so that the full
  stroke gives ``max_speed`` (continuous at the edge, saturated beyond the stroke);
* hand-target acceleration ``ŷ̈ = k_v·ḋ_eff`` — the time derivative of the same shaped
  displacement, so ``acc`` is the derivative of ``vel`` (zero in the dead zone and beyond
  the stroke radially), clipped in magnitude to ``acc_limit``;
* deadman released (or a non-finite sample): ``enable`` False, ``vel = acc = 0``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from math import hypot

from common.config import param, validate
from common.errors import ConfigError
from common.fastmath import finite, finite3
from master.device import DeviceSample, Vec2, Vec3


@dataclass(frozen=True, slots=True)
class MappingParams:
    """Parameters of the eq. (19) mapping."""

    stroke: float = param(0.06, 0.0, 0.2, lo_open=True, doc="stroke x_M [m] (device, horizontal)")
    alpha_x: float = param(6.0, 0.0, 100.0, doc="positional scaling α_x of eq. 19 [-]")
    beta: float = param(3.0, 0.0, 100.0, lo_open=True, doc="L floor β of eq. 19 (L ≥ β·x_M) [-]")
    max_speed: float = param(1.0, 0.0, 5.0, lo_open=True, doc="target speed at full stroke [m/s]")
    dead_zone: float = param(0.005, 0.0, 0.1, doc="radius around the centre with no motion [m]")
    acc_limit: float = param(3.0, 0.0, 100.0, lo_open=True, doc="largest |ŷ̈| sent [m/s²]")
    velocity_cutoff: float = param(
        30.0, 0.0, 1000.0, doc="cut-off of smooth_velocity's low-pass [Hz] (0 = off)"
    )

    def __post_init__(self) -> None:
        validate(self, "mapping.")
        if self.dead_zone >= self.stroke:
            raise ConfigError(
                f"mapping.dead_zone = {self.dead_zone!r} must be smaller than "
                f"mapping.stroke = {self.stroke!r}"
            )

    @property
    def k_v(self) -> float:
        """Rate-control gain k_v = max_speed / x_M [1/s]."""
        return self.max_speed / self.stroke

    @property
    def L_min(self) -> float:
        """Smallest look-ahead distance β·x_M [m] (stylus at the centre)."""
        return self.beta * self.stroke

    @property
    def L_max(self) -> float:
        """Largest look-ahead distance (α_x + β)·x_M [m] (stylus at or beyond the stroke)."""
        return (self.alpha_x + self.beta) * self.stroke


@dataclass(frozen=True, slots=True)
class MappedCommand:
    """What the master sends to the slave for one device sample (world frame)."""

    enable: bool
    """Deadman held: the slave may move the hand target."""
    L: float
    """Look-ahead distance [m], always > 0."""
    vel: Vec2
    """Hand-target velocity ŷ̇ [m/s], world frame."""
    acc: Vec2
    """Hand-target acceleration ŷ̈ [m/s²], world frame."""


def device_to_world(v: Vec3) -> Vec2:
    """Horizontal device-frame vector → world-frame vector (x → X, y → Y; z dropped)."""
    return (v[0], v[1])


def world_to_device(v: Vec2) -> Vec3:
    """World-frame planar vector → device-frame vector (X → x, Y → y, z = 0)."""
    return (v[0], v[1], 0.0)


def shaped_displacement(d: Vec2, d_dot: Vec2, params: MappingParams) -> tuple[Vec2, Vec2]:
    """Dead-zone / stroke shaping of displacement ``d`` [m] and its rate ``d_dot`` [m/s].

    Returns ``(d_eff, d_eff_dot)``: ``|d_eff| = x_M·(|d| − dz)/(x_M − dz)`` between the
    dead-zone edge and the stroke (0 inside, x_M beyond), along ``d``; and its exact time
    derivative.
    """
    r = hypot(d[0], d[1])
    dz, x_max = params.dead_zone, params.stroke
    if r <= dz:
        return (0.0, 0.0), (0.0, 0.0)
    ux, uy = d[0] / r, d[1] / r
    gain = x_max / (x_max - dz)
    g = gain * (min(r, x_max) - dz)
    g_prime = gain if r < x_max else 0.0
    r_dot = ux * d_dot[0] + uy * d_dot[1]
    tx, ty = d_dot[0] - r_dot * ux, d_dot[1] - r_dot * uy  # tangential rate turns d̂
    return (
        (g * ux, g * uy),
        (g_prime * r_dot * ux + g / r * tx, g_prime * r_dot * uy + g / r * ty),
    )


def look_ahead(d: Vec2, params: MappingParams) -> float:
    """Eq. (19): ``L = α_x·x_m + β·x_M`` [m], ``x_m = min(|d|, x_M)``."""
    x_m = min(hypot(d[0], d[1]), params.stroke)
    return params.alpha_x * x_m + params.beta * params.stroke


def _clip_norm(v: Vec2, limit: float) -> Vec2:
    n = hypot(v[0], v[1])
    if n > limit:
        return (v[0] * limit / n, v[1] * limit / n)
    return v


def map_sample(sample: DeviceSample, params: MappingParams) -> MappedCommand:
    """Map one device sample to the command of eq. (19) and design §5 (world frame)."""
    if not (finite3(sample.position) and finite3(sample.velocity)):
        return MappedCommand(False, params.L_min, (0.0, 0.0), (0.0, 0.0))
    d = device_to_world(sample.position)
    L = look_ahead(d, params)
    if not sample.deadman:
        return MappedCommand(False, L, (0.0, 0.0), (0.0, 0.0))
    d_eff, d_eff_dot = shaped_displacement(d, device_to_world(sample.velocity), params)
    k_v = params.k_v
    vel = (k_v * d_eff[0], k_v * d_eff[1])
    acc = _clip_norm((k_v * d_eff_dot[0], k_v * d_eff_dot[1]), params.acc_limit)
    return MappedCommand(True, L, vel, acc)


def smooth_velocity(previous: Vec3, raw: Vec3, dt: float, params: MappingParams) -> Vec3:
    """One step of a first-order low-pass on a stylus velocity [m/s] (for noisy devices).

    ``dt`` [s] is the time since the previous call; a cut-off of 0 returns ``raw``. A
    non-finite ``raw`` is returned as is (so ``map_sample`` refuses it) and a non-finite
    ``previous`` restarts the filter at ``raw``; a non-positive ``dt`` keeps ``previous``.
    """
    f = params.velocity_cutoff
    if f <= 0.0 or not (finite3(raw) and finite3(previous)):
        return raw
    if not finite(dt) or dt <= 0.0:
        return previous
    a = 1.0 - math.exp(-2.0 * math.pi * f * dt)
    return (
        previous[0] + a * (raw[0] - previous[0]),
        previous[1] + a * (raw[1] - previous[1]),
        previous[2] + a * (raw[2] - previous[2]),
    )
