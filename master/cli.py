"""teleop master: the operator side — a haptic device mapped by eq. (19), force rendering.

``--device sim`` is a simulated PHANTOM Omni held by a scripted operator (``--script``, a TOML
file of timed segments; default: the shipped demo drive). Defaults connect to a slave on
tcp/127.0.0.1:7447 with scouting off. The master exits 0 at the end of the script (the robot
is told to stop), or on Ctrl-C / SIGTERM.
"""

from __future__ import annotations

import argparse
import logging
import threading
from pathlib import Path

from common.cli_args import (
    add_config_arguments,
    add_link_arguments,
    add_shim_arguments,
    shim_from_args,
    zenoh_config_from_args,
)
from common.config import load
from common.link import ShimParams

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
    add_link_arguments(p, listens_by_default=False)
    add_config_arguments(p, "master")
    add_shim_arguments(p)
    p.add_argument("--seed", type=int, default=0, help="seed of the shim (default: 0)")


def run(args: argparse.Namespace) -> int:
    from master.core import MasterParams
    from master.device import DeviceSample
    from master.node import MasterNode
    from master.operator import ScriptedHand, load_script, shipped_script, step_with_hand
    from master.sim_omni import SimulatedOmni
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

    zcfg = zenoh_config_from_args(args, listens_by_default=False)
    log.info("operator script %s (%.1f s)", path.name, hand.duration)
    stop = threading.Event()
    install_signal_handlers(stop)
    node = MasterNode(
        params,
        omni,
        step,
        zcfg,
        robot_id=args.robot,
        shim=shim_from_args(args, ShimParams(), seed=args.seed),
        realtime=args.realtime,
        done=done,
    )
    return node.run(stop)
