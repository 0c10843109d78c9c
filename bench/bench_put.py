"""Cost of one Zenoh put from Python: express (one write each) against batched.

Usage: python -m bench.bench_put [--bursts N]
Opens a peer session listening on a free loopback port and a subscriber in a second Python
process, then for each publisher kind (``express=True`` / ``express=False``) sends N bursts
of 10 puts of a 128-byte payload, 1 ms apart (the flood test's pattern), and N single puts
1 ms apart (a daemon's pattern). Prints the wall time per put (p50/p90/p99) and the CPU per
put of this process, Zenoh's I/O threads included.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time

import numpy as np
import zenoh

from bench.bench_link import free_port
from common.zenoh_config import make_config

SUB = """
import sys, zenoh
from common.zenoh_config import make_config
with zenoh.open(make_config("peer", listen=[], connect=[sys.argv[1]])) as s:
    sub = s.declare_subscriber("bench/put", lambda sample: None)
    print("ready", flush=True)
    sys.stdin.read()
"""


def measure(pub: zenoh.Publisher, bursts: int, burst: int) -> tuple[np.ndarray, float]:
    """Wall seconds per put (one value per burst) and CPU seconds per put."""
    payload = bytes(128)
    walls = []
    c0 = time.process_time()
    for _ in range(bursts):
        t0 = time.perf_counter()
        for _ in range(burst):
            pub.put(payload)
        walls.append((time.perf_counter() - t0) / burst)
        time.sleep(0.001)
    return np.asarray(walls), (time.process_time() - c0) / (bursts * burst)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bursts", type=int, default=2000, help="bursts (and single puts)")
    args = parser.parse_args()
    ep = f"tcp/127.0.0.1:{free_port()}"
    with zenoh.open(make_config("peer", listen=[ep], connect=[])) as session:
        sub = subprocess.Popen(
            [sys.executable, "-c", SUB, ep],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        assert sub.stdout is not None and sub.stdin is not None
        try:
            sub.stdout.readline()
            time.sleep(1.0)
            for express in (True, False):
                pub = session.declare_publisher("bench/put", express=express)
                for burst, what in ((1, "single puts"), (10, "bursts of 10")):
                    wall, cpu = measure(pub, args.bursts, burst)
                    p50, p90, p99 = np.percentile(wall, [50, 90, 99]) * 1e6
                    print(
                        f"express={express!s:5} {what:12}: wall per put p50 {p50:6.1f} us  "
                        f"p90 {p90:6.1f}  p99 {p99:6.1f};  CPU per put {cpu * 1e6:5.1f} us"
                    )
                pub.undeclare()
        finally:
            sub.stdin.close()
            sub.wait(timeout=10)


if __name__ == "__main__":
    main()
