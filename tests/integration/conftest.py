"""Real processes on loopback: start `teleop slave` / `teleop master`, observe over Zenoh."""

from __future__ import annotations

import itertools
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TypeVar

import pytest
import zenoh

from common import codec
from common.keys import Keys
from common.messages import Feedback, State
from common.zenoh_config import make_config

T = TypeVar("T")

ROOT = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Proc:
    """A `teleop` subprocess we started; only ever signalled by its own PID."""

    def __init__(self, args: list[str], log: Path) -> None:
        self.args = args
        self.log_path = log
        self._log = log.open("w")
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.p = subprocess.Popen(
            [sys.executable, "-m", "lab.cli", *args],
            cwd=ROOT,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            env=env,
        )

    def signal(self, sig: int) -> None:
        if self.p.poll() is None:
            os.kill(self.p.pid, sig)

    def wait(self, timeout: float) -> int:
        return self.p.wait(timeout=timeout)

    def stop(self) -> None:
        if self.p.poll() is None:
            self.signal(signal.SIGTERM)
            try:
                self.p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.signal(signal.SIGKILL)
                self.p.wait(timeout=5)
        self._log.close()

    def output(self) -> str:
        self._log.flush()
        return self.log_path.read_text()


class Observer:
    """A Zenoh session of the test that records state and feedback of one robot."""

    def __init__(self, endpoint: str, robot: str = "p3dx", *, feedback: bool = True) -> None:
        """``feedback=False`` records ``state`` only: with the 1 kHz feedback decoded (and
        every waiting predicate re-checked on each) the browser tests' process took 20-28 %
        of a CPU in ``top`` on the 2-core box, under 5 % without."""
        self.keys = Keys(robot)
        self.session = zenoh.open(make_config("peer", listen=[], connect=[endpoint]))
        self.states: list[tuple[float, State]] = []
        self.feedback: list[tuple[float, Feedback]] = []
        self.cond = threading.Condition()
        self.subs = [
            self.session.declare_subscriber(
                self.keys.state, self.recorder(codec.decode_state, self.states)
            ),
        ]
        if feedback:
            self.subs.append(
                self.session.declare_subscriber(
                    self.keys.feedback, self.recorder(codec.decode_feedback, self.feedback)
                )
            )

    def recorder(
        self, decode: Callable[[bytes], T], into: list[tuple[float, T]], *, skip_bad: bool = False
    ) -> Callable[[zenoh.Sample], None]:
        """A subscriber callback appending (arrival time, decoded message) to ``into`` and
        waking :meth:`wait_for`; ``skip_bad`` ignores payloads that do not decode."""

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                msg = decode(sample.payload.to_bytes())
            except Exception:
                if skip_bad:
                    return
                raise
            with self.cond:
                into.append((time.monotonic(), msg))
                self.cond.notify_all()

        return on_sample

    def wait_for(self, pred: Callable[[], bool], timeout: float, what: str) -> None:
        """Wait until ``pred()`` holds (checked whenever a message arrives)."""
        deadline = time.monotonic() + timeout
        with self.cond:
            while not pred():
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"timed out after {timeout} s waiting for {what}")
                self.cond.wait(min(left, 0.1))

    def last_state(self) -> State:
        with self.cond:
            return self.states[-1][1]

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()
        self.session.close()


def longest_gap(stamps: Sequence[float]) -> float:
    """The longest interval between consecutive ``stamps`` [s] (0 for fewer than two).

    A daemon stamps each message with its own clock when its loop sends it: the longest gap
    between the 1 kHz feedback stamps is how late that loop ran, measured by itself. Time
    bounds in the tests are the specified ones plus this, not a fixed allowance for the box."""
    return max((b - a for a, b in itertools.pairwise(sorted(stamps))), default=0.0)


def state_periods(states: Sequence[State], first: State) -> int:
    """State periods from the last of ``states`` before ``first`` to ``first``, by their seq:
    1 if none between them was lost, more for each a busy box dropped on its way (the loop's
    publishers DROP rather than block). A bound that sees a decision "through the state
    period" allows this many."""
    before = [s.seq for s in states if s.seq < first.seq]
    return first.seq - max(before) if before else 1


_STOPPED = re.compile(r"stopped cleanly, ([\d.]+) s after (\w+)")


def shutdown_seconds(log: str, signal_name: str) -> float:
    """How long a daemon's shutdown took after ``signal_name``, as it logged it [s]."""
    found = [float(t) for t, name in _STOPPED.findall(log) if name == signal_name]
    assert found, f"no 'stopped cleanly ... after {signal_name}' line in:\n{log[-2000:]}"
    return found[-1]


@pytest.fixture
def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture
def procs(tmp_path: Path) -> Iterator[Callable[..., Proc]]:
    started: list[Proc] = []

    def start(*args: str, name: str = "proc") -> Proc:
        p = Proc(list(args), tmp_path / f"{name}-{len(started)}.log")
        started.append(p)
        return p

    yield start
    for p in started:
        p.stop()


@pytest.fixture
def observer(endpoint: str, request: pytest.FixtureRequest) -> Iterator[Observer]:
    """The robot's states; its 1 kHz feedback too for a test marked ``records_feedback``
    (it costs the test process about 14 % of a core more: ``python -m bench.bench_observer``)."""
    obs = Observer(
        endpoint, feedback=request.node.get_closest_marker("records_feedback") is not None
    )
    yield obs
    obs.close()


GROUPS = {"test_ui_browser.py": "browser", "test_aria_": "amrisim"}
"""Files whose tests run one after another on one xdist worker (``--dist loadgroup``): each
browser test drives a Chromium and two daemons, each AMRISim test an X server and a
simulator; two of them side by side on a 2-core box would only slow each other down."""


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        name = item.path.name
        for prefix, group in GROUPS.items():
            if name.startswith(prefix):
                item.add_marker(pytest.mark.xdist_group(group))
