"""teleop master: the operator side — a haptic device mapped by eq. (19), force rendering.

``--device sim`` is a simulated PHANTOM Omni held by a scripted operator (``--script``, a TOML
file of timed segments; default: the shipped demo drive). Defaults connect to a slave on
tcp/127.0.0.1:7447 with scouting off. The master exits 0 at the end of the script (the robot
is told to stop), or on Ctrl-C / SIGTERM.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import threading
from pathlib import Path

from common.config import load
from common.errors import ConfigError
from common.keys import DEFAULT_ROBOT
from common.link import ShimParams
from common.zenoh_config import DEFAULT_ENDPOINT

log = logging.getLogger("master")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--device",
        choices=["sim"],
        default="sim",
        help="haptic device: sim = simulated PHANTOM Omni with a scripted hand",
    )
    p.add_argument(
        "--script",
        type=Path,
        help="operator script (TOML) for --device sim; a shipped name "
        "(demo, push_wall) or a path (default: demo)",
    )
    p.add_argument("--robot", default=DEFAULT_ROBOT, help=f"robot id (default: {DEFAULT_ROBOT})")
    link = p.add_mutually_exclusive_group()
    link.add_argument(
        "--connect",
        metavar="EP",
        help=f"Zenoh endpoint to connect to (default: {DEFAULT_ENDPOINT})",
    )
    link.add_argument("--listen", metavar="EP", help="listen instead (the slave connects)")
    p.add_argument("--mode", choices=["peer", "client"], help="Zenoh mode (default: peer)")
    p.add_argument("--config", type=Path, help="TOML file of master parameters (see docs)")
    p.add_argument(
        "--print-config",
        action="store_true",
        help="print every parameter with its default and range as TOML, and exit",
    )
    p.add_argument("--zenoh-config", type=Path, help="json5 Zenoh config file (flags override)")
    p.add_argument("--delay-ms", type=float, help="delay shim: one-way delay added to outgoing")
    p.add_argument("--jitter-ms", type=float, help="delay shim: ± uniform jitter")
    p.add_argument("--loss", type=float, help="delay shim: loss probability of outgoing")
    p.add_argument("--seed", type=int, default=0, help="seed of the shim (default: 0)")


def shim_from_args(args: argparse.Namespace, base: ShimParams) -> ShimParams:
    changes = {
        k: v
        for k, v in (
            ("delay_ms", args.delay_ms),
            ("jitter_ms", args.jitter_ms),
            ("loss", args.loss),
        )
        if v is not None
    }
    try:
        return dataclasses.replace(base, seed=args.seed, **changes)
    except ConfigError as exc:
        raise ConfigError(f"command line: {exc}") from exc


def run(args: argparse.Namespace) -> int:
    from master.core import MasterParams
    from master.device import DeviceSample
    from master.node import MasterNode
    from master.operator import ScriptedHand, load_script, shipped_script, step_with_hand
    from master.sim_omni import SimulatedOmni
    from slave.cli import zenoh_config_from_args
    from slave.node import install_signal_handlers

    params = load(args.config, MasterParams) if args.config else MasterParams()
    if args.print_config:
        from common.config import to_toml

        print(to_toml(params), end="")
        return 0
    script_arg = args.script or Path("demo")
    path = script_arg if script_arg.suffix == ".toml" else shipped_script(str(script_arg))
    script = load_script(path)
    hand = ScriptedHand(script, params.hand)
    omni = SimulatedOmni(params.omni)

    def step(dt: float) -> DeviceSample:
        return step_with_hand(omni, hand, dt)

    def done() -> bool:
        return hand.done(omni.t)

    zcfg = zenoh_config_from_args(args, default_listen=False)
    log.info("operator script %s (%.1f s)", path.name, hand.duration)
    stop = threading.Event()
    install_signal_handlers(stop)
    node = MasterNode(
        params,
        omni,
        step,
        zcfg,
        robot_id=args.robot,
        shim=shim_from_args(args, ShimParams()),
        done=done,
    )
    return node.run(stop)
