"""Build the ``zenoh.Config`` of our daemons: loopback, no scouting, fast reconnect, short lease.

The slave is a peer listening on :data:`DEFAULT_ENDPOINT`; the master is a peer connecting to
it; no router is needed. Order of precedence (lowest first): zenoh's defaults, our tuning
(:data:`TUNING`), the optional json5 ``file``, then the explicit ``mode``/``listen``/
``connect`` arguments. A tuning key is applied only where the file left zenoh's default, so a
file can still enable scouting or lengthen the lease on purpose.
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Final

import zenoh

from common.errors import ConfigError, TeleopError

DEFAULT_PORT: Final = 7447
DEFAULT_ENDPOINT: Final = f"tcp/127.0.0.1:{DEFAULT_PORT}"
"""Where the slave listens and the master connects by default (loopback only)."""

MAX_MESSAGE_SIZE: Final = 262_144
"""Largest message the transport reassembles, bytes: 4 x the largest message limit (scan,
64 KiB, common/codec.py); anything bigger is dropped before it reaches Python."""

MODES: Final = ("peer", "client", "router")
PROTOCOLS: Final = ("tcp", "tls", "udp", "quic")

TUNING: Final[dict[str, Any]] = {
    "scouting/multicast/enabled": False,
    "scouting/gossip/enabled": False,
    "connect/retry": {"period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 1.5},
    "listen/retry": {"period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 1.5},
    # A frozen peer (SIGSTOP, hung host) is noticed after the lease, not 10 s later.
    "transport/link/tx/lease": 1000,
    "transport/link/tx/keep_alive": 4,
    # A 100 MB put on cmd would otherwise be reassembled (default limit 1 GiB) and handed to
    # the callback; above this the transport drops the message and keeps the session.
    "transport/link/rx/max_message_size": MAX_MESSAGE_SIZE,
    # No shared-memory transport: with it (zenoh's default) a peer on the same host that puts
    # a payload over 3 KiB makes the receiver map that peer's 16 MiB SHM pool, so any local
    # process could grow a daemon's memory by 16 MiB per pool. teleop messages are small (the
    # largest, scan, is a few KiB): copying them over loopback costs nothing measurable.
    "transport/shared_memory/enabled": False,
}
"""Our settings, key → value (json), applied where the file keeps zenoh's default."""

_HOST = r"(?:\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9](?:[A-Za-z0-9.-]{0,251}[A-Za-z0-9])?)"
_ENDPOINT_RE = re.compile(rf"(?P<proto>[a-z]+)/(?P<host>{_HOST}):(?P<port>[0-9]{{1,5}})")


def check_endpoint(endpoint: str, *, listen: bool = False) -> str:
    """Return ``endpoint`` if it looks like ``PROTO/HOST:PORT``, else raise ConfigError.

    PROTO is one of :data:`PROTOCOLS`, HOST a name, IPv4 address or ``[IPv6]``; PORT is
    1..65535 (0, "any free port", only when ``listen``).
    """
    hint = f"expected PROTO/HOST:PORT, e.g. {DEFAULT_ENDPOINT}"
    if not isinstance(endpoint, str):
        raise ConfigError(f"Zenoh endpoint {endpoint!r} is not a string ({hint})")
    match = _ENDPOINT_RE.fullmatch(endpoint)
    if match is None:
        raise ConfigError(f"Zenoh endpoint {endpoint!r} is malformed ({hint})")
    if match["proto"] not in PROTOCOLS:
        raise ConfigError(
            f"Zenoh endpoint {endpoint!r}: protocol {match['proto']!r} is not one of "
            f"{', '.join(PROTOCOLS)}"
        )
    port = int(match["port"])
    if not (0 if listen else 1) <= port <= 65535:
        allowed = "0..65535" if listen else "1..65535"
        raise ConfigError(f"Zenoh endpoint {endpoint!r}: port {port} outside {allowed}")
    return endpoint


def _insert(cfg: zenoh.Config, key: str, value: Any) -> None:
    try:
        cfg.insert_json5(key, json.dumps(value))
    except zenoh.ZError as exc:
        raise ConfigError(f"Zenoh config key {key} = {value!r} rejected: {exc}") from exc


def make_config(
    mode: str | None = None,
    listen: Sequence[str] | None = None,
    connect: Sequence[str] | None = None,
    file: str | Path | None = None,
) -> zenoh.Config:
    """A ``zenoh.Config`` for one daemon.

    ``mode`` (default "peer"), ``listen`` and ``connect`` replace the file's values when given
    (not None). Without a file, missing endpoints mean none: the session neither listens nor
    connects (zenoh's own default would listen on every interface). Raise ConfigError for a
    bad mode, endpoint or file.
    """
    if mode is not None and mode not in MODES:
        raise ConfigError(f"Zenoh mode {mode!r} is not one of {', '.join(MODES)}")
    listen_eps = None if listen is None else [check_endpoint(e, listen=True) for e in listen]
    connect_eps = None if connect is None else [check_endpoint(e) for e in connect]
    if file is not None:
        try:
            cfg = zenoh.Config.from_file(str(file))
        except zenoh.ZError as exc:
            raise ConfigError(f"{file}: cannot load Zenoh config: {exc}") from exc
    else:
        cfg = zenoh.Config()
        mode = "peer" if mode is None else mode
        listen_eps = [] if listen_eps is None else listen_eps
        connect_eps = [] if connect_eps is None else connect_eps
    defaults = zenoh.Config()
    for key, value in TUNING.items():
        if cfg.get_json(key) == defaults.get_json(key):
            _insert(cfg, key, value)
    if mode is not None:
        _insert(cfg, "mode", mode)
    if listen_eps is not None:
        _insert(cfg, "listen/endpoints", listen_eps)
    if connect_eps is not None:
        _insert(cfg, "connect/endpoints", connect_eps)
    return cfg


def slave_config(
    listen: Sequence[str] | None = None, file: str | Path | None = None
) -> zenoh.Config:
    """Config of the slave: a peer listening on ``listen``.

    Without ``listen`` the file's endpoints are kept, or, with no file, :data:`DEFAULT_ENDPOINT`.
    """
    if listen is None and file is None:
        listen = (DEFAULT_ENDPOINT,)
    return make_config(None if file is not None else "peer", listen=listen, file=file)


def master_config(
    connect: Sequence[str] | None = None, file: str | Path | None = None
) -> zenoh.Config:
    """Config of the master: a peer connecting to ``connect``.

    Without ``connect`` the file's endpoints are kept, or, with no file, :data:`DEFAULT_ENDPOINT`
    (and then the master listens nowhere).
    """
    if connect is None and file is None:
        connect = (DEFAULT_ENDPOINT,)
    return make_config(None if file is not None else "peer", connect=connect, file=file)


_SOURCE_LOCATION = re.compile(r"\s*at \S+\.rs:\d+\.?")


def zenoh_reason(exc: BaseException) -> str:
    """The text of a zenoh error without the Rust source locations it carries."""
    return _SOURCE_LOCATION.sub("", str(exc)).strip()


def open_session(config: zenoh.Config) -> zenoh.Session:
    """``zenoh.open`` with a clear error (a client whose router is down fails here at once)."""
    try:
        return zenoh.open(config)
    except zenoh.ZError as exc:
        raise TeleopError(
            f"cannot open the Zenoh session: {zenoh_reason(exc)}; check --connect/--listen "
            f"and that the router or peer is running"
        ) from None
