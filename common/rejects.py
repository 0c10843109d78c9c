"""Counting and rate-limited logging of rejected incoming messages.

A daemon drops every message that fails validation (or is stale, out of order, from a foreign
session...) and counts it by reason; the counts travel in ``State.rejects``/``Info.rejects``.
A flood of bad messages must not flood the log: each reason logs at most one line per
``interval_s``; what was suppressed meanwhile is reported on that reason's next line.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

from common.errors import ProtocolError

_log = logging.getLogger(__name__)


class RejectCounter:
    """Thread-safe per-reason reject counter with rate-limited warnings.

    ``what`` names the stream in log lines (e.g. "cmd"); ``clock`` returns seconds on a
    monotonic clock and is used when a call passes no ``now``.
    """

    def __init__(
        self,
        what: str = "message",
        *,
        interval_s: float = 5.0,
        logger: logging.Logger | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if not interval_s >= 0.0:
            raise ValueError(f"interval_s must be ≥ 0, got {interval_s!r}")
        self.what = what
        self.interval_s = interval_s
        self._log = logger if logger is not None else _log
        self._clock = clock
        self._lock = threading.Lock()
        self._counts: dict[str, int] = {}
        self._last_log: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def count(
        self,
        reason: str,
        detail: str = "",
        now: float | None = None,
        *,
        n: int = 1,
        level: int = logging.WARNING,
    ) -> None:
        """Count ``n`` rejects of ``reason``; log them (at ``level``) unless this reason
        logged less than ``interval_s`` ago."""
        t = self._clock() if now is None else now
        with self._lock:
            total = self._counts.get(reason, 0) + n
            self._counts[reason] = total
            last = self._last_log.get(reason)
            if last is not None and t - last < self.interval_s:
                self._suppressed[reason] = self._suppressed.get(reason, 0) + n
                return
            suppressed = self._suppressed.pop(reason, 0)
            self._last_log[reason] = t
        more = f", {suppressed} more suppressed" if suppressed else ""
        self._log.log(
            level,
            "rejected %s (%s): %s [%d so far%s]",
            self.what,
            reason,
            detail or "-",
            total,
            more,
        )

    def reject(self, error: ProtocolError, now: float | None = None) -> None:
        """Count a decode failure by its ``reason`` tag."""
        self.count(error.reason, error.detail, now)

    def snapshot(self) -> dict[str, int]:
        """Counts so far by reason (a copy; reasons never seen are absent)."""
        with self._lock:
            return dict(self._counts)

    @property
    def total(self) -> int:
        """All rejects so far."""
        with self._lock:
            return sum(self._counts.values())
