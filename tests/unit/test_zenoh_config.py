"""Zenoh config: endpoint validation, tuning, file precedence, and one real loopback round trip."""

from __future__ import annotations

import json
import socket
import threading
import uuid
from pathlib import Path
from typing import Any

import pytest
import zenoh

from common import codec
from common.errors import ConfigError
from common.keys import Keys
from common.messages import Cmd, examples
from common.zenoh_config import (
    DEFAULT_ENDPOINT,
    check_endpoint,
    make_config,
    master_config,
    slave_config,
)


def get(cfg: zenoh.Config, key: str) -> Any:
    return json.loads(cfg.get_json(key))


@pytest.mark.parametrize(
    "bad",
    [
        "127.0.0.1:7447",
        "tcp/127.0.0.1",
        "tcp/127.0.0.1:",
        "tcp/:7447",
        "tcp/127.0.0.1:99999",
        "tcp/127.0.0.1:0",
        "http/127.0.0.1:80",
        "tcp/127.0.0.1:7447?iface=lo",
        "tcp/ 127.0.0.1:7447",
        "",
    ],
)
def test_bad_endpoint_is_refused_with_the_expected_form(bad: str) -> None:
    with pytest.raises(ConfigError, match="Zenoh endpoint") as info:
        check_endpoint(bad)
    assert repr(bad) in str(info.value)
    with pytest.raises(ConfigError):
        make_config(connect=[bad])


def test_bad_endpoint_message_shows_an_example() -> None:
    with pytest.raises(
        ConfigError, match=r"expected PROTO/HOST:PORT, e\.g\. tcp/127\.0\.0\.1:7447"
    ):
        make_config(listen=["localhost"])


@pytest.mark.parametrize(
    "good", ["tcp/127.0.0.1:7447", "tcp/localhost:1", "tcp/[::1]:7447", "tls/localhost:7448"]
)
def test_good_endpoints_pass(good: str) -> None:
    assert check_endpoint(good) == good


def test_port_zero_only_for_listening() -> None:
    assert check_endpoint("tcp/127.0.0.1:0", listen=True) == "tcp/127.0.0.1:0"
    assert get(make_config(listen=["tcp/127.0.0.1:0"]), "listen/endpoints") == ["tcp/127.0.0.1:0"]


def test_bad_mode_is_refused() -> None:
    with pytest.raises(ConfigError, match="mode 'server'"):
        make_config("server")


def test_tuning_is_applied_and_nothing_listens_by_default() -> None:
    cfg = make_config()
    assert get(cfg, "mode") == "peer"
    assert get(cfg, "scouting/multicast/enabled") is False
    assert get(cfg, "scouting/gossip/enabled") is False
    assert get(cfg, "connect/retry") == {
        "period_init_ms": 100,
        "period_max_ms": 500,
        "period_increase_factor": 1.5,
    }
    assert get(cfg, "transport/link/tx/lease") == 1000
    assert get(cfg, "transport/link/tx/keep_alive") == 4
    assert get(cfg, "listen/endpoints") == []
    assert get(cfg, "connect/endpoints") == []


def test_slave_listens_and_master_connects_on_the_default_loopback_endpoint() -> None:
    assert DEFAULT_ENDPOINT == "tcp/127.0.0.1:7447"
    assert get(slave_config(), "listen/endpoints") == [DEFAULT_ENDPOINT]
    master = master_config()
    assert get(master, "connect/endpoints") == [DEFAULT_ENDPOINT]
    assert get(master, "listen/endpoints") == []


def test_file_values_beat_tuning_and_arguments_beat_the_file(tmp_path: Path) -> None:
    path = tmp_path / "zenoh.json5"
    path.write_text(
        """{
          // a comment: json5
          mode: "peer",
          listen: { endpoints: ["tcp/127.0.0.1:17447"] },
          transport: { link: { tx: { lease: 3000 } } },
        }""",
        encoding="utf-8",
    )
    from_file = make_config(file=path)
    assert get(from_file, "transport/link/tx/lease") == 3000  # the file's choice is kept
    assert get(from_file, "scouting/multicast/enabled") is False  # tuning where it is silent
    assert get(from_file, "listen/endpoints") == ["tcp/127.0.0.1:17447"]
    assert get(slave_config(file=path), "listen/endpoints") == ["tcp/127.0.0.1:17447"]
    overridden = make_config(listen=["tcp/127.0.0.1:27447"], file=path)
    assert get(overridden, "listen/endpoints") == ["tcp/127.0.0.1:27447"]


def test_unreadable_file_is_a_config_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"bad\.json5"):
        make_config(file=bad)
    with pytest.raises(ConfigError, match=r"missing\.json5"):
        make_config(file=tmp_path / "missing.json5")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def test_cmd_put_on_loopback_arrives_and_decodes() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    keys = Keys(f"test_{uuid.uuid4().hex[:12]}")
    sent = examples()[0]
    received: list[Cmd] = []
    arrived = threading.Event()
    matched = threading.Event()

    def on_sample(sample: zenoh.Sample) -> None:
        received.append(codec.decode_cmd(sample.payload.to_bytes()))
        arrived.set()

    def on_matching(status: zenoh.MatchingStatus) -> None:
        if status.matching:
            matched.set()

    with (
        zenoh.open(slave_config(listen=[endpoint])) as slave,
        zenoh.open(master_config(connect=[endpoint])) as master,
    ):
        sub = slave.declare_subscriber(keys.cmd, on_sample)
        pub = master.declare_publisher(keys.cmd)
        listener = pub.declare_matching_listener(on_matching)
        try:
            # The stubs type matching_status as bool; at runtime it is a MatchingStatus.
            if getattr(pub.matching_status, "matching", False):
                matched.set()
            assert matched.wait(10.0), "subscriber never matched: discovery failed"
            pub.put(codec.encode(sent))
            assert arrived.wait(10.0), "cmd not received"
        finally:
            listener.undeclare()
            pub.undeclare()
            sub.undeclare()
    assert received == [sent]


def test_the_transport_drops_messages_over_the_size_limit() -> None:
    import json

    from common.zenoh_config import MAX_MESSAGE_SIZE, make_config

    cfg = make_config("peer", listen=[], connect=[])
    assert json.loads(cfg.get_json("transport/link/rx/max_message_size")) == MAX_MESSAGE_SIZE
    assert MAX_MESSAGE_SIZE >= 4 * 65536  # the largest message (scan) passes with room


def test_the_daemons_refuse_shared_memory() -> None:
    """A local peer's payload over 3 KiB would otherwise make a daemon map its 16 MiB pool."""
    import json

    from common.zenoh_config import make_config

    default = json.loads(zenoh.Config().get_json("transport/shared_memory/enabled"))
    cfg = make_config("peer", listen=[], connect=[])
    assert json.loads(cfg.get_json("transport/shared_memory/enabled")) is False
    assert default is True  # else this tuning key has become redundant: drop it
