"""Closest sensed point per angular sector and the forces it produces (paper §4.1, Fig. 4).

The scan's field of view (from its first to its last beam angle) is split into ``sectors``
equal angular sectors; in each, the closest valid return becomes one particle obstacle, and
the obstacle force F_o on the look-ahead point is the sum of the particles' repulsive forces
(eq 16, 18). Extraction runs once per scan (10 Hz); the force sum can then be re-evaluated at
1 kHz on the latest particles with :func:`slave.potential.repulsive_force_sum`.

Pure math: numpy only, no I/O, no clock. Positions in the world frame [m], forces in N.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from common.config import param, validate
from common.errors import ConfigError
from slave.potential import (
    AttractiveParams,
    FloatArray,
    RepulsiveParams,
    attractive_force,
    repulsive_force,
)

IntArray = npt.NDArray[np.intp]


@dataclasses.dataclass(frozen=True, slots=True)
class PerceptionParams:
    """How a scan becomes particle obstacles."""

    sectors: int = param(12, 1, 360, doc="angular sectors across the field of view [1]")
    """Number of equal angular sectors across the scan's field of view; one particle each."""
    range_min: float = param(0.0, 0.0, 100.0, doc="returns at or below this are ignored [m]")
    """Returns at or below this range are ignored [m] (0 also drops the zero-range error code
    some laser drivers report)."""

    def __post_init__(self) -> None:
        if isinstance(self.sectors, bool) or not isinstance(self.sectors, int):
            raise ConfigError(f"perception.sectors = {self.sectors!r} must be an integer")
        validate(self, "perception.")


class Particles(NamedTuple):
    """Particle obstacles extracted from one scan, ordered by sector."""

    positions: FloatArray
    """(K, 2) world-frame positions of the closest return of each non-empty sector [m]."""
    sector: IntArray
    """(K,) sector index of each particle, in [0, sectors), strictly increasing."""
    ranges: FloatArray
    """(K,) measured range of each particle's beam [m]."""
    beam: IntArray
    """(K,) index of each particle's beam in the scan."""


class Perception(NamedTuple):
    """Particles of one scan and the forces they and the goal exert on the look-ahead point."""

    particles: FloatArray
    """(K, 2) world-frame particle positions [m]."""
    forces: FloatArray
    """(K, 2) world-frame repulsive force of each particle on the point [N]."""
    force_obstacles: FloatArray
    """(2,) resultant obstacle force F_o = Σ forces, world frame [N]."""
    force_goal: FloatArray
    """(2,) attractive force towards the goal, zeros without a goal, world frame [N]."""


def _empty_particles() -> Particles:
    return Particles(
        positions=np.zeros((0, 2)),
        sector=np.zeros(0, dtype=np.intp),
        ranges=np.zeros(0),
        beam=np.zeros(0, dtype=np.intp),
    )


def closest_per_sector(
    ranges: npt.ArrayLike,
    angles: npt.ArrayLike,
    range_max: float,
    sensor_pose: npt.ArrayLike,
    sectors: int,
    *,
    range_min: float = 0.0,
) -> Particles:
    """The closest valid return in each angular sector, as world-frame particles.

    ``ranges`` (B,) [m] and ``angles`` (B,) [rad] are the beams, angles in the robot (sensor)
    frame, counter-clockwise from straight ahead. ``sensor_pose`` is the sensor's world pose
    (x [m], y [m], φ [rad]). The sectors split [min angle, max angle] of the finite beam angles
    into ``sectors`` equal parts (the last one closed). Beams reporting ``range_max`` or more
    (no hit), at or below ``range_min``, or with a non-finite range or angle are ignored; a
    sector without a valid return has no particle. Ties go to the lower beam index.
    """
    r = np.asarray(ranges, dtype=np.float64)
    a = np.asarray(angles, dtype=np.float64)
    pose = np.asarray(sensor_pose, dtype=np.float64)
    if r.ndim != 1 or r.shape != a.shape:
        raise ValueError(f"ranges {r.shape} and angles {a.shape} must be equal-length 1-D arrays")
    if pose.shape != (3,):
        raise ValueError(f"sensor_pose must be (x, y, phi), got shape {pose.shape}")
    if isinstance(sectors, bool) or not isinstance(sectors, int | np.integer) or sectors < 1:
        raise ValueError(f"sectors must be a positive integer, got {sectors!r}")
    finite_angle = np.isfinite(a)
    if not finite_angle.any():
        return _empty_particles()
    a_lo = float(a[finite_angle].min())
    span = float(a[finite_angle].max()) - a_lo
    with np.errstate(invalid="ignore"):  # comparisons with NaN are False, as intended
        valid = finite_angle & np.isfinite(r) & (r < range_max) & (r > range_min)
    beam = np.flatnonzero(valid)
    if len(beam) == 0:
        return _empty_particles()
    rv = r[beam]
    offset = a[beam] - a_lo
    position = offset * sectors / span if span > 0.0 else offset  # in sector widths
    sector = np.minimum(position.astype(np.intp), sectors - 1)
    order = np.lexsort((rv, sector))  # by sector, then range; stable, so ties keep beam order
    sorted_sector = sector[order]
    first = np.flatnonzero(np.r_[True, sorted_sector[1:] != sorted_sector[:-1]])
    pick = order[first]
    x, y, phi = (float(v) for v in pose)
    theta = phi + a[beam[pick]]
    rp = rv[pick]
    positions = np.column_stack((x + rp * np.cos(theta), y + rp * np.sin(theta)))
    return Particles(positions=positions, sector=sector[pick], ranges=rp, beam=beam[pick])


def perceive(
    ranges: npt.ArrayLike,
    angles: npt.ArrayLike,
    range_max: float,
    sensor_pose: npt.ArrayLike,
    point: npt.ArrayLike,
    rep_params: RepulsiveParams,
    perc_params: PerceptionParams,
    goal: npt.ArrayLike | None = None,
    att_params: AttractiveParams | None = None,
) -> Perception:
    """Particles of one scan and the forces on ``point`` (world frame, [m]).

    See :func:`closest_per_sector` for the scan arguments. ``goal`` is a world-frame position
    [m] or None; ``att_params`` defaults to :class:`AttractiveParams` ().
    """
    found = closest_per_sector(
        ranges, angles, range_max, sensor_pose, perc_params.sectors, range_min=perc_params.range_min
    )
    forces = repulsive_force(point, found.positions, rep_params)
    force_goal = attractive_force(point, goal, att_params or AttractiveParams())
    return Perception(
        particles=found.positions,
        forces=forces,
        force_obstacles=forces.sum(axis=0),
        force_goal=force_goal,
    )


def beam_angles(angle_min: float, angle_increment: float, count: int) -> FloatArray:
    """Robot-frame beam angles [rad] of a scan message: angle_min + i·angle_increment."""
    if count < 0 or not (math.isfinite(angle_min) and math.isfinite(angle_increment)):
        raise ValueError("beam_angles needs a finite angle_min, angle_increment and count ≥ 0")
    return angle_min + angle_increment * np.arange(count, dtype=np.float64)
