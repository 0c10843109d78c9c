"""The one fixed-rate loop helper of the project.

Usage::

    loop = RateLoop(0.001)          # 1 kHz
    while running:
        loop.wait()                 # returns at the next deadline
        step()

Deadlines are absolute, ``t0 + k·period`` on a monotonic clock (``time.perf_counter``), so
the loop does not drift. ``wait`` sleeps with ``time.sleep`` until the deadline (optionally
until ``spin_s`` before it, then busy-waits the rest; the daemons do not spin: with timer
slack 1 ns and the CPU wake-up latency held, the sleep overshoots by 30-80 µs, and a spin
would take that share of a CPU from whatever else runs on a small machine).
A tick that starts more than ``late_fraction`` of a period after its deadline is an overrun;
when whole periods were missed, their deadlines are skipped (the loop re-joins its grid at
the next future deadline) instead of running a burst of catch-up ticks.

The sleep's wake-up latency, not the loop, dominates the period error; call
:func:`prepare_thread` once from the loop's thread to cut it (timer slack 1 ns, and with
``realtime=True`` the SCHED_FIFO policy and the CPU wake-up latency request). See
bench/bench_rate.py and docs/performance.md for measured numbers.
"""

from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import gc
import os
import struct
import sys
import threading
import time
from collections.abc import Callable, Iterator

from common.errors import ConfigError

_PR_SET_TIMERSLACK = 29


@dataclasses.dataclass(frozen=True, slots=True)
class Realtime:
    """What the real-time set-up of a loop got (:func:`prepare_thread`)."""

    granted: bool
    """True if everything asked for was granted (False also when nothing was asked)."""
    notes: tuple[str, ...]
    """What was done or refused, for the log."""
    refused: str = ""
    """Why not, in words for an operator ("" when granted or not asked)."""


_QOS_FD: int | None = None
"""The open /dev/cpu_dma_latency request of this process (held until it exits)."""


def hold_cpu_wakeup_latency(latency_us: int = 0) -> str:
    """Ask the kernel (PM QoS) to keep every CPU's wake-up latency ≤ ``latency_us`` [µs].

    A sleeping 1 kHz loop wakes from the idle state its CPU fell into; in a VM that is a halt
    of the virtual CPU, whose wake-up took up to 2-3 ms for 1-3 % of the sleeps on the 2-core
    box (``python -m bench.bench_rate``, docs/performance.md). With the request held, idle CPUs
    poll instead of halting: the wake-up is the sleep's own overshoot (30-80 µs). It costs
    idle power (the CPU never rests), as a real-time robot controller's does. The request
    lasts while the file stays open, i.e. until the process exits; the first call opens it,
    later ones only report. Needs write access to /dev/cpu_dma_latency (root). Returns a note.
    """
    global _QOS_FD
    if _QOS_FD is not None:
        return f"CPU wake-up latency held at {latency_us} us (PM QoS)"
    try:
        fd = os.open("/dev/cpu_dma_latency", os.O_WRONLY)
        os.write(fd, struct.pack("i", latency_us))
    except OSError as exc:
        raise PermissionError(
            f"CPU wake-up latency not held (/dev/cpu_dma_latency: {exc.strerror})"
        ) from exc
    _QOS_FD = fd
    return f"CPU wake-up latency held at {latency_us} us (PM QoS)"


BESIDE_NICE = -10
"""Nice value of a real-time loop's other threads (Zenoh's I/O, callbacks): they carry its
messages, so a busy neighbour must not starve them either, but the loop preempts them."""


def renice_other_threads(nice: int) -> int:
    """Set every thread of this process but the caller to ``nice``; return how many took it.

    Threads inherit their creator's nice value, so the ones Zenoh's runtime starts later (a
    new link's I/O) get it too. Needs CAP_SYS_NICE to lower a value; refusals are skipped.
    """
    me = threading.get_native_id()
    done = 0
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return 0
    for tid in tids:
        if tid == me:
            continue
        try:
            os.setpriority(os.PRIO_PROCESS, tid, nice)
            done += 1
        except OSError:
            pass
    return done


def prepare_thread(*, realtime: bool = False, priority: int = 10) -> Realtime:
    """Tune the calling thread for tight pacing; return what was done.

    Always (Linux): timer slack 1 ns instead of 50 µs, so sleeps end when asked. With
    ``realtime``: the SCHED_FIFO policy at ``priority`` (1..99), so a waking loop preempts
    busy processes, the process's other threads at nice :data:`BESIDE_NICE`, and the CPU
    wake-up latency request of :func:`hold_cpu_wakeup_latency`;
    both need root (or CAP_SYS_NICE/RLIMIT_RTPRIO and access to /dev/cpu_dma_latency). Only
    the calling thread's policy changes and processes it forks do not inherit it. Call it only
    from a loop that sleeps most of each period: a busy FIFO thread owns its core (the kernel's
    RT throttling leaves others 5 %). Failures are reported, never raised (except a bad
    ``priority``). Elsewhere than Linux this does nothing.
    """
    notes: list[str] = []
    refused: list[str] = []
    if sys.platform != "linux":
        return Realtime(False, (f"no thread tuning on {sys.platform}",), "not Linux")
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(_PR_SET_TIMERSLACK, 1, 0, 0, 0) == 0:
            notes.append("timer slack 1 ns")
        else:
            notes.append(f"timer slack unchanged: {os.strerror(ctypes.get_errno())}")
    except (OSError, AttributeError) as exc:
        notes.append(f"timer slack unchanged: {exc}")
    if not realtime:
        return Realtime(False, (*notes, "real-time scheduling not asked for (--no-realtime)"))
    if not 1 <= priority <= 99:
        raise ConfigError(f"realtime priority = {priority!r} outside [1, 99]")
    try:
        # RESET_ON_FORK: children (workers, spawned processes) must not inherit the policy;
        # busy children at FIFO priority starve the whole box into RT throttling.
        policy = os.SCHED_FIFO | os.SCHED_RESET_ON_FORK
        os.sched_setscheduler(0, policy, os.sched_param(priority))
        notes.append(f"SCHED_FIFO priority {priority} (reset on fork)")
    except OSError as exc:
        notes.append(f"SCHED_FIFO refused ({exc.strerror})")
        refused.append("SCHED_FIFO")
    reniced = renice_other_threads(BESIDE_NICE)
    if reniced:
        notes.append(f"{reniced} other threads at nice {BESIDE_NICE}")
    try:
        notes.append(hold_cpu_wakeup_latency(0))
    except PermissionError as exc:
        notes.append(str(exc))
        refused.append("CPU wake-up latency")
    if refused:
        why = (
            f"{' and '.join(refused)} refused: the loop may run late on a busy machine; "
            "run as root or grant rtprio and /dev/cpu_dma_latency (docs/performance.md)"
        )
        return Realtime(False, tuple(notes), why)
    return Realtime(True, tuple(notes))


BESIDE_PRIORITY = 5
"""SCHED_FIFO priority of the threads that run Python beside a real-time loop (below the
loop's 10): see :class:`BesideThreads`."""


class BesideThreads:
    """Puts each thread that calls :meth:`join` at SCHED_FIFO :data:`BESIDE_PRIORITY`, once.

    A real-time loop's threads share its GIL: a Zenoh callback or the UI bridge that holds it
    and is then preempted by a busy neighbour (a browser drawing in software) keeps the loop
    waiting for the GIL until the neighbour's time slice ends, whatever the loop's own
    priority (priority inversion). At SCHED_FIFO a helper is not preempted by ordinary
    processes, so the GIL comes back within the switch interval. Call :meth:`join` from each
    helper thread's code (a callback: on every call, the check is a set lookup); it does
    nothing until :meth:`enable` (the loop got SCHED_FIFO), and refusals are skipped.
    """

    def __init__(self) -> None:
        self.enabled = False
        self._seen: set[int] = set()

    def enable(self) -> None:
        self.enabled = True

    @property
    def note(self) -> str:
        """What :meth:`enable` means, for the loop's set-up notes."""
        return f"threads running Python beside it at SCHED_FIFO priority {BESIDE_PRIORITY}"

    def join(self) -> None:
        if not self.enabled:
            return
        tid = threading.get_native_id()
        if tid in self._seen:
            return
        self._seen.add(tid)
        with contextlib.suppress(OSError, AttributeError):
            policy = os.SCHED_FIFO | os.SCHED_RESET_ON_FORK
            os.sched_setscheduler(0, policy, os.sched_param(BESIDE_PRIORITY))

    @property
    def count(self) -> int:
        """Threads that joined so far (whether or not the kernel granted the policy)."""
        return len(self._seen)


_BIN_PER_S = 1e5
"""Period-error histogram resolution: 10 µs bins."""
_BINS = 2001
"""Bins up to 20 ms; a larger error falls into the last one."""


def _quantile(hist: list[int], q: float) -> float:
    """The ``q`` quantile of a period-error histogram [s] (upper edge of its bin)."""
    total = sum(hist)
    if total == 0:
        return 0.0
    want, seen = q * total, 0
    for i, n in enumerate(hist):
        seen += n
        if seen >= want:
            return (i + 1) / _BIN_PER_S
    return len(hist) / _BIN_PER_S


@dataclasses.dataclass(frozen=True, slots=True)
class LoopWindow:
    """How a loop kept time over one window (``RateLoop.rate_window_s``, 1 s by default)."""

    rate_hz: float = 0.0
    """Ticks per second [Hz]."""
    late_share: float = 0.0
    """Share of the ticks that started later than the overrun threshold [1]."""
    period_error_p99: float = 0.0
    """99th percentile of |period − nominal| [s], to 10 µs."""
    ticks: int = 0
    """Ticks in the window."""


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
        spin_s: float = 0.0,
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
        self.periods = 1
        """Deadlines that passed since the previous tick: 1 on time, 1 + the skipped ones after
        a late tick (what a loop that keeps wall time must catch up on)."""
        self.window = LoopWindow()
        """Period error and late share over the last completed window of ``rate_window_s``."""
        self._win_start = 0.0
        self._win_ticks = 0
        self._prev_start = 0.0
        self._hist = [0] * _BINS
        self._late = 0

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
            self._prev_start = now
            self._hist = [0] * _BINS
            self._late = 0
            self.lateness_s = 0.0
            self.periods = 1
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
        missed = 0
        if lateness > self.late_threshold_s:
            self.overruns += 1
            self._late += 1
        if lateness >= self.period_s:
            missed = int(lateness // self.period_s)
            self._k += missed
            self.skipped += missed
        self.periods = 1 + missed
        self.lateness_s = lateness
        self.ticks += 1
        error = abs(now - self._prev_start - self.period_s)
        self._prev_start = now
        self._hist[min(int(error * _BIN_PER_S), _BINS - 1)] += 1
        elapsed = now - self._win_start
        if elapsed >= self._window_s:
            n = self.ticks - self._win_ticks
            self.rate_hz = n / elapsed
            self.window = LoopWindow(self.rate_hz, self._late / n, _quantile(self._hist, 0.99), n)
            self._win_start, self._win_ticks = now, self.ticks
            self._hist = [0] * _BINS
            self._late = 0
        return lateness


def prepare_loop(*, realtime: bool = True) -> Realtime:
    """Tune this process for a 1 kHz Python loop on the calling thread; return what it got.

    - GIL switch interval 0.1 ms (default 5 ms): a thread beside the loop that holds the
      GIL when the loop wakes hands it over within about that (docs/performance.md, "The
      operator's machine"), and Zenoh's callback threads get in between ticks instead of
      waiting behind a busy loop;
    - :func:`freeze_startup_objects`, so collections stay short while the loop runs;
    - :func:`prepare_thread` (timer slack; with ``realtime`` SCHED_FIFO and the CPU wake-up
      latency request).
    """
    sys.setswitchinterval(0.0001)
    freeze_startup_objects()
    rt = prepare_thread(realtime=realtime)
    return dataclasses.replace(rt, notes=("GIL switch interval 0.1 ms", "gc frozen", *rt.notes))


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
