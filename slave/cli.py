"""teleop slave: the robot side (plant, laser, perception, control) in an ARIA map, on Zenoh.

Defaults work on one machine with no flags: it listens on tcp/127.0.0.1:7447 with scouting
off, in the shipped office map, from its RobotHome. Stop it with Ctrl-C or SIGTERM: the robot
is commanded to zero and the process exits 0.
"""

from __future__ import annotations

import argparse
import logging
import math
import threading
from pathlib import Path

from common.config import load
from common.errors import ConfigError
from common.keys import DEFAULT_ROBOT
from common.zenoh_config import DEFAULT_ENDPOINT, make_config

log = logging.getLogger("slave")


def parse_pose(text: str) -> tuple[float, float, float]:
    """'X,Y,THETA_DEG' → (x m, y m, θ rad)."""
    try:
        x, y, th = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"pose {text!r} must be X,Y,THETA_DEG (metres, metres, degrees), e.g. 1.0,1.5,0"
        ) from None
    if not all(math.isfinite(v) for v in (x, y, th)):
        raise argparse.ArgumentTypeError(f"pose {text!r} must be finite numbers")
    return x, y, math.radians(th)


def zenoh_config_from_args(args: argparse.Namespace, default_listen: bool):  # type: ignore[no-untyped-def]
    """Zenoh config from --zenoh-config, --mode, --listen, --connect (flags win over the file).

    With a file, only the flags given override it. Without one, the slave listens on the
    loopback default (the master connects to it) unless told otherwise.
    """
    listen = [args.listen] if args.listen else None
    connect = [args.connect] if args.connect else None
    if args.zenoh_config is not None:
        return make_config(args.mode, listen=listen, connect=connect, file=args.zenoh_config)
    if default_listen:
        if connect is None and listen is None:
            listen = [DEFAULT_ENDPOINT]
    elif connect is None and listen is None:
        connect = [DEFAULT_ENDPOINT]
    return make_config(args.mode or "peer", listen=listen or [], connect=connect or [])


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--world",
        default="office",
        help="shipped world name (office, AMROffice, columbia, triangle, ActivMediaLab) "
        "or path to an ARIA .map file (default: office)",
    )
    p.add_argument("--pose", type=parse_pose, help="start pose X,Y,THETA_DEG (default: RobotHome)")
    p.add_argument("--robot", default=DEFAULT_ROBOT, help=f"robot id (default: {DEFAULT_ROBOT})")
    link = p.add_mutually_exclusive_group()
    link.add_argument(
        "--listen", metavar="EP", help=f"Zenoh endpoint to listen on (default: {DEFAULT_ENDPOINT})"
    )
    link.add_argument(
        "--connect",
        metavar="EP",
        help="connect to a router/peer instead "
        "(e.g. tcp/127.0.0.1:7446); the slave then does not listen",
    )
    p.add_argument("--mode", choices=["peer", "client"], help="Zenoh mode (default: peer)")
    p.add_argument("--config", type=Path, help="TOML file of slave parameters (see docs)")
    p.add_argument(
        "--print-config",
        action="store_true",
        help="print every parameter with its default and range as TOML, and exit",
    )
    p.add_argument("--zenoh-config", type=Path, help="json5 Zenoh config file (flags override)")
    p.add_argument("--seed", type=int, default=0, help="seed of the laser noise (default: 0)")
    p.add_argument("--delay-ms", type=float, help="delay shim: one-way delay added to outgoing")
    p.add_argument("--jitter-ms", type=float, help="delay shim: ± uniform jitter")
    p.add_argument("--loss", type=float, help="delay shim: loss probability of outgoing")


def build(args: argparse.Namespace):  # type: ignore[no-untyped-def]
    """Load config, map and world; fail early with file/line/key errors."""
    import dataclasses

    from slave.mapfile import load_map
    from slave.node import SlaveConfig, world_path
    from slave.world import World, start_pose

    cfg = load(args.config, SlaveConfig) if args.config else SlaveConfig()
    shim = cfg.shim
    changes = {
        k: v
        for k, v in (
            ("delay_ms", args.delay_ms),
            ("jitter_ms", args.jitter_ms),
            ("loss", args.loss),
        )
        if v is not None
    }
    if changes:
        try:
            shim = dataclasses.replace(shim, **changes)
        except ConfigError as exc:
            raise ConfigError(f"command line: {exc}") from exc
        cfg = dataclasses.replace(cfg, shim=shim)
    data = load_map(world_path(args.world))
    world = World(data, cfg.sim.robot)
    pose, why = start_pose(world, args.pose)
    log.info("%s", why)
    zcfg = zenoh_config_from_args(args, default_listen=True)
    return cfg, world, pose, zcfg


def run(args: argparse.Namespace) -> int:
    from slave.node import SlaveConfig, SlaveNode, install_signal_handlers

    if args.print_config:
        from common.config import to_toml

        print(to_toml(load(args.config, SlaveConfig) if args.config else SlaveConfig()), end="")
        return 0

    cfg, world, pose, zcfg = build(args)
    stop = threading.Event()
    install_signal_handlers(stop)
    node = SlaveNode(cfg, world, pose, zcfg, robot_id=args.robot, seed=args.seed)
    return node.run(stop)
