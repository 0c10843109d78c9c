"""Shaping of the look-ahead distance L on the slave."""

from __future__ import annotations

import itertools

import pytest

from slave import lookahead as la
from slave.control import Lookahead

P = la.LookaheadParams()
DT = 1e-3


def run(look: Lookahead, target: float, seconds: float) -> list[Lookahead]:
    out = []
    for _ in range(round(seconds / DT)):
        look = la.plan(look, target, P, DT)
        out.append(look)
        look = la.advance(look, P, DT)
    out.append(look)
    return out


def test_converges_to_the_commanded_L() -> None:
    trace = run(la.initial(0.2, P), 0.5, 5.0)
    assert trace[-1].L == pytest.approx(0.5, abs=1e-4)


def test_rate_is_limited_on_a_step() -> None:
    trace = run(la.initial(0.1, P), 2.0, 3.0)
    assert max(abs(s.L_dot) for s in trace) <= P.max_rate + 1e-12
    assert max(abs(s.L_dot) for s in trace) == pytest.approx(P.max_rate)


def test_derivatives_are_consistent() -> None:
    trace = run(la.initial(0.2, P), 0.6, 2.0)
    for a, b in itertools.pairwise(trace):
        assert b.L_dot == pytest.approx(a.L_dot + a.L_ddot * DT, abs=1e-12)
        assert b.L == pytest.approx(a.L + a.L_dot * DT + 0.5 * a.L_ddot * DT * DT, abs=1e-12)


def test_L_is_floored() -> None:
    trace = run(la.initial(0.3, P), -1.0, 5.0)
    assert min(s.L for s in trace) >= P.min_L
