"""The one fixed-rate loop helper of the project.

Usage::

    loop = RateLoop(0.001)          # 1 kHz
    while running:
        loop.wait()                 # returns at the next deadline
        step()

Deadlines are absolute, ``t0 + k·period`` on a monotonic clock (``time.perf_counter``), so
the loop does not drift. ``wait`` sleeps with ``time.sleep`` until ``spin_s`` before the
deadline, then busy-waits the rest: OS sleep overshoots by 50–100 µs, the spin absorbs it.
A tick that starts more than ``late_fraction`` of a period after its deadline is an overrun;
when whole periods were missed, their deadlines are skipped (the loop re-joins its grid at
the next future deadline) instead of running a burst of catch-up ticks.

On a loaded box the sleep's wake-up latency, not the loop, dominates the period error; call
:func:`prepare_thread` once from the loop's thread to cut it (timer slack 1 ns, and with
``realtime=True`` the SCHED_FIFO policy). See bench/bench_rate.py for measured numbers.
"""

from __future__ import annotations

import contextlib
import ctypes
import gc
import os
import sys
import time
from collections.abc import Callable, Iterator

from common.errors import ConfigError

_PR_SET_TIMERSLACK = 29


def prepare_thread(*, realtime: bool = False, priority: int = 10) -> list[str]:
    """Tune the calling thread for tight pacing; return what was done (for logging).

    Always (Linux): timer slack 1 ns instead of 50 µs, so sleeps end when asked. With
    ``realtime``: SCHED_FIFO at ``priority`` (1..99), so a waking loop preempts busy
    processes; needs root or CAP_SYS_NICE/RLIMIT_RTPRIO. Only the calling thread is changed
    and processes it forks do not inherit it. Call it only from a loop that sleeps most of each
    period: a busy FIFO thread owns its core (the kernel's RT throttling leaves others 5 %).
    Failures are reported in the returned notes, never raised. Elsewhere than Linux this does
    nothing.
    """
    notes: list[str] = []
    if sys.platform != "linux":
        return [f"no thread tuning on {sys.platform}"]
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(_PR_SET_TIMERSLACK, 1, 0, 0, 0) == 0:
            notes.append("timer slack 1 ns")
        else:
            notes.append(f"timer slack unchanged: {os.strerror(ctypes.get_errno())}")
    except (OSError, AttributeError) as exc:
        notes.append(f"timer slack unchanged: {exc}")
    if realtime:
        if not 1 <= priority <= 99:
            raise ConfigError(f"realtime priority = {priority!r} outside [1, 99]")
        try:
            # RESET_ON_FORK: children (workers, spawned processes) must not inherit the policy;
            # busy children at FIFO priority starve the whole box into RT throttling.
            policy = os.SCHED_FIFO | os.SCHED_RESET_ON_FORK
            os.sched_setscheduler(0, policy, os.sched_param(priority))
            notes.append(f"SCHED_FIFO priority {priority} (reset on fork)")
        except OSError as exc:
            notes.append(f"SCHED_FIFO refused ({exc.strerror}); run as root or grant rtprio")
    return notes


class RateLoop:
    """Fixed-rate loop pacing with overrun counting and deadline skipping.

    Not thread-safe: one loop, one thread. ``clock`` (s, monotonic) and ``sleep`` (s) are
    injectable for tests; with a fake clock pass ``spin_s=0`` or make ``clock`` advance on
    every call, since the final spin polls ``clock`` until the deadline.
    """

    def __init__(
        self,
        period_s: float,
        *,
        late_fraction: float = 0.5,
        spin_s: float = 0.0002,
        rate_window_s: float = 1.0,
        yield_in_spin: bool = False,
        clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not 0.0 < period_s <= 3600.0:
            raise ConfigError(f"period_s = {period_s!r} outside (0, 3600] s")
        if not 0.0 < late_fraction <= 1.0:
            raise ConfigError(f"late_fraction = {late_fraction!r} outside (0, 1]")
        if not 0.0 <= spin_s <= period_s:
            raise ConfigError(f"spin_s = {spin_s!r} outside [0, period_s = {period_s}] s")
        if not rate_window_s > 0.0:
            raise ConfigError(f"rate_window_s = {rate_window_s!r} must be > 0 s")
        self.period_s = period_s
        """Nominal period, s."""
        self.late_threshold_s = late_fraction * period_s
        """A tick starting later than this after its deadline is an overrun, s."""
        self.spin_s = spin_s
        self.yield_in_spin = yield_in_spin
        """Release the GIL (``sched_yield``) on every poll of the final spin, so other
        threads' callbacks run before the deadline instead of after the tick's work."""
        self._window_s = rate_window_s
        self._clock = clock
        self._sleep = sleep
        self._t0: float | None = None
        self._k = 0
        self.ticks = 0
        """Ticks started so far (calls of :meth:`wait` that returned)."""
        self.overruns = 0
        """Ticks that started more than ``late_threshold_s`` after their deadline."""
        self.skipped = 0
        """Deadlines skipped because whole periods were missed."""
        self.lateness_s = 0.0
        """How late the last tick started after its deadline, s (≥ 0 up to spin accuracy)."""
        self.rate_hz = 0.0
        """Tick rate measured over the last completed window of ``rate_window_s``, Hz."""
        self._win_start = 0.0
        self._win_ticks = 0

    def reset(self) -> None:
        """Restart the deadline grid at the next :meth:`wait` (e.g. after a deliberate pause)."""
        self._t0 = None

    def shift(self, offset_s: float) -> None:
        """Move the deadline grid by ``offset_s`` [s] (positive: later), e.g. to phase-lock.

        Only the next period is stretched or shortened; ``|offset_s|`` must stay within half
        a period, so a stretched period stays within 1.5 × nominal (the master's overrun
        fault threshold) and a shortened one never counts as an overrun.
        """
        if not abs(offset_s) <= 0.5 * self.period_s:
            raise ConfigError(f"shift {offset_s!r} s outside ±half the period {self.period_s} s")
        if self._t0 is not None:
            self._t0 += offset_s

    @property
    def next_deadline(self) -> float | None:
        """Clock time of the next deadline, s, or None before the first tick."""
        return None if self._t0 is None else self._t0 + (self._k + 1) * self.period_s

    def wait(self) -> float:
        """Block until the next deadline; return how late this tick starts, s.

        The first call (and the first after :meth:`reset`) returns at once and anchors the grid.
        """
        clock = self._clock
        if self._t0 is None:
            now = clock()
            self._t0 = now
            self._k = 0
            self._win_start, self._win_ticks = now, self.ticks
            self.lateness_s = 0.0
            self.ticks += 1
            return 0.0
        self._k += 1
        deadline = self._t0 + self._k * self.period_s
        now = clock()
        remaining = deadline - now
        if remaining > 0.0:
            if remaining > self.spin_s:
                self._sleep(remaining - self.spin_s)
                now = clock()
            while now < deadline:
                if self.yield_in_spin:
                    os.sched_yield()  # releases the GIL: callbacks run during the spin
                now = clock()
        lateness = now - deadline
        if lateness > self.late_threshold_s:
            self.overruns += 1
        if lateness >= self.period_s:
            missed = int(lateness // self.period_s)
            self._k += missed
            self.skipped += missed
        self.lateness_s = lateness
        self.ticks += 1
        elapsed = now - self._win_start
        if elapsed >= self._window_s:
            self.rate_hz = (self.ticks - self._win_ticks) / elapsed
            self._win_start, self._win_ticks = now, self.ticks
        return lateness


def prepare_loop(*, realtime: bool = False) -> list[str]:
    """Tune this process for a 1 kHz Python loop on the calling thread; return notes.

    - GIL switch interval 0.5 ms (default 5 ms), so Zenoh's callback threads get in between
      ticks instead of waiting behind a busy loop;
    - :func:`freeze_startup_objects`, so collections stay short while the loop runs;
    - :func:`prepare_thread` (timer slack; SCHED_FIFO with ``realtime``).
    """
    sys.setswitchinterval(0.0005)
    freeze_startup_objects()
    return ["GIL switch interval 0.5 ms", "gc frozen", *prepare_thread(realtime=realtime)]


def freeze_startup_objects() -> None:
    """Collect once, then move every object alive now (map, world, sessions, ...) out of the
    cyclic GC's reach (``gc.freeze``): a loop that allocates many short-lived tuples and floats
    would otherwise walk them all at every older-generation collection (measured in a lockstep
    run: 5 % of the CPU in ``gc_collect_main``)."""
    gc.collect()
    gc.freeze()


@contextlib.contextmanager
def startup_objects_frozen() -> Iterator[None]:
    """:func:`freeze_startup_objects` for the duration of a ``with`` block (the lockstep run;
    a daemon's loop lasts as long as its process and never unfreezes)."""
    freeze_startup_objects()
    try:
        yield
    finally:
        gc.unfreeze()
