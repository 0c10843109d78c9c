"""Command-line options shared by ``teleop slave`` and ``teleop master`` (one definition each)."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any

import zenoh

from common.errors import ConfigError
from common.keys import DEFAULT_ROBOT
from common.link import ShimParams
from common.zenoh_config import DEFAULT_ENDPOINT, make_config


def add_link_arguments(p: argparse.ArgumentParser, *, listens_by_default: bool) -> None:
    """--robot, --listen | --connect, --mode, --zenoh-config."""
    p.add_argument("--robot", default=DEFAULT_ROBOT, help=f"robot id (default: {DEFAULT_ROBOT})")
    link = p.add_mutually_exclusive_group()
    if listens_by_default:
        link.add_argument(
            "--listen",
            metavar="EP",
            help=f"Zenoh endpoint to listen on (default: {DEFAULT_ENDPOINT})",
        )
        link.add_argument(
            "--connect",
            metavar="EP",
            help="connect to a router/peer instead (e.g. tcp/127.0.0.1:7446); "
            "then nothing is listened on",
        )
    else:
        link.add_argument(
            "--connect",
            metavar="EP",
            help=f"Zenoh endpoint to connect to (default: {DEFAULT_ENDPOINT})",
        )
        link.add_argument("--listen", metavar="EP", help="listen instead (the other side connects)")
    p.add_argument("--mode", choices=["peer", "client"], help="Zenoh mode (default: peer)")
    p.add_argument("--zenoh-config", type=Path, help="json5 Zenoh config file (flags override)")
    p.add_argument(
        "--realtime",
        action="store_true",
        help="run the 1 kHz loop at SCHED_FIFO priority (needs root or rtprio); "
        "tighter timing on a busy machine",
    )


def add_config_arguments(p: argparse.ArgumentParser, what: str) -> None:
    """--config, --print-config."""
    p.add_argument("--config", type=Path, help=f"TOML file of {what} parameters")
    p.add_argument(
        "--print-config",
        action="store_true",
        help="print every parameter with its default and range as TOML, and exit",
    )


def add_shim_arguments(p: argparse.ArgumentParser) -> None:
    """--delay-ms, --jitter-ms, --loss (the delay shim on this side's outgoing messages)."""
    p.add_argument("--delay-ms", type=float, help="delay shim: one-way delay added to outgoing")
    p.add_argument("--jitter-ms", type=float, help="delay shim: ± uniform jitter")
    p.add_argument("--loss", type=float, help="delay shim: loss probability of outgoing")


def shim_from_args(
    args: argparse.Namespace, base: ShimParams, seed: int | None = None
) -> ShimParams:
    """``base`` with the shim flags that were given applied (validated)."""
    changes: dict[str, Any] = {
        k: v
        for k, v in (
            ("delay_ms", args.delay_ms),
            ("jitter_ms", args.jitter_ms),
            ("loss", args.loss),
        )
        if v is not None
    }
    if seed is not None:
        changes["seed"] = seed
    try:
        return dataclasses.replace(base, **changes)
    except ConfigError as exc:
        raise ConfigError(f"command line: {exc}") from exc


def zenoh_config_from_args(args: argparse.Namespace, *, listens_by_default: bool) -> zenoh.Config:
    """Zenoh config from --zenoh-config, --mode, --listen, --connect (flags win over the file).

    With a file, only the flags given override it. Without one, the slave listens on the
    loopback default and the master connects to it, unless told otherwise.
    """
    listen = [args.listen] if args.listen else None
    connect = [args.connect] if args.connect else None
    if args.zenoh_config is not None:
        return make_config(args.mode, listen=listen, connect=connect, file=args.zenoh_config)
    if connect is None and listen is None:
        if listens_by_default:
            listen = [DEFAULT_ENDPOINT]
        else:
            connect = [DEFAULT_ENDPOINT]
    return make_config(args.mode or "peer", listen=listen or [], connect=connect or [])
