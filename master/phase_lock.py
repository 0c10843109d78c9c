"""Phase-lock the master's command ticks to the slave's control ticks, from round trips alone.

Both daemons tick at the same period T on their own clocks. A command waits in the slave's
queue from its arrival until the slave's next tick: a wait x in [0, T) fixed by the two
loops' phases, and part of every round trip (RTT = c + x, c the transits and the slave's
work). With the phases left to chance x is uniform, T/2 on average: half a millisecond of
the 1 kHz loop's round trip.

Sending later by δ shortens x by δ, until x would go negative: then the command misses the
tick it used to catch and the round trip jumps by ≈ T. :class:`PhaseLock` uses that
sawtooth and needs nothing from the slave but the echoed command stamp. It measures the
median RTT over a window of commands, moves the send phase later by ``step`` and measures
again; when the median jumps up by more than half a period it has just passed the slave's
tick, and it moves back by ``step + margin``, so commands arrive ``margin`` … ``margin +
step`` before the tick. Locked, it watches the median and searches again if it grows by
more than ``relock`` (the loops slipped, e.g. after the slave restarted or a clock drifted).

Pure: the caller feeds round trips (:meth:`observe`) and applies the returned phase shift
to its loop (``RateLoop.shift``).
"""

from __future__ import annotations

import dataclasses
import statistics

from common.config import param, validate


@dataclasses.dataclass(frozen=True, slots=True)
class PhaseLockParams:
    """Search and lock settings (defaults for a 1 kHz loop)."""

    enabled: bool = True
    """Phase-lock the command ticks to the slave's (``false``: send on the master's own phase)."""
    window: int = param(100, 20, 100_000, doc="round trips per median [-]")
    step: float = param(0.0001, 1e-6, 0.01, doc="phase step while searching [s]")
    margin: float = param(0.00015, 0.0, 0.01, doc="arrival margin before the slave's tick [s]")
    relock: float = param(
        0.0004, 1e-5, 0.1, doc="search again if the locked median grows this much [s]"
    )

    def __post_init__(self) -> None:
        validate(self, "phase_lock.")


class PhaseLock:
    """The sawtooth search of the module docstring; ``period`` is the loops' period [s]."""

    def __init__(self, period: float, params: PhaseLockParams | None = None) -> None:
        self.period = period
        self.params = params or PhaseLockParams()
        self.locked = False
        """True once the slave's tick was found (and until the median drifts by ``relock``)."""
        self.median: float | None = None
        """Median round trip of the last complete window [s] (None before the first)."""
        self.shifted = 0.0
        """Total phase shift applied so far [s] (later is positive)."""
        self.searches = 0
        """Searches started (1 at start, +1 per re-lock)."""
        self._window: list[float] = []
        self._last_seq = -1
        self._reference: float | None = None
        self._start_search()

    def _start_search(self) -> None:
        self.locked = False
        self.searches += 1
        self._reference = None

    def observe(self, cmd_seq: int, rtt: float) -> float:
        """A feedback echoed command ``cmd_seq`` after ``rtt`` [s]; return the shift to apply now.

        Only the first echo of each command counts (later echoes of the same command also
        carry the slave's idle ticks). The shift is in seconds, positive = send later; it is
        0.0 except at the end of a window.
        """
        if cmd_seq <= self._last_seq or not rtt >= 0.0:
            return 0.0
        self._last_seq = cmd_seq
        self._window.append(rtt)
        if len(self._window) < self.params.window:
            return 0.0
        median = statistics.median(self._window)
        self._window.clear()
        self.median = median
        return self._decide(median)

    def restart(self) -> None:
        """Forget the lock and search again (e.g. the link went down and came back)."""
        self._window.clear()
        self._last_seq = -1
        self._start_search()

    def _decide(self, median: float) -> float:
        p = self.params
        if self.locked:
            assert self._reference is not None
            if median > self._reference + p.relock:
                self._start_search()
                return self._apply(p.step)
            self._reference = min(self._reference, median)
            return 0.0
        if self._reference is not None and median > self._reference + 0.5 * self.period:
            # just passed the slave's tick: back to before it, with the margin
            self.locked = True
            self._reference += p.margin  # the median before the jump, plus the margin
            return self._apply(-(p.step + p.margin))
        self._reference = median
        return self._apply(p.step)

    def _apply(self, shift: float) -> float:
        self.shifted += shift
        return shift
