"""A goal-seeking simulated operator: follows a route on the map by moving the stylus.

A scripted operator cannot know where a goal is; a person at the master can, from the map and
the robot drawn on it. This operator does what they do, and nothing more:

* before starting it picks a route through the map (:mod:`master.sim.route`), leg by leg through
  the scenario's goals;
* while driving it sees only the robot pose of the ``state`` messages that reach the master
  (50 Hz, delayed and lossy like everything else on the link) — never the laser, the true
  pose or the robot's internals;
* it steers by rate control, as the paper's eq. (19) asks: the stylus displacement that makes
  the hand target move toward a point ``lookahead`` ahead on the route at the chosen speed,
  slower in turns and near the goal; it never points the stylus more than ``max_angle``
  behind the robot's heading (it knows the robot refuses to reverse, so it turns instead);
* its hand is the same spring–damper (plus the novice's tremor) as the scripted operator's,
  reaching each new stylus target through a first-order lag of ``reaction`` seconds, so the
  force the master renders really deflects the stylus and so steers the robot.

When it believes a goal is reached (the observed pose within ``reach_fraction`` of the goal's
radius) it goes on to the next leg; after the last it centres the stylus, waits for the robot
to stop and releases the deadman. The scenario's script supplies the deadman timeline before
that and the novice settings; its hand targets are added to the operator's (normally zero).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from math import atan2, hypot

import numpy as np

from common.config import param, validate
from master.device import Vec3
from master.mapping import MappingParams
from master.sim.operator import HandParams, OperatorScript, ScriptedHand
from master.sim.route import Route

Vec2 = tuple[float, float]
Pose = tuple[float, float, float]


@dataclasses.dataclass(frozen=True, slots=True)
class SeekParams:
    """How the goal-seeking operator drives."""

    cruise_speed: float = param(0.5, 0.01, 5.0, doc="hand-target speed on straight route [m/s]")
    min_speed: float = param(0.08, 0.0, 5.0, doc="slowest speed while not at the goal [m/s]")
    lookahead: float = param(0.8, 0.05, 10.0, doc="steer toward the route this far ahead [m]")
    slow_radius: float = param(1.5, 0.01, 50.0, doc="slow down linearly within this of a stop [m]")
    max_angle: float = param(
        75.0, 10.0, 90.0, doc="largest angle between stylus direction and heading [deg]"
    )
    turn_speed: float = param(0.15, 0.0, 5.0, doc="speed while turning beyond max_angle [m/s]")
    reach_fraction: float = param(
        0.5, 0.05, 1.0, doc="a goal counts as reached within this fraction of its radius [1]"
    )
    reaction: float = param(0.15, 0.0, 5.0, doc="time constant of the hand reaching a target [s]")
    release_after: float = param(1.0, 0.0, 60.0, doc="hold the stopped robot this long [s]")

    def __post_init__(self) -> None:
        validate(self, "operator.seek.")


def _wrap(a: float) -> float:
    return atan2(math.sin(a), math.cos(a))


def steer(
    pose: Pose, route: Route, progress: float, final: bool, params: SeekParams
) -> tuple[Vec2, float]:
    """Desired hand-target velocity (world frame, m/s) toward ``route``, and the new progress.

    ``progress`` is the arc length [m] the operator believes the robot has reached; it only
    moves forward (to the projection of the pose within a window around it). With ``final``
    the operator slows to a stop at the route's end; otherwise it keeps ``min_speed`` there.
    """
    x, y, phi = pose
    s, _ = route.project((x, y), progress - 0.5, progress + 2.0)
    s = max(s, progress)
    cx, cy = route.at(s + params.lookahead)
    gx, gy = route.goal
    direction = atan2(cy - y, cx - x)
    if hypot(cx - x, cy - y) < 1e-6:
        return (0.0, 0.0), s
    speed = params.cruise_speed
    if final:
        remaining = max(route.length - s, hypot(gx - x, gy - y))
        speed *= min(1.0, remaining / params.slow_radius)
    speed = max(speed, params.min_speed)
    off = _wrap(direction - phi)
    limit = math.radians(params.max_angle)
    if abs(off) > limit:
        direction = phi + math.copysign(limit, off)
        speed = min(speed, params.turn_speed)
    else:
        speed *= max(0.3, math.cos(off))
    return (speed * math.cos(direction), speed * math.sin(direction)), s


def stylus_for(velocity: Vec2, mapping: MappingParams) -> Vec2:
    """The stylus displacement [m, device frame] that eq. (19) maps to hand-target ``velocity``.

    Inverts the dead-zone shaping of :func:`master.mapping.shaped_displacement`; a speed of
    0 gives the centre.
    """
    v = hypot(velocity[0], velocity[1])
    if v <= 0.0:
        return (0.0, 0.0)
    d_eff = min(v / mapping.k_v, mapping.stroke)
    r = mapping.dead_zone + d_eff * (mapping.stroke - mapping.dead_zone) / mapping.stroke
    return (r * velocity[0] / v, r * velocity[1] / v)


class GoalHand(ScriptedHand):
    """The goal-seeking operator's hand; call :meth:`observe` with every ``state`` it receives.

    Time ``t`` [s] is the device's time, as for :class:`ScriptedHand`.
    """

    def __init__(
        self,
        script: OperatorScript,
        legs: Sequence[Route],
        radii: Sequence[float],
        mapping: MappingParams,
        seek: SeekParams | None = None,
        params: HandParams | None = None,
        rng: np.random.Generator | None = None,
    ) -> None:
        super().__init__(script, params, rng)
        if len(legs) != len(radii) or not legs:
            raise ValueError("GoalHand needs one radius per leg and at least one leg")
        self.legs = tuple(legs)
        self.radii = tuple(radii)
        self.mapping = mapping
        self.seek = seek if seek is not None else SeekParams()
        self.leg = 0
        """Index of the leg being driven (== len(legs) once the last goal is reached)."""
        self.progress = 0.0
        self.reached_at: list[float] = []
        """Device times at which the operator believed each goal reached [s]."""
        self.stopped_at: float | None = None
        """When the operator saw the robot at rest after the last goal [s]."""
        self._lag_to: Vec2 = (0.0, 0.0)
        self._lag_from: Vec2 = (0.0, 0.0)
        self._lag_since = 0.0

    @property
    def finished(self) -> bool:
        """Whether every goal has been reached (in the operator's view)."""
        return self.leg >= len(self.legs)

    def _lag(self, t: float) -> tuple[Vec2, Vec2]:
        tau = self.seek.reaction
        c, p = self._lag_to, self._lag_from
        if tau <= 0.0:
            return c, (0.0, 0.0)
        e = math.exp(-max(0.0, t - self._lag_since) / tau)
        return (
            (c[0] + (p[0] - c[0]) * e, c[1] + (p[1] - c[1]) * e),
            (-(p[0] - c[0]) * e / tau, -(p[1] - c[1]) * e / tau),
        )

    def observe(self, t: float, pose: Pose, speed: float) -> None:
        """A ``state`` arrived at device time ``t`` [s]: robot ``pose`` and forward ``speed``."""
        if self.finished:
            if self.stopped_at is None and abs(speed) < 1e-3:
                self.stopped_at = t
            self._set(t, (0.0, 0.0))
            return
        route = self.legs[self.leg]
        gx, gy = route.goal
        radius = self.radii[self.leg]
        s, _ = route.project((pose[0], pose[1]), self.progress - 0.5, self.progress + 2.0)
        self.progress = max(self.progress, s)
        near = hypot(pose[0] - gx, pose[1] - gy) <= self.seek.reach_fraction * radius
        if near and self.progress >= route.length - 2.0 * radius:
            self.reached_at.append(t)
            self.leg += 1
            self.progress = 0.0
            self.observe(t, pose, speed)
            return
        final = self.leg == len(self.legs) - 1
        vel, self.progress = steer(pose, route, self.progress, final, self.seek)
        self._set(t, stylus_for(vel, self.mapping))

    def _set(self, t: float, stylus: Vec2) -> None:
        if stylus == self._lag_to:
            return
        self._lag_from = self._lag(t)[0]
        self._lag_since = t
        self._lag_to = stylus

    def target(self, t: float) -> tuple[Vec3, Vec3]:
        (bx, by, bz), (bvx, bvy, bvz) = super().target(t)
        (gx, gy), (gvx, gvy) = self._lag(t)
        return (bx + gx, by + gy, bz), (bvx + gvx, bvy + gvy, bvz)

    def deadman(self, t: float) -> bool:
        if self.stopped_at is not None and t >= self.stopped_at + self.seek.release_after:
            return False
        return super().deadman(t)

    def done(self, t: float) -> bool:
        if self.stopped_at is not None and t >= self.stopped_at + self.seek.release_after:
            return True
        return super().done(t)
