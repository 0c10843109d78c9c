"""Headless demo: the robot's look-ahead point tracks a figure eight; prints what it did."""

from __future__ import annotations

import argparse
import math

from slave import lookahead as la
from slave.control import ControlParams, Reference, control
from slave.dynamics import DriveModel, PlantState, step
from slave.robot import RobotParams


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--duration", type=float, default=30.0, help="simulated seconds (30)")


def run(args: argparse.Namespace) -> int:
    robot = RobotParams()
    model = DriveModel.from_params(robot)
    params = ControlParams()
    lp = la.LookaheadParams()
    dt = 1e-3
    state = PlantState.at_pose(0.0, -0.3, 0.0, model)
    look = la.initial(0.3, lp)
    path = 0.0
    print("t [s]   x [m]   y [m]  heading [deg]  v [m/s]  tracking error [mm]")
    for i in range(round(args.duration / dt) + 1):
        t = i * dt
        s, c = math.sin(0.2 * t), math.cos(0.2 * t)
        s2, c2 = math.sin(0.4 * t), math.cos(0.4 * t)
        ref = Reference((s, 0.5 * s2), (0.2 * c, 0.2 * c2), (-0.04 * s, -0.08 * s2))
        look = la.plan(look, 0.3, lp, dt)
        out = control(state, ref, look, (0.0, 0.0), model, robot, params, dt)
        if i % 2000 == 0:
            v, _ = state.speed(model)
            err = math.hypot(out.y[0] - ref.pos[0], out.y[1] - ref.pos[1])
            print(
                f"{t:5.1f} {state.x:7.3f} {state.y:7.3f} "
                f"{math.degrees(state.heading(model)):10.1f} {v:8.3f} {1000 * err:12.2f}"
            )
        nxt = step(state, out.tau, model, dt)
        path += math.hypot(nxt.x - state.x, nxt.y - state.y)
        state = nxt
        look = la.advance(look, lp, dt)
    print(f"path length {path:.2f} m in {args.duration:.0f} s")
    return 0
