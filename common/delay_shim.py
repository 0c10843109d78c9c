"""A seeded, clock-free model of a bad link: delay, jitter, loss, reordering, cuts and outages.

Either daemon can pass its outgoing (or incoming) payloads through a :class:`DelayShim`::

    shim.push(payload, now)            # instead of sending
    for p in shim.pop_ready(now):      # every loop tick
        send(p)

The shim never reads a clock: ``now`` (s, any monotonic time base) is passed in, so tests and
simulations are deterministic. It is off by default: with zero delay, jitter and loss a pushed
payload is ready at once. Not thread-safe: use it from one loop.
"""

from __future__ import annotations

import collections
import heapq
import itertools
import math
from typing import Generic, TypeVar

import numpy as np

from common.errors import ConfigError

T = TypeVar("T")


class DelayShim(Generic[T]):
    """Delay each payload by ``delay_s`` ± uniform ``jitter_s``, drop it with prob. ``loss``.

    The release time of a payload pushed at ``now`` is ``now + delay_s + U(-jitter_s,
    jitter_s)``, floored at ``now`` (a jitter larger than the delay skews the mean). With
    ``keep_order`` (default) a payload is never released before one pushed earlier (its
    release time is raised to the previous one's), as on a TCP link; otherwise payloads may
    overtake each other. The random stream is ``numpy.random.default_rng(seed)``: the same
    seed and push sequence give the same output.
    """

    def __init__(
        self,
        delay_s: float = 0.0,
        jitter_s: float = 0.0,
        loss: float = 0.0,
        seed: int = 0,
        keep_order: bool = True,
        outage: tuple[float, float, float] | None = None,
    ) -> None:
        for name, value, hi in (("delay_s", delay_s, 60.0), ("jitter_s", jitter_s, 60.0)):
            if not (math.isfinite(value) and 0.0 <= value <= hi):
                raise ConfigError(f"delay shim {name} = {value!r} outside [0, {hi:g}] s")
        if not 0.0 <= loss <= 1.0:
            raise ConfigError(f"delay shim loss = {loss!r} outside [0, 1]")
        if outage is not None:
            _start, duration, period = outage
            if not all(math.isfinite(v) and v >= 0.0 for v in outage) or duration <= 0.0:
                raise ConfigError(
                    f"delay shim outage = {outage!r}: need START ≥ 0, DURATION > 0, PERIOD ≥ 0 s"
                )
            if 0.0 < period <= duration:
                raise ConfigError(
                    f"delay shim outage period {period!r} s must exceed its duration {duration!r} s"
                )
        self.outage = outage
        """Scheduled outage (start, duration, period) [s] after the first time seen; period 0:
        once. During it every push is dropped, and what is in flight when it begins."""
        self._t0: float | None = None
        self.delay_s = delay_s
        self.jitter_s = jitter_s
        self.loss = loss
        self.keep_order = keep_order
        self._rng = np.random.default_rng(seed)
        self._fifo: collections.deque[tuple[float, T]] = collections.deque()
        self._heap: list[tuple[float, int, T]] = []
        self._order = itertools.count()
        self._last_release = -math.inf
        self._cut_until = -math.inf
        self.pushed = 0
        """Payloads offered to the shim."""
        self.released = 0
        """Payloads returned by :meth:`pop_ready`."""
        self.lost = 0
        """Payloads dropped by random loss."""
        self.cut_dropped = 0
        """Payloads dropped by a cut (in flight when it began, or pushed during it)."""

    @property
    def enabled(self) -> bool:
        """False when the shim passes everything through unchanged."""
        return self.delay_s > 0.0 or self.jitter_s > 0.0 or self.loss > 0.0 or bool(self.outage)

    def anchor(self, now: float) -> None:
        """Start the outage schedule's clock at ``now`` (s) unless it already runs.

        The first :meth:`push` or :meth:`pop_ready` anchors it otherwise.
        """
        if self._t0 is None:
            self._t0 = now

    def in_outage(self, now: float) -> bool:
        """True while a scheduled outage is on at ``now`` (s).

        Reads only the schedule and its anchor, so a receiving thread may call it to drop
        incoming messages too (the link is cut both ways); False before it is anchored.
        """
        t0 = self._t0
        if self.outage is None or t0 is None:
            return False
        start, duration, period = self.outage
        t = now - t0 - start
        if t < 0.0:
            return False
        if period > 0.0:
            t = math.fmod(t, period)
        return t < duration

    def _outage_on(self, now: float) -> bool:
        """:meth:`in_outage`, anchoring the schedule at the first time seen."""
        if self.outage is None:
            return False
        self.anchor(now)
        return self.in_outage(now)

    @property
    def pending(self) -> int:
        """Payloads in flight (pushed, not yet released or dropped)."""
        return len(self._fifo) + len(self._heap)

    @property
    def next_release(self) -> float | None:
        """Release time of the next payload in flight, s, or None if none is."""
        if self._fifo:
            return self._fifo[0][0]
        return self._heap[0][0] if self._heap else None

    def cut(self, until: float) -> None:
        """Cut the link until time ``until``: drop what is in flight and every push before it.

        ``cut(math.inf)`` drops everything until :meth:`restore`.
        """
        self.cut_dropped += self.pending
        self._fifo.clear()
        self._heap.clear()
        self._cut_until = until

    def restore(self) -> None:
        """End a cut now."""
        self._cut_until = -math.inf

    def push(self, payload: T, now: float) -> None:
        """Offer ``payload`` to the link at time ``now`` (s)."""
        self.pushed += 1
        if now < self._cut_until or self._outage_on(now):
            self.cut_dropped += 1
            return
        if self.loss > 0.0 and self._rng.random() < self.loss:
            self.lost += 1
            return
        release = now + self.delay_s
        if self.jitter_s > 0.0:
            release = max(now, release + self._rng.uniform(-self.jitter_s, self.jitter_s))
        if self.keep_order:
            release = max(release, self._last_release)
            self._last_release = release
            self._fifo.append((release, payload))
        else:
            heapq.heappush(self._heap, (release, next(self._order), payload))

    def pop_ready(self, now: float) -> list[T]:
        """Every payload whose release time is ≤ ``now``, in release order."""
        out: list[T] = []
        fifo, heap = self._fifo, self._heap
        if self._outage_on(now) and (fifo or heap):
            self.cut_dropped += self.pending  # what was in flight when the outage began
            fifo.clear()
            heap.clear()
            return out
        while fifo and fifo[0][0] <= now:
            out.append(fifo.popleft()[1])
        while heap and heap[0][0] <= now:
            out.append(heapq.heappop(heap)[2])
        self.released += len(out)
        return out
