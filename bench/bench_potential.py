"""Timing of the potential-field hot paths (design §6): run ``python -m bench.bench_potential``.

Prints the median and 99th percentile of single calls, in µs, for the per-particle force, the
1 kHz resultant (``repulsive_force_sum``) and the 10 Hz per-sector extraction of a 181-beam
scan. "near" particles all lie inside the influence radius (the worst case: every particle
is evaluated); "mixed" ones are spread over ±3 m as in an open room.
"""

from __future__ import annotations

import argparse
import functools
import time
from collections.abc import Callable

import numpy as np

from slave.perception import beam_angles, closest_per_sector
from slave.potential import RepulsiveParams, repulsive_force, repulsive_force_sum


def _time(fn: Callable[[], object], calls: int) -> tuple[float, float]:
    """(median, p99) wall time of one call of ``fn`` [µs]."""
    for _ in range(min(calls, 200)):
        fn()
    samples = np.empty(calls)
    clock = time.perf_counter_ns
    for i in range(calls):
        t0 = clock()
        fn()
        samples[i] = clock() - t0
    return float(np.median(samples)) / 1e3, float(np.percentile(samples, 99)) / 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--calls", type=int, default=20000, help="timed calls per case")
    args = parser.parse_args()
    params = RepulsiveParams()
    rng = np.random.default_rng(0)
    point = np.array([0.1, -0.2])
    print(f"{'case':34s} {'median µs':>10s} {'p99 µs':>10s}")
    for n in (1, 6, 12, 24, 36):
        for label, half in (("near", 0.9), ("mixed", 3.0)):
            particles = point + rng.uniform(-half, half, (n, 2))
            for name, fn in (
                ("repulsive_force", repulsive_force),
                ("repulsive_force_sum", repulsive_force_sum),
            ):
                med, p99 = _time(functools.partial(fn, point, particles, params), args.calls)
                print(f"{name + f' N={n} {label}':34s} {med:10.2f} {p99:10.2f}")
    angles = beam_angles(-np.pi / 2, np.pi / 180, 181)
    ranges = rng.uniform(0.3, 8.0, 181)
    ranges[::7] = 32.767
    pose = np.array([1.0, 2.0, 0.3])
    extract = functools.partial(closest_per_sector, ranges, angles, 32.767, pose, 12)
    med, p99 = _time(extract, args.calls // 4)
    print(f"{'closest_per_sector B=181 S=12':34s} {med:10.2f} {p99:10.2f}")


if __name__ == "__main__":
    main()
