"""Float predicates that compile to C, for the per-tick code.

mypyc has C primitives for ``math.isinf`` and ``math.isnan`` but not for ``math.isfinite``:
from compiled code that one is a module attribute lookup and a generic Python call. A
generator expression (``all(math.isfinite(c) for c in v)``) builds a generator object per
call on top. The per-tick code calls :func:`finite` instead (what it saved:
docs/scenarios.md, "Where it stood (2026-12-21, session 13)").
"""

from __future__ import annotations

import math


def finite(x: float) -> bool:
    """``math.isfinite(x)``: neither infinite nor NaN."""
    return not (math.isinf(x) or math.isnan(x))


def finite3(v: tuple[float, float, float]) -> bool:
    """Whether all three components of ``v`` are finite (written out: it runs several times
    a tick, and a call per component would cost more than the test)."""
    x, y, z = v
    return not (
        math.isnan(x) or math.isinf(x) or math.isnan(y) or math.isinf(y) or math.isnan(z)
        or math.isinf(z)
    )  # fmt: skip
