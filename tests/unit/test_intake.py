"""One tick's command intake: newest valid arrival acts, older ones superseded unread."""

from __future__ import annotations

import logging

import pytest

from common import codec
from common.messages import Cmd
from common.rejects import RejectCounter
from master.mapping import MappedCommand
from master.messages_out import cmd_msg
from slave.intake import SUPERSEDED, take_newest
from slave.supervisor import SafetyParams, Supervisor


class Raw:
    """A received payload; remembers whether it was read."""

    def __init__(self, data: bytes) -> None:
        self.data = data
        self.read = False

    def __len__(self) -> int:
        return len(self.data)

    def to_bytes(self) -> bytes:
        self.read = True
        return self.data


def cmd(seq: int, enable: bool = True, session: str = "a") -> Raw:
    m = cmd_msg(seq, 0.0, session, MappedCommand(enable, 0.3, (0.0, 0.5), (0.0, 0.0)))
    return Raw(codec.encode(m))


def fresh(session: str = "a") -> Supervisor:
    s = Supervisor(SafetyParams())
    s.token(session, True)
    return s


def test_the_newest_arrival_acts_and_older_ones_are_superseded_unread() -> None:
    sup, rejects = fresh(), RejectCounter("cmd")
    older = [cmd(1), Raw(b"\xc1 garbage"), cmd(2)]
    newest = cmd(3)
    taken = take_newest([*older, newest], sup, rejects, 0.0)
    assert taken is not None and taken.seq == 3
    assert sup.last is taken
    assert not any(p.read for p in older)  # the flood costs one decode per tick
    assert rejects.snapshot() == {SUPERSEDED: 3}


def test_an_older_arrival_over_the_size_limit_is_still_counted_too_large() -> None:
    sup, rejects = fresh(), RejectCounter("cmd")
    big = Raw(b"\x00" * (codec.MAX_BYTES[Cmd] + 1))
    taken = take_newest([big, cmd(1), Raw(b"\xc1"), cmd(2)], sup, rejects, 0.0)
    assert taken is not None and taken.seq == 2
    assert not big.read
    assert rejects.snapshot() == {"too_large": 1, SUPERSEDED: 2}


def test_bad_newer_arrivals_are_counted_by_reason_and_the_walk_goes_on() -> None:
    sup, rejects = fresh(), RejectCounter("cmd")
    big = Raw(b"\x00" * (codec.MAX_BYTES[Cmd] + 1))
    taken = take_newest([cmd(1), cmd(2), Raw(b"\xc1"), big], sup, rejects, 0.0)
    assert taken is not None and taken.seq == 2
    assert not big.read  # size checked before reading
    assert rejects.snapshot() == {"not_msgpack": 1, "too_large": 1, SUPERSEDED: 1}


def test_a_replay_newest_is_stale_and_the_valid_one_before_it_acts() -> None:
    sup, rejects = fresh(), RejectCounter("cmd")
    assert take_newest([cmd(5)], sup, rejects, 0.0) is not None
    taken = take_newest([cmd(6), cmd(4), cmd(5)], sup, rejects, 0.001)
    assert taken is not None and taken.seq == 6
    assert rejects.snapshot() == {"stale_seq": 2}


def test_a_foreign_newest_does_not_hide_the_holders_command() -> None:
    sup, rejects = fresh(), RejectCounter("cmd")
    sup.token("b", True)
    assert take_newest([cmd(1, session="a")], sup, rejects, 0.0) is not None
    taken = take_newest([cmd(2, session="a"), cmd(9, session="b")], sup, rejects, 0.001)
    assert taken is not None and (taken.session, taken.seq) == ("a", 2)
    assert rejects.snapshot() == {"foreign_session": 1}


def test_nothing_acceptable_returns_none_and_counts_every_arrival() -> None:
    sup, rejects = fresh(), RejectCounter("cmd")
    assert take_newest([Raw(b"\xc1"), Raw(b"\x92\x01\x02"), Raw(b"")], sup, rejects, 0.0) is None
    assert sum(rejects.snapshot().values()) == 3 and SUPERSEDED not in rejects.snapshot()
    assert sup.last is None
    assert take_newest([], sup, rejects, 0.0) is None


def test_superseded_is_logged_at_info_not_as_a_warning(caplog: pytest.LogCaptureFixture) -> None:
    sup, rejects = fresh(), RejectCounter("cmd", logger=logging.getLogger("test.intake"))
    with caplog.at_level(logging.INFO, logger="test.intake"):
        take_newest([cmd(1), cmd(2)], sup, rejects, 0.0)
    (record,) = caplog.records
    assert record.levelno == logging.INFO and SUPERSEDED in record.getMessage()
