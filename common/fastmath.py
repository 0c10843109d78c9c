"""Float predicates that compile to C.

mypyc has C primitives for ``math.isinf`` and ``math.isnan`` but not for ``math.isfinite``:
from compiled code that one is a module attribute lookup and a generic Python call, and the
per-tick code asks it a dozen times a tick (``python -m bench.bench_instructions --top``).
"""

from __future__ import annotations

import math


def finite(x: float) -> bool:
    """``math.isfinite(x)``: neither infinite nor NaN."""
    return not (math.isinf(x) or math.isnan(x))
