"""Stop signals: SIGINT (Ctrl-C), SIGTERM (``kill``, systemd) and SIGHUP (the terminal closed)
all mean "stop cleanly" to every teleop process. Python's default for the last two ends the
process at once, skipping the robot's zero command and the Zenoh goodbyes."""

from __future__ import annotations

import logging
import signal
import threading
from types import FrameType
from typing import Final

STOP_SIGNALS: Final = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def install_stop_handlers(stop: threading.Event, log: logging.Logger) -> None:
    """Each of :data:`STOP_SIGNALS` logs itself on ``log`` and sets ``stop`` (main thread only)."""

    def handler(signum: int, frame: FrameType | None) -> None:
        log.info("%s: stopping", signal.Signals(signum).name)
        stop.set()

    for sig in STOP_SIGNALS:
        signal.signal(sig, handler)
