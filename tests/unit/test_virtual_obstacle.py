"""Virtual obstacle with lock (eq. 20–21, design §7)."""

from __future__ import annotations

import itertools
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from slave import virtual_obstacle as vo

P = vo.VirtualObstacleParams()


def run(state: vo.VirtualObstacleState, p0, phi, v, cmd) -> vo.VirtualObstacleOutput:
    return vo.step(state, p0, phi, v, cmd, P)


def test_follows_without_force_while_the_command_points_forward() -> None:
    s = vo.initial((0.0, 0.0), 0.0, P)
    for x in (0.0, 0.1, 0.2):
        out = run(s, (x, 0.0), 0.0, 0.5, (1.0, 0.0))
        s = out.state
        assert not s.engaged
        assert out.position[0] == pytest.approx(x - P.follow_distance, abs=1e-3)
        assert math.hypot(*out.force) == 0.0


def test_locks_when_the_command_points_backward_and_force_grows_without_bound() -> None:
    s = vo.initial((0.0, 0.0), 0.0, P)
    out = run(s, (0.0, 0.0), 0.0, 0.0, (-1.0, 0.0))
    assert out.state.engaged
    lock = out.state.lock
    assert lock == pytest.approx((-P.sigma * P.follow_distance, 0.0))
    forces = []
    for x in (0.0, -0.03, -0.06, -0.09, -0.12):
        out = run(out.state, (x, 0.0), 0.0, 0.0, (-1.0, 0.0))
        assert out.state.lock == lock  # held in place
        forces.append(out.force[0])
        assert abs(out.force[1]) < 1e-12
    assert all(f > 0 for f in forces)  # pushes forward, against the backward motion
    assert all(b > a for a, b in itertools.pairwise(forces))
    assert forces[-1] > 50 * forces[0]


def test_does_not_lock_while_still_rolling_forward() -> None:
    s = vo.initial((0.0, 0.0), 0.0, P)
    out = run(s, (0.0, 0.0), 0.0, 0.4, (-1.0, 0.0))
    assert not out.state.engaged
    assert out.force == (0.0, 0.0)
    out = run(out.state, (0.1, 0.0), 0.0, P.hold_speed / 2, (-1.0, 0.0))
    assert out.state.engaged
    assert out.state.lock[0] == pytest.approx(0.1 - P.sigma * P.follow_distance)


def test_unlocks_when_the_command_points_forward_again() -> None:
    out = run(vo.initial((0, 0), 0.0, P), (0.0, 0.0), 0.0, 0.0, (-1.0, 0.0))
    assert out.state.engaged
    out = run(out.state, (0.0, 0.0), 0.0, 0.0, (1.0, 0.2))
    assert not out.state.engaged


@given(st.floats(-math.pi, math.pi), st.floats(-2, 2), st.floats(-2, 2))
def test_switch_is_smooth_and_defined_everywhere(phi: float, vx: float, vy: float) -> None:
    """No atan(y/x): finite for a command exactly sideways or zero, and in [0, 1]."""
    s = vo.forwardness((vx, vy), phi, P)
    assert -1.0 < s < 1.0
    out = run(vo.initial((0, 0), phi, P), (0.0, 0.0), phi, 0.0, (vx, vy))
    assert 0.0 < out.weight < 1.0
    assert all(math.isfinite(f) for f in out.force)


def test_switch_is_symmetric_left_right() -> None:
    """Eq. 21's atan(y_r/x_r) mirrors left and right behind the robot; ours does not."""
    a = vo.forwardness((-0.5, 0.3), 0.0, P)
    b = vo.forwardness((-0.5, -0.3), 0.0, P)
    assert a == pytest.approx(b)
    assert a < 0.0
