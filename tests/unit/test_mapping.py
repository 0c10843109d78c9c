"""Eq. (19) mapping: axes, look-ahead distance, dead zone, rate control, deadman."""

from __future__ import annotations

import itertools
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from common.errors import ConfigError
from master.device import DeviceSample
from master.mapping import (
    MappingParams,
    device_to_world,
    look_ahead,
    map_sample,
    shaped_displacement,
    smooth_velocity,
    world_to_device,
)

P = MappingParams()
coord = st.floats(-0.2, 0.2, allow_nan=False)


def sample(
    x: float = 0.0,
    y: float = 0.0,
    vx: float = 0.0,
    vy: float = 0.0,
    deadman: bool = True,
    z: float = 0.0,
) -> DeviceSample:
    return DeviceSample(0.0, (x, y, z), (vx, vy, 0.0), deadman)


def test_defaults_match_the_design() -> None:
    assert P.k_v == pytest.approx(1.0 / 0.06)
    assert P.L_min == pytest.approx(0.18)
    assert P.L_max == pytest.approx(0.54)


def test_params_are_validated() -> None:
    with pytest.raises(ConfigError, match=r"mapping\.dead_zone .* smaller than"):
        MappingParams(dead_zone=0.06)
    with pytest.raises(ConfigError, match=r"mapping\.beta"):
        MappingParams(beta=0.0)


@pytest.mark.parametrize(
    ("pos", "direction"),
    [
        ((0.03, 0.0), (1.0, 0.0)),
        ((-0.03, 0.0), (-1.0, 0.0)),
        ((0.0, 0.03), (0.0, 1.0)),
        ((0.0, -0.03), (0.0, -1.0)),
    ],
)
def test_device_axes_map_to_world_axes(
    pos: tuple[float, float], direction: tuple[float, float]
) -> None:
    cmd = map_sample(sample(*pos), P)
    assert cmd.enable
    speed = math.hypot(*cmd.vel)
    assert speed > 0.0
    assert cmd.vel[0] / speed == pytest.approx(direction[0], abs=1e-12)
    assert cmd.vel[1] / speed == pytest.approx(direction[1], abs=1e-12)
    assert device_to_world((1.0, 2.0, 3.0)) == (1.0, 2.0)
    assert world_to_device((1.0, 2.0)) == (1.0, 2.0, 0.0)


@pytest.mark.parametrize("r", [0.0, 0.003, 0.02, 0.06, 0.09])
def test_look_ahead_follows_eq_19(r: float) -> None:
    d = (r * 0.6, r * 0.8)
    x_m = min(r, P.stroke)
    expected = P.stroke * (P.alpha_x * x_m / P.stroke + P.beta)  # eq (19) as printed
    assert look_ahead(d, P) == pytest.approx(expected)
    assert map_sample(sample(*d), P).L == pytest.approx(expected)


@given(coord, coord, coord, st.booleans())
def test_look_ahead_is_bounded_below_by_beta_stroke(x: float, y: float, z: float, dm: bool) -> None:
    cmd = map_sample(sample(x, y, deadman=dm, z=z), P)
    assert P.L_min - 1e-12 <= cmd.L <= P.L_max + 1e-12
    assert cmd.L > 0.0


def test_dead_zone_gives_no_motion() -> None:
    for r in (0.0, 0.001, 0.0049, 0.005):
        cmd = map_sample(sample(r * 0.6, r * 0.8, vx=0.5, vy=-0.5), P)
        assert cmd.enable
        assert cmd.vel == (0.0, 0.0)
        assert cmd.acc == (0.0, 0.0)


@pytest.mark.parametrize("angle", [0.0, 0.7, 1.57, 2.5, -2.0])
@pytest.mark.parametrize("r", [0.06, 0.08, 1.0])
def test_full_stroke_gives_max_speed(angle: float, r: float) -> None:
    cmd = map_sample(sample(r * math.cos(angle), r * math.sin(angle)), P)
    assert math.hypot(*cmd.vel) == pytest.approx(P.max_speed)


def test_speed_is_continuous_at_the_dead_zone_edge_and_monotone() -> None:
    eps = 1e-7
    just_out = map_sample(sample(0.0, P.dead_zone + eps), P)
    assert math.hypot(*just_out.vel) < 1e-4
    speeds = [math.hypot(*map_sample(sample(0.0, 0.0005 * k), P).vel) for k in range(150)]
    assert all(b >= a for a, b in itertools.pairwise(speeds))
    steps = [b - a for a, b in itertools.pairwise(speeds)]
    # Lipschitz: the largest change per 0.5 mm is the rescaled slope k_v·x_M/(x_M − dz).
    assert max(steps) <= P.k_v * P.stroke / (P.stroke - P.dead_zone) * 0.0005 + 1e-12


def test_acceleration_is_the_derivative_of_the_velocity() -> None:
    # a curved stylus path inside the stroke: acc must match d(vel)/dt
    def path(t: float) -> tuple[float, float, float, float]:
        x, y = 0.03 * math.sin(t), 0.02 + 0.01 * math.cos(2 * t)
        return x, y, 0.03 * math.cos(t), -0.02 * math.sin(2 * t)

    params = MappingParams(acc_limit=100.0)
    h = 1e-6
    for t in (0.3, 1.0, 2.2):
        cmd = map_sample(sample(*path(t)), params)
        ahead = map_sample(sample(*path(t + h)), params).vel
        behind = map_sample(sample(*path(t - h)), params).vel
        for i in range(2):
            assert cmd.acc[i] == pytest.approx((ahead[i] - behind[i]) / (2 * h), rel=1e-4, abs=1e-6)


def test_acceleration_is_k_v_times_stylus_rate_and_clipped() -> None:
    params = MappingParams(dead_zone=0.0, acc_limit=100.0)
    cmd = map_sample(sample(0.0, 0.03, vx=0.0, vy=0.1), params)
    assert cmd.acc == pytest.approx((0.0, params.k_v * 0.1))
    fast = map_sample(sample(0.0, 0.03, vx=0.3, vy=2.0), P)
    assert math.hypot(*fast.acc) == pytest.approx(P.acc_limit)
    unclipped = map_sample(sample(0.0, 0.03, vx=0.3, vy=2.0), MappingParams(acc_limit=100.0))
    assert math.hypot(*unclipped.acc) > P.acc_limit
    # clipping scales the magnitude and keeps the direction
    assert math.atan2(*fast.acc) == pytest.approx(math.atan2(*unclipped.acc), abs=1e-12)
    # beyond the stroke only the tangential rate (turning) accelerates the target
    beyond = map_sample(sample(0.0, 0.08, vx=0.0, vy=0.5), P)
    assert beyond.acc == pytest.approx((0.0, 0.0), abs=1e-12)


def test_deadman_released_stops_everything() -> None:
    cmd = map_sample(sample(0.04, 0.05, vx=0.2, vy=0.1, deadman=False), P)
    assert not cmd.enable
    assert cmd.vel == (0.0, 0.0) and cmd.acc == (0.0, 0.0)
    assert cmd.L >= P.L_min


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_samples_are_refused(bad: float) -> None:
    cmd = map_sample(sample(bad, 0.02, vy=0.1), P)
    assert not cmd.enable and cmd.vel == (0.0, 0.0) and cmd.acc == (0.0, 0.0)
    assert cmd.L == P.L_min
    cmd = map_sample(sample(0.0, 0.02, vy=bad), P)
    assert not cmd.enable


@given(coord, coord, st.floats(-10, 10), st.floats(-10, 10), st.booleans())
def test_commands_are_always_bounded(x: float, y: float, vx: float, vy: float, dm: bool) -> None:
    cmd = map_sample(sample(x, y, vx, vy, deadman=dm), P)
    assert math.hypot(*cmd.vel) <= P.max_speed * (1 + 1e-12)
    assert math.hypot(*cmd.acc) <= P.acc_limit * (1 + 1e-12)
    assert cmd.enable == dm
    d_eff, _ = shaped_displacement((x, y), (vx, vy), P)
    assert math.hypot(*d_eff) <= P.stroke * (1 + 1e-12)


def test_smooth_velocity_low_passes() -> None:
    v = (0.0, 0.0, 0.0)
    for _ in range(200):  # 200 ms ≫ 1/(2π·30 Hz)
        v = smooth_velocity(v, (1.0, -1.0, 0.5), 0.001, P)
    assert v == pytest.approx((1.0, -1.0, 0.5), rel=1e-6)
    one = smooth_velocity((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), 0.001, P)
    assert one[0] == pytest.approx(1.0 - math.exp(-2 * math.pi * 30.0 * 0.001))
    off = MappingParams(velocity_cutoff=0.0)
    assert smooth_velocity((0.0, 0.0, 0.0), (1.0, 2.0, 3.0), 0.001, off) == (1.0, 2.0, 3.0)
    assert smooth_velocity((math.nan, 0.0, 0.0), (1.0, 2.0, 3.0), 0.001, P) == (1.0, 2.0, 3.0)
    assert smooth_velocity((1.0, 0.0, 0.0), (2.0, 0.0, 0.0), 0.0, P) == (1.0, 0.0, 0.0)
