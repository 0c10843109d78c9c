"""Closest sensed point per sector (slave/perception.py, paper §4.1 Fig. 4)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.config import from_mapping
from common.errors import ConfigError
from slave.perception import (
    PerceptionParams,
    beam_angles,
    closest_per_sector,
    perceive,
)
from slave.potential import (
    AttractiveParams,
    RepulsiveParams,
    attractive_force,
    repulsive_force,
)

RANGE_MAX = 8.0  # [m]
ANGLES = beam_angles(-math.pi / 2, math.pi / 180, 181)  # LMS200: 181 beams over 180°
ORIGIN = np.zeros(3)


def _scan(hits: dict[int, float]) -> np.ndarray:
    """181 no-hit beams except ``hits`` (beam index → range [m])."""
    ranges = np.full(181, RANGE_MAX)
    for beam, r in hits.items():
        ranges[beam] = r
    return ranges


def test_picks_the_closest_beam_in_each_sector():
    # 12 sectors of 15° = 15 beams each (beam 180 joins the last sector).
    ranges = _scan(
        {
            2: 3.0,
            5: 1.5,  # closest in sector 0
            10: 2.0,
            50: 0.8,  # closest valid in sector 3 (beams 45–59)
            52: float("nan"),
            55: -1.0,
            58: 0.0,  # a zero-range error code is not a return
            100: 4.0,
            104: 4.0,  # tie in sector 6: the lower beam wins
            179: 6.0,
            180: 5.0,  # closest in sector 11
        }
    )
    found = closest_per_sector(ranges, ANGLES, RANGE_MAX, ORIGIN, 12)
    assert found.sector.tolist() == [0, 3, 6, 11]
    assert found.beam.tolist() == [5, 50, 100, 180]
    assert found.ranges.tolist() == [1.5, 0.8, 4.0, 5.0]
    assert found.positions.shape == (4, 2)
    for (x, y), beam, r in zip(found.positions, found.beam, found.ranges, strict=True):
        assert (x, y) == pytest.approx((r * math.cos(ANGLES[beam]), r * math.sin(ANGLES[beam])))


def test_ignores_no_hit_beams():
    ranges = _scan({20: RANGE_MAX, 21: RANGE_MAX + 1.0, 22: float("inf"), 90: 7.99})
    found = closest_per_sector(ranges, ANGLES, RANGE_MAX, ORIGIN, 12)
    assert found.beam.tolist() == [90]
    empty = closest_per_sector(_scan({}), ANGLES, RANGE_MAX, ORIGIN, 12)
    assert empty.positions.shape == (0, 2)
    assert len(empty.sector) == len(empty.ranges) == len(empty.beam) == 0


def test_range_min_drops_close_returns():
    ranges = _scan({30: 0.05, 31: 0.5})
    found = closest_per_sector(ranges, ANGLES, RANGE_MAX, ORIGIN, 12, range_min=0.1)
    assert found.beam.tolist() == [31]


def test_world_frame_of_a_rotated_sensor():
    # sensor at (1, 2) facing world +y: straight ahead is +y, its left is world −x
    pose = np.array([1.0, 2.0, math.pi / 2])
    ranges = _scan({90: 1.0, 180: 2.0, 0: 0.5})
    found = closest_per_sector(ranges, ANGLES, RANGE_MAX, pose, 181)
    by_beam = dict(zip(found.beam.tolist(), found.positions.tolist(), strict=True))
    assert by_beam[90] == pytest.approx([1.0, 3.0])  # ahead
    assert by_beam[180] == pytest.approx([-1.0, 2.0])  # left (+90° in the robot frame)
    assert by_beam[0] == pytest.approx([1.5, 2.0])  # right


@settings(max_examples=200, deadline=None)
@given(
    x=st.floats(-1e3, 1e3),
    y=st.floats(-1e3, 1e3),
    phi=st.floats(-10.0, 10.0),
    beam=st.integers(0, 180),
    r=st.floats(0.01, RANGE_MAX, exclude_max=True),
)
def test_world_position_is_range_along_heading_plus_beam_angle(x, y, phi, beam, r):
    found = closest_per_sector(_scan({beam: r}), ANGLES, RANGE_MAX, np.array([x, y, phi]), 12)
    assert found.beam.tolist() == [beam]
    offset = found.positions[0] - (x, y)
    assert math.hypot(*offset) == pytest.approx(r, rel=1e-9, abs=1e-9)
    th = phi + ANGLES[beam]
    assert offset == pytest.approx([r * math.cos(th), r * math.sin(th)], abs=1e-9)


def _brute_force(ranges, angles, range_max, sectors):
    """Per sector, the lowest-index beam with the smallest valid range."""
    lo, hi = min(angles), max(angles)
    best: dict[int, tuple[float, int]] = {}
    for i, (r, a) in enumerate(zip(ranges, angles, strict=True)):
        if not (math.isfinite(r) and 0.0 < r < range_max):
            continue
        s = min(int((a - lo) * sectors / (hi - lo)), sectors - 1)
        if s not in best or r < best[s][0]:
            best[s] = (r, i)
    return [best[s][1] for s in sorted(best)]


@settings(max_examples=200, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    sectors=st.integers(1, 360),
    no_hit=st.floats(0.0, 1.0),
)
def test_matches_brute_force(seed, sectors, no_hit):
    rng = np.random.default_rng(seed)
    ranges = np.round(rng.uniform(0.0, RANGE_MAX * 1.2, 181), 2)  # rounding makes ties
    ranges[rng.random(181) < no_hit] = RANGE_MAX
    found = closest_per_sector(ranges, ANGLES, RANGE_MAX, ORIGIN, sectors)
    assert found.beam.tolist() == _brute_force(ranges, ANGLES, RANGE_MAX, sectors)
    assert np.all(np.diff(found.sector) > 0)
    assert np.all((found.sector >= 0) & (found.sector < sectors))


def test_scan_shape_and_sector_count_are_checked():
    with pytest.raises(ValueError, match="equal-length 1-D"):
        closest_per_sector(np.ones(3), np.ones(4), RANGE_MAX, ORIGIN, 12)
    with pytest.raises(ValueError, match=r"sensor_pose must be \(x, y, phi\)"):
        closest_per_sector(np.ones(3), np.ones(3), RANGE_MAX, np.zeros(2), 12)
    with pytest.raises(ValueError, match="positive integer"):
        closest_per_sector(np.ones(3), np.ones(3), RANGE_MAX, ORIGIN, 0)


def test_perception_params_are_validated():
    assert PerceptionParams().sectors == 12
    with pytest.raises(ConfigError, match=r"perception\.sectors = 0 is out of range"):
        PerceptionParams(sectors=0)
    with pytest.raises(ConfigError, match=r"perception\.sectors = 361 is out of range"):
        PerceptionParams(sectors=361)
    # a wrong type from a config file is named (built directly, the compiled class raises
    # TypeError before __post_init__ runs: mypy rejects such a call anyway)
    with pytest.raises(ConfigError, match=r"perception\.sectors = 2\.5 must be an integer"):
        from_mapping(PerceptionParams, {"sectors": 2.5}, "perception.")


def test_perceive_sums_the_sector_forces():
    rep = RepulsiveParams()
    # a wall 1 m ahead of a robot at the origin facing +x, one particle per 15° sector
    ranges = np.minimum(1.0 / np.maximum(np.cos(ANGLES), 1e-9), RANGE_MAX)
    ranges[ranges >= RANGE_MAX] = RANGE_MAX
    point = np.array([0.2, 0.0])
    out = perceive(ranges, ANGLES, RANGE_MAX, ORIGIN, point, rep, PerceptionParams())
    assert out.particles.shape == (12, 2)
    np.testing.assert_allclose(out.forces, repulsive_force(point, out.particles, rep))
    np.testing.assert_allclose(out.force_obstacles, out.forces.sum(axis=0))
    assert out.force_obstacles[0] < 0.0  # pushed back from the wall
    # beam 180 joins the last sector, so the split is not exactly symmetric; nearly so
    assert abs(out.force_obstacles[1]) < 0.05 * abs(out.force_obstacles[0])
    assert np.all(out.force_goal == 0.0)


def test_perceive_with_a_goal_and_an_empty_scan():
    rep, att = RepulsiveParams(), AttractiveParams(gain=3.0)
    point, goal = np.array([0.0, 0.0]), np.array([3.0, 4.0])
    out = perceive(_scan({}), ANGLES, RANGE_MAX, ORIGIN, point, rep, PerceptionParams(), goal, att)
    assert out.particles.shape == (0, 2) and out.forces.shape == (0, 2)
    assert np.all(out.force_obstacles == 0.0) and out.force_obstacles.shape == (2,)
    np.testing.assert_allclose(out.force_goal, attractive_force(point, goal, att))
    np.testing.assert_allclose(out.force_goal, [1.8, 2.4])
