"""Every stop signal sets the stop event and is logged by name; nothing else is touched."""

from __future__ import annotations

import logging
import os
import signal
import threading

import pytest

from common.signals import STOP_SIGNALS, install_stop_handlers


@pytest.mark.parametrize("sig", STOP_SIGNALS)
def test_a_stop_signal_sets_the_event_and_is_logged(
    sig: signal.Signals, caplog: pytest.LogCaptureFixture
) -> None:
    before = {s: signal.getsignal(s) for s in STOP_SIGNALS}
    stop = threading.Event()
    try:
        install_stop_handlers(stop, logging.getLogger("test"))
        with caplog.at_level(logging.INFO, logger="test"):
            os.kill(os.getpid(), sig)  # delivered to the main thread before kill returns
        assert stop.is_set()
        assert f"{sig.name}: stopping" in caplog.text
    finally:
        for s, handler in before.items():
            signal.signal(s, handler)


def test_the_stop_signals_are_interrupt_terminate_and_hangup() -> None:
    assert set(STOP_SIGNALS) == {signal.SIGINT, signal.SIGTERM, signal.SIGHUP}
