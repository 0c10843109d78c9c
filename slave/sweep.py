"""One laser scan spread over several control ticks, so no 1 ms tick pays for all 181 rays.

A full scan costs ≈ 1–2 ms of ray casting in the larger maps (bench/bench_laser.py), longer
than a control period: done in one tick it would make every 100th tick overrun. The sweep
draws the scan's noise, fixes its pose and works out the rays' far ends at the start, then
casts ``ceil(beams / ticks)`` rays per tick (pymunk segment queries, cheapest for a handful
of rays). The world is static, so the result equals an instantaneous scan at the start
pose (same seed, same ranges as :meth:`Laser.scan` with the pymunk method); it becomes
available ``ticks`` control periods later, like the LMS200's own sweep of its mirror.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from slave.laser import Laser, PymunkCaster
from slave.world import World

FloatArray = npt.NDArray[np.float64]
Pose = tuple[float, float, float]


class LaserSweep:
    """Mutable state of the scan in progress."""

    def __init__(self, laser: Laser, world: World, ticks: int) -> None:
        if ticks < 1:
            raise ValueError(f"a sweep needs at least 1 tick, got {ticks}")
        self.laser = laser
        self._caster = PymunkCaster(world.space, laser.params.range_max)
        self.per_tick = math.ceil(laser.params.beams / ticks)
        self.pose: Pose = (0.0, 0.0, 0.0)
        self._ranges = [laser.params.range_max] * laser.params.beams
        self._noise: FloatArray | None = None
        self._ends_x: list[float] = []
        self._ends_y: list[float] = []
        self._ox = self._oy = 0.0
        self._next = laser.params.beams  # nothing in progress

    @property
    def active(self) -> bool:
        return self._next < self.laser.params.beams

    def start(self, x: float, y: float, phi: float, rng: np.random.Generator | None) -> None:
        """Begin a scan from robot pose (x [m], y [m], φ [rad]); draws its noise now."""
        p = self.laser.params
        angles = self.laser.angles
        self._noise = None
        if rng is not None:
            angles = angles + rng.uniform(-p.angle_noise, p.angle_noise, p.beams)
            self._noise = rng.uniform(-p.range_noise, p.range_noise, p.beams)
        ox, oy, _ = self.laser.sensor_pose(x, y, phi)
        self._ox, self._oy = ox, oy
        self._ends_x, self._ends_y = self._caster.ends(ox, oy, phi + angles)
        self.pose = (x, y, phi)
        self._next = 0

    def advance(self) -> bool:
        """Cast the next rays; True when the scan is complete."""
        i = self._next
        j = min(i + self.per_tick, self.laser.params.beams)
        if i < j:
            self._caster.cast_range(
                self._ox, self._oy, self._ends_x, self._ends_y, i, j, self._ranges
            )
            self._next = j
        return not self.active

    def result(self) -> FloatArray:
        """The finished scan's ranges [m] with noise; beams with no hit report range_max."""
        r_max = self.laser.params.range_max
        ranges = np.array(self._ranges)
        if self._noise is None:
            return ranges
        hit = ranges < r_max
        return np.where(hit, np.clip(ranges + self._noise, 0.0, r_max), r_max)
