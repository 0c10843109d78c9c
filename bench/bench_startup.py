"""Start-up cost of the daemons: CPU of ``teleop slave --help``, and of a slave to its first state.

Usage: python -m bench.bench_startup [--runs N]
Runs ``teleop slave --help`` N times (CPU of the child, user + system), then starts
``teleop slave`` on a free loopback port N times and, for each, times Popen to the first
``state`` an Observer hears and reads the slave's CPU so far from /proc: once with the
distance-grid cache off (a map's first start), once with a warm cache in a temporary
directory (every later start; common/world/grid_cache.py). Prints medians. The user's own
cache is not touched. The test suite starts a few hundred such processes
(docs/performance.md, CI).
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common.world.grid_cache import ENV as CACHE_ENV
from tests.integration.conftest import Observer, free_port

TICK = os.sysconf("SC_CLK_TCK")


def help_cpu() -> float:
    """CPU [s] of one ``teleop slave --help``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run(
        [sys.executable, "-m", "lab.cli", "slave", "--help"], capture_output=True, check=True
    )
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def slave_start(cache: str) -> tuple[float, float]:
    """(seconds from Popen to the first state, the slave's CPU [s] by then), the slave's
    grid cache at ``cache`` (a directory, or "off")."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    t0 = time.monotonic()
    proc = subprocess.Popen(
        [sys.executable, "-m", "lab.cli", "slave", "--listen", endpoint],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.STDOUT,
        env=dict(os.environ, **{CACHE_ENV: cache}),
    )
    obs = Observer(endpoint, feedback=False)
    try:
        obs.wait_for(lambda: bool(obs.states), 60.0, "the slave's first state")
        wall = time.monotonic() - t0
        fields = Path(f"/proc/{proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
        return wall, (int(fields[11]) + int(fields[12])) / TICK
    finally:
        obs.close()
        proc.terminate()
        proc.wait(timeout=10)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=3, help="runs of each (default 3)")
    args = ap.parse_args()
    helps = [help_cpu() for _ in range(args.runs)]
    print(f"teleop slave --help: {statistics.median(helps):.2f} s of CPU (median of {args.runs})")
    with tempfile.TemporaryDirectory(prefix="bench-grid-cache-") as warm:
        slave_start(warm)  # fills it
        for label, cache in (("grid cache off", "off"), ("grid cache warm", warm)):
            starts = [slave_start(cache) for _ in range(args.runs)]
            wall = statistics.median(w for w, _ in starts)
            cpu = statistics.median(c for _, c in starts)
            print(
                f"teleop slave to its first state, {label}: {wall:.2f} s, "
                f"{cpu:.2f} s of CPU (median)"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
