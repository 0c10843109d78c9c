"""AriaConnection without a robot: what a caller learns when nothing answers."""

from __future__ import annotations

import logging

import pytest

from slave.aria.connection import AriaConnection, LinkParams


def test_a_caller_whose_wait_ends_first_still_learns_why(
    closed_port: int, caplog: pytest.LogCaptureFixture
) -> None:
    # The slave's start waits as long as one attempt may take; on a busy box its wait can end
    # while the attempt still retries. Here the caller's wait is made to end first.
    link = LinkParams(connect_timeout=1.0)
    with (
        caplog.at_level(logging.WARNING, "slave.aria"),
        AriaConnection(f"tcp/127.0.0.1:{closed_port}", link=link) as conn,
    ):
        assert not conn.wait_generation(0, 0.2)
        why = conn.wait_attempt(10.0)
        logged = [r.getMessage() for r in caplog.records]
    assert "nothing listens" in why and f"127.0.0.1:{closed_port}" in why, why
    # the reason was logged (counted) before the caller woke, not after it went on
    assert any("rejected connection" in m and "nothing listens" in m for m in logged), logged


def test_no_reason_before_an_attempt_failed(closed_port: int) -> None:
    with AriaConnection(f"tcp/127.0.0.1:{closed_port}", link=LinkParams(connect_timeout=5.0)) as c:
        assert c.wait_attempt(0.1) == ""  # still retrying the refused port
