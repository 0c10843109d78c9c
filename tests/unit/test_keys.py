"""Key expressions: one module builds them all, ids are single valid chunks."""

from __future__ import annotations

import pytest
import zenoh

from common.errors import ConfigError
from common.keys import DEFAULT_ROBOT, Keys, check_id, is_valid_id, new_session_id


def test_default_robot_keys_match_the_protocol() -> None:
    k = Keys()
    assert k.robot == DEFAULT_ROBOT == "p3dx"
    assert k.prefix == "teleop/p3dx"
    assert k.cmd == "teleop/p3dx/cmd"
    assert k.feedback == "teleop/p3dx/feedback"
    assert k.state == "teleop/p3dx/state"
    assert k.scan == "teleop/p3dx/scan"
    assert k.info == "teleop/p3dx/info"
    assert k.alive_slave == "teleop/p3dx/alive/slave"
    assert k.alive_master("ab12") == "teleop/p3dx/alive/master/ab12"
    assert k.alive_master_all == "teleop/p3dx/alive/master/*"


def test_keys_are_distinct_valid_zenoh_key_expressions_under_the_prefix() -> None:
    k = Keys("robot_7-b")
    keys = [k.cmd, k.feedback, k.state, k.scan, k.info, k.alive_slave, k.alive_master("s1")]
    assert len(set(keys)) == len(keys)
    for key in [*keys, k.alive_master_all]:
        assert key.startswith("teleop/robot_7-b/")
        zenoh.KeyExpr(key)  # raises ZError if malformed


def test_master_wildcard_matches_every_session_token_and_nothing_else() -> None:
    k = Keys()
    wildcard = zenoh.KeyExpr(k.alive_master_all)
    assert wildcard.includes(zenoh.KeyExpr(k.alive_master("a")))
    assert wildcard.includes(zenoh.KeyExpr(k.alive_master(new_session_id())))
    assert not wildcard.intersects(zenoh.KeyExpr(k.alive_slave))
    assert not wildcard.intersects(zenoh.KeyExpr(Keys("other").alive_master("a")))


def test_session_of_inverts_alive_master() -> None:
    k = Keys()
    session = new_session_id()
    assert k.session_of(k.alive_master(session)) == session
    assert k.session_of(k.alive_slave) is None
    assert k.session_of(Keys("other").alive_master(session)) is None
    assert k.session_of(k.alive_master_prefix + "/a/b") is None


@pytest.mark.parametrize("bad", ["", "a/b", "*", "**", "a b", "$x", "p3dx?", "é", "a" * 65])
def test_invalid_robot_id_is_refused_with_the_allowed_set(bad: str) -> None:
    with pytest.raises(ConfigError, match=r"robot id .* \[A-Za-z0-9_-\]"):
        Keys(bad)
    assert not is_valid_id(bad)


@pytest.mark.parametrize("bad", ["", "a/b", "*", "x#y"])
def test_invalid_session_id_is_refused(bad: str) -> None:
    with pytest.raises(ConfigError, match="session id"):
        Keys().alive_master(bad)


def test_ids_at_the_limits_are_accepted() -> None:
    assert check_id("a" * 64) == "a" * 64
    assert check_id("_") == "_"
    assert Keys("A-Z_09").prefix == "teleop/A-Z_09"


def test_new_session_ids_are_valid_and_unique() -> None:
    ids = {new_session_id() for _ in range(100)}
    assert len(ids) == 100
    assert all(is_valid_id(s) for s in ids)
