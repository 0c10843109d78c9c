"""RejectCounter: counts by reason, one log line per reason per interval."""

from __future__ import annotations

import logging
import threading

import pytest

from common.errors import ProtocolError
from common.rejects import RejectCounter

LOGGER = "test.rejects"


def lines(caplog: pytest.LogCaptureFixture) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.name == LOGGER]


def test_counts_by_reason_and_snapshot_is_a_copy() -> None:
    rc = RejectCounter("cmd", logger=logging.getLogger(LOGGER))
    rc.count("out_of_range", now=0.0)
    rc.count("out_of_range", now=0.1)
    rc.reject(ProtocolError("bad_type", "cmd.L must be a number"), now=0.2)
    snap = rc.snapshot()
    assert snap == {"out_of_range": 2, "bad_type": 1}
    snap["bad_type"] = 99
    assert rc.snapshot()["bad_type"] == 1
    assert rc.total == 3


def test_logging_is_rate_limited_per_reason(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.WARNING, logger=LOGGER)
    rc = RejectCounter("cmd", interval_s=5.0, logger=logging.getLogger(LOGGER))
    for i in range(100):
        rc.count("out_of_range", "cmd.L = 7.0", now=i * 0.01)
    rc.count("not_msgpack", now=0.5)  # another reason is not held back
    assert len(lines(caplog)) == 2
    assert "rejected cmd (out_of_range): cmd.L = 7.0 [1 so far]" in lines(caplog)[0]
    rc.count("out_of_range", "cmd.L = 8.0", now=4.99)
    assert len(lines(caplog)) == 2
    rc.count("out_of_range", "cmd.L = 9.0", now=5.0)
    assert len(lines(caplog)) == 3
    assert lines(caplog)[2].endswith("cmd.L = 9.0 [102 so far, 100 more suppressed]")
    assert rc.snapshot() == {"out_of_range": 102, "not_msgpack": 1}


def test_uses_the_injected_clock_when_no_time_is_given(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.WARNING, logger=LOGGER)
    now = [0.0]
    rc = RejectCounter(interval_s=1.0, logger=logging.getLogger(LOGGER), clock=lambda: now[0])
    rc.count("stale")
    rc.count("stale")
    now[0] = 1.5
    rc.count("stale")
    assert len(lines(caplog)) == 2


def test_counting_from_many_threads_loses_nothing() -> None:
    rc = RejectCounter(interval_s=1e9, logger=logging.getLogger(LOGGER))

    def hammer() -> None:
        for _ in range(2000):
            rc.count("bad_type")

    threads = [threading.Thread(target=hammer) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert rc.snapshot() == {"bad_type": 8000}


def test_negative_interval_is_refused() -> None:
    with pytest.raises(ValueError, match="interval_s"):
        RejectCounter(interval_s=-1.0)


def test_counts_n_at_once_at_the_level_asked(caplog: pytest.LogCaptureFixture) -> None:
    rc = RejectCounter("cmd", logger=logging.getLogger(LOGGER), interval_s=1.0)
    with caplog.at_level(logging.INFO, logger=LOGGER):
        rc.count("superseded", now=0.0, n=4, level=logging.INFO)
        rc.count("superseded", now=0.5, n=3, level=logging.INFO)  # suppressed
        rc.count("superseded", now=1.5, n=2, level=logging.INFO)
    assert rc.snapshot() == {"superseded": 9}
    assert [r.levelno for r in caplog.records] == [logging.INFO, logging.INFO]
    assert "[9 so far, 3 more suppressed]" in caplog.records[-1].getMessage()
