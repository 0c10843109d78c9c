"""The leashed hand target ŷ."""

from __future__ import annotations

import math

import pytest

from slave import target as tg
from slave.control import Reference

P = tg.TargetParams(leash=0.3)
DT = 1e-3


def test_integrates_the_rate_command() -> None:
    t = tg.reset((0.0, 0.0))
    for _ in range(100):
        t = tg.step(t, (1.0, 0.5), (0.0, 0.0), (0.0, 0.0), P, DT)
    assert t.ref.pos == pytest.approx((0.1, 0.05))
    assert not t.taut


def test_leash_holds_target_within_e_max_of_a_blocked_point() -> None:
    t = tg.reset((0.0, 0.0))
    for _ in range(2000):
        t = tg.step(t, (1.0, 0.0), (2.0, 0.0), (0.0, 0.0), P, DT)
    assert math.dist(t.ref.pos, (0.0, 0.0)) == pytest.approx(0.3)
    assert t.taut
    assert t.ref.vel == pytest.approx((0.0, 0.0))  # a blocked y is not pushed by ŷ̇
    assert t.ref.acc == pytest.approx((0.0, 0.0))


def test_taut_leash_keeps_the_feed_forward_of_a_point_that_keeps_up() -> None:
    t = tg.TargetState(Reference((0.3, 0.0)), taut=True)
    t = tg.step(t, (0.5, 0.0), (0.0, 0.0), (0.0005, 0.0), P, DT, y_dot=(0.5, 0.0))
    assert t.ref.vel == pytest.approx((0.5, 0.0))


def test_sideways_part_survives_a_taut_leash() -> None:
    t = tg.TargetState(Reference((0.3, 0.0)), taut=True)
    t = tg.step(t, (1.0, 0.4), (0.0, 0.0), (0.0, 0.0), P, DT)
    assert t.ref.vel[0] == pytest.approx(0.0, abs=0.01)
    assert t.ref.vel[1] == pytest.approx(0.4, abs=0.01)
