"""Encode and decode+validate cost of every wire message: median and p99 per call, µs.

Run from the repository root: ``.venv/bin/python -m bench.bench_codec [--n 20000]``.
The budget is decode+validate of a Cmd ≤ ~20 µs (1 kHz on both sides, next to the physics).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import gc
import math
import statistics
import time
from collections.abc import Callable

from common import codec
from common.messages import Message, examples


def _timings(fn: Callable[[], object], n: int) -> list[float]:
    clock = time.perf_counter_ns
    out = []
    for _ in range(min(200, n)):  # warm-up
        fn()
    for _ in range(n):
        t = clock()
        fn()
        out.append((clock() - t) / 1000.0)
    return out


def _p99(values: list[float]) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(0.99 * len(ordered)))]


def cases() -> list[tuple[str, Message]]:
    """The protocol examples plus a worst-case scan (1081 beams, 360 particles)."""
    out: list[tuple[str, Message]] = [(type(m).__name__, m) for m in examples()]
    scan = examples()[3]
    full = dataclasses.replace(
        scan,
        range_max=32.767,
        ranges=tuple(1.0 + 30.0 * abs(math.sin(i * 0.01)) for i in range(1081)),
        particles=tuple((math.cos(i) * 3.0, math.sin(i) * 3.0) for i in range(360)),
    )
    out.append(("Scan(max)", full))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--n", type=int, default=20000, help="calls per measurement")
    args = parser.parse_args()
    gc.disable()  # measure the codec, not a collection that happens to land in the loop
    print(
        f"{'message':<10} {'bytes':>6} {'enc p50':>8} {'enc p99':>8} {'dec p50':>8} {'dec p99':>8}"
    )
    for name, msg in cases():
        data = codec.encode(msg, validate=True)
        n = args.n if len(data) < 4096 else max(200, args.n // 10)
        enc = _timings(functools.partial(codec.encode, msg), n)
        dec = _timings(functools.partial(codec.decode, type(msg), data), n)
        print(
            f"{name:<10} {len(data):>6} {statistics.median(enc):>8.1f} {_p99(enc):>8.1f} "
            f"{statistics.median(dec):>8.1f} {_p99(dec):>8.1f}"
        )
    gc.enable()
    print("times in µs per call (decode includes full validation and dataclass construction)")


if __name__ == "__main__":
    main()
