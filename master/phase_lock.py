"""Phase-lock the master's command ticks to the slave's control ticks, from echoed stamps alone.

Both daemons tick at the same period T on their own clocks. A command waits in the slave's
queue from its arrival until the slave's next tick: a wait in [0, T) fixed by the two loops'
phases, and part of every round trip. Left to chance the wait is uniform, T/2 on average:
half a millisecond of the 1 kHz loop's round trip. Sent just before the slave's tick, the
wait is small; sent too close to it, the machine's jitter makes some commands miss the tick,
and the slave's tick then uses the previous command, a whole period older.

What the operator gets is the age of the command in force at each slave tick. Every
feedback carries it: the master's clock at arrival minus the echoed ``cmd_stamp`` (a tick
that used an older command echoes that one). :class:`PhaseLock` minimises its mean, which
weighs a smaller wait against the misses it costs on this machine, with no threshold to
tune: it **sweeps** the send phase over one period in ``step``s (one window of feedbacks
each), then moves to the phase with the lowest mean age and **holds** it. Locked, it keeps
measuring; when a window's mean age exceeds the locked one by ``relock`` (the loops
slipped: the slave restarted, or the machine got busier) it sweeps again.

Pure: the caller feeds each feedback's age (:meth:`observe`) and applies the returned phase
shift to its loop (``RateLoop.shift``).
"""

from __future__ import annotations

import dataclasses
import math

from common.config import param, validate


@dataclasses.dataclass(frozen=True, slots=True)
class PhaseLockParams:
    """Sweep and lock settings (defaults for a 1 kHz loop)."""

    enabled: bool = True
    """Phase-lock the command ticks to the slave's (``false``: send on the master's own phase)."""
    window: int = param(200, 20, 100_000, doc="feedbacks per mean [-]")
    step: float = param(0.0001, 1e-6, 0.01, doc="phase step of the sweep [s]")
    relock: float = param(
        0.0003, 1e-5, 0.1, doc="sweep again if the mean age grows this much over the lock [s]"
    )

    def __post_init__(self) -> None:
        validate(self, "phase_lock.")


class PhaseLock:
    """The sweep-and-hold of the module docstring; ``period`` is the loops' period [s]."""

    def __init__(self, period: float, params: PhaseLockParams | None = None) -> None:
        self.period = period
        self.params = params or PhaseLockParams()
        self.locked = False
        """True once a sweep chose the phase (until the mean age drifts by ``relock``)."""
        self.mean_age: float | None = None
        """Mean age of the last complete window [s] (None before the first)."""
        self.locked_age: float | None = None
        """Mean age at the chosen phase, as measured in its sweep [s]."""
        self.shifted = 0.0
        """Total phase shift applied so far [s] (later is positive)."""
        self.sweeps = 0
        """Sweeps started (1 at start, +1 per re-lock)."""
        self._steps = max(1, round(period / self.params.step))
        self._sum = 0.0
        self._n = 0
        self._sweep: list[tuple[float, float]] = []  # (phase offset in the sweep, mean age)
        self._offset = 0.0
        self._start_sweep()

    def _start_sweep(self) -> None:
        self.locked = False
        self.sweeps += 1
        self._sweep = []
        self._offset = 0.0

    def observe(self, age: float) -> float:
        """One feedback: the echoed command was ``age`` [s] old; return the shift to apply now.

        The shift is in seconds, positive = send later; it is 0.0 except at the end of a
        window. Non-finite or negative ages are ignored.
        """
        if not (math.isfinite(age) and age >= 0.0):
            return 0.0
        self._sum += age
        self._n += 1
        if self._n < self.params.window:
            return 0.0
        mean = self._sum / self._n
        self._sum, self._n = 0.0, 0
        self.mean_age = mean
        return self._decide(mean)

    def _decide(self, mean: float) -> float:
        p = self.params
        if self.locked:
            assert self.locked_age is not None
            if mean > self.locked_age + p.relock:
                self._start_sweep()
            return 0.0
        self._sweep.append((self._offset, mean))
        if len(self._sweep) < self._steps:
            self._offset += p.step
            return self._apply(p.step)
        best_offset, best = min(self._sweep, key=lambda item: item[1])
        self.locked = True
        self.locked_age = best
        # the phase is periodic: make the move the short way round, within ±half a period
        move = (best_offset - self._offset + 0.5 * self.period) % self.period - 0.5 * self.period
        return self._apply(move)

    def _apply(self, shift: float) -> float:
        self.shifted += shift
        return shift
