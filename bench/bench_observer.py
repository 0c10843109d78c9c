"""CPU of the integration tests' Observer: the slave's state only, or its 1 kHz feedback too.

Usage: python -m bench.bench_observer [--seconds S]
Starts ``teleop slave`` on a free loopback port, then opens one
:class:`tests.integration.conftest.Observer` after the other (state only; state and
feedback) and, for each, waits S seconds with a waiter parked in ``wait_for`` as a test
would. Prints the CPU this process spent meanwhile, in % of one core, and the messages it
recorded. The tests record the feedback only where they read it (marker ``records_feedback``):
the integration tests run three at a time on two cores beside their daemons.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time

from tests.integration.conftest import Observer, free_port


def measure(endpoint: str, feedback: bool, seconds: float) -> tuple[float, int, int]:
    """(CPU in % of one core, states recorded, feedback recorded) over ``seconds``."""
    obs = Observer(endpoint, feedback=feedback)
    try:
        obs.wait_for(lambda: bool(obs.states), 30.0, "the slave's first state")
        n_state, n_fb = len(obs.states), len(obs.feedback)
        c0, t0 = time.process_time(), time.monotonic()
        deadline = t0 + seconds
        obs.wait_for(lambda: time.monotonic() >= deadline, seconds + 5.0, "the end")
        cpu = 100.0 * (time.process_time() - c0) / (time.monotonic() - t0)
        return cpu, len(obs.states) - n_state, len(obs.feedback) - n_fb
    finally:
        obs.close()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="per variant (default 5)")
    args = ap.parse_args()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    slave = subprocess.Popen(
        [sys.executable, "-m", "lab.cli", "slave", "--listen", endpoint],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.STDOUT,
    )
    try:
        for feedback in (False, True):
            cpu, n_state, n_fb = measure(endpoint, feedback, args.seconds)
            what = "state + feedback" if feedback else "state only      "
            print(f"{what}: {cpu:5.1f} % of a core ({n_state} states, {n_fb} feedback)")
    finally:
        slave.terminate()
        slave.wait(timeout=10)
    return 0


if __name__ == "__main__":
    sys.exit(main())
