"""The hand target ŷ: integrates the operator's rate command on the slave (design §5–6).

The master sends ŷ̇ (``vel``) and ŷ̈ (``acc``) in the world frame; the slave integrates ŷ. A
leash keeps |ŷ − y| ≤ e_max so that rate control cannot wind the k_P spring up without limit
while an obstacle (or the virtual obstacle) holds y back. While the leash is taut, the part of
ŷ̇ and ŷ̈ that would stretch it further is removed too: otherwise the k_D damper and the
feed-forward would keep pulling on y with a target velocity that ŷ does not have.
"""

from __future__ import annotations

import dataclasses
from math import hypot

from common.config import param, validate
from slave.control import Reference

Vec2 = tuple[float, float]


@dataclasses.dataclass(frozen=True, slots=True)
class TargetParams:
    """Hand-target integration."""

    leash: float = param(0.30, 0.01, 5.0, doc="maximum |ŷ − y| e_max [m]")

    def __post_init__(self) -> None:
        validate(self, "target.")


@dataclasses.dataclass(frozen=True, slots=True)
class TargetState:
    """ŷ with the derivatives it really has after the leash (world frame)."""

    ref: Reference
    taut: bool
    """True when the leash held ŷ back on the last step"""


def _project(vec: Vec2, axis: Vec2) -> Vec2:
    """Remove the component of ``vec`` along unit ``axis`` if it points outward."""
    along = vec[0] * axis[0] + vec[1] * axis[1]
    if along <= 0.0:
        return vec
    return vec[0] - along * axis[0], vec[1] - along * axis[1]


def reset(y: Vec2) -> TargetState:
    """ŷ placed on the look-ahead point, at rest (used on enable edges and stops)."""
    return TargetState(Reference(y), taut=False)


def step(
    target: TargetState,
    vel: Vec2,
    acc: Vec2,
    y: Vec2,
    params: TargetParams,
    dt: float,
    y_dot: Vec2 = (0.0, 0.0),
) -> TargetState:
    """Integrate ŷ by ``dt`` [s] with command ``vel`` [m/s], ``acc`` [m/s²], leashed to ``y``.

    While the leash is taut ŷ moves like the clamped point it is: its outward velocity is at
    most y's own (``y_dot``, m/s), so a robot that keeps up still gets the full feed-forward
    and a blocked one is not pushed by a target velocity ŷ does not have.
    """
    px, py = target.ref.pos
    nx, ny = px + vel[0] * dt, py + vel[1] * dt
    ex, ey = nx - y[0], ny - y[1]
    dist = hypot(ex, ey)
    if dist <= params.leash:
        return TargetState(Reference((nx, ny), vel, acc), taut=False)
    axis = (ex / dist, ey / dist)
    pos = (y[0] + axis[0] * params.leash, y[1] + axis[1] * params.leash)
    excess = (vel[0] - y_dot[0]) * axis[0] + (vel[1] - y_dot[1]) * axis[1]
    if excess <= 0.0:
        return TargetState(Reference(pos, vel, acc), taut=True)
    vel = (vel[0] - excess * axis[0], vel[1] - excess * axis[1])
    return TargetState(Reference(pos, vel, _project(acc, axis)), taut=True)
