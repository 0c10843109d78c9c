"""common.fastmath: the per-tick float predicates agree with math.isfinite."""

from __future__ import annotations

import math

import pytest

from common.fastmath import finite, finite3

VALUES = [0.0, -0.0, 1.0, -1e308, 1e308, 5e-324, math.nan, math.inf, -math.inf]


@pytest.mark.parametrize("x", VALUES)
def test_finite_is_math_isfinite(x: float) -> None:
    assert finite(x) is math.isfinite(x)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("where", [0, 1, 2])
def test_finite3_catches_nan_and_inf_in_any_component(bad: float, where: int) -> None:
    v = [1e308, -1e308, 0.0]  # huge but finite: a sum would overflow, finite3 must not
    assert finite3((v[0], v[1], v[2]))
    v[where] = bad
    assert not finite3((v[0], v[1], v[2]))
