"""The ``teleop`` command: one entry point, one subcommand per job.

Subcommand modules are imported lazily so ``teleop --help`` stays fast and a missing optional
piece cannot break the others.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import re
import sys
from collections.abc import Callable, Sequence

from common import __version__

# name -> (module, help); each module defines add_arguments(parser) and run(args) -> int
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("lab.demo", "run slave + master on loopback (browser UI, or --device sim)"),
    "master": ("master.cli", "run the operator side (haptic device, eq. 19 mapping) on Zenoh"),
    "slave": ("slave.cli", "run the robot side (simulated P3-DX in an ARIA map) on Zenoh"),
    "router": ("lab.router", "host a Zenoh router so master and slave can meet across hosts"),
    "run": ("lab.run_cli", "run a scenario (lockstep or --realtime) and record it"),
    "plot": ("lab.plots", "write the figures (paper Figs. 6-8 and more) of a run directory"),
    "replay": ("lab.replay_cli", "publish a recorded run (run.mcap) on Zenoh"),
}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``teleop`` parser, with the options of ``command`` (a name in SUBCOMMANDS).

    Only that subcommand's module is imported; the others are listed by name and help. All of
    them at once cost every daemon start 1.1 s of CPU (``lab.plots`` pulls in matplotlib), and
    the tests start a few hundred.
    """
    parser = argparse.ArgumentParser(
        prog="teleop",
        description=(
            "passive-teleop: passive haptic teleoperation of a differential-drive robot "
            "(Pioneer 3-DX) with potential-field force feedback over Eclipse Zenoh."
        ),
        epilog="Run 'teleop COMMAND --help' for the options of one command.",
    )
    parser.add_argument("--version", action="version", version=f"passive-teleop {__version__}")
    parser.add_argument(
        "--log-level",
        default="info",
        choices=["debug", "info", "warning", "error"],
        help="logging verbosity (default: info)",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        if name != command:
            sub.add_parser(name, help=help_text)
            continue
        module = importlib.import_module(module_name)
        p = sub.add_parser(name, help=help_text, description=module.__doc__)
        p.add_argument(
            "--log-level",
            default=argparse.SUPPRESS,
            choices=["debug", "info", "warning", "error"],
            help="logging verbosity (default: info)",
        )
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def command_of(argv: Sequence[str]) -> str | None:
    """The subcommand named in ``argv``: its first word that is one (no option of ``teleop``
    itself takes a subcommand's name as its value)."""
    return next((arg for arg in argv if arg in SUBCOMMANDS), None)


_NEGATIVE = re.compile(r"-(\d|\.\d)")
"""A value that starts like a negative number (``-5.157,8.727,180``, ``-0.5``)."""


def valued_options(parser: argparse.ArgumentParser) -> set[str]:
    """Every option string of ``parser`` and its subcommands that takes exactly one value."""
    out: set[str] = set()
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                out |= valued_options(sub)
        elif action.option_strings and action.nargs is None:
            out.update(action.option_strings)
    return out


def join_negative_values(argv: Sequence[str], options: set[str]) -> list[str]:
    """``--pose -5.1,8.7,180`` as ``--pose=-5.1,8.7,180``.

    argparse takes a value that starts with ``-`` for an option unless it is a plain
    negative number, so a vector like ``-5.157,8.727,180`` after ``--pose`` failed with
    "expected one argument"."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        arg = argv[i]
        if arg in options and i + 1 < len(argv) and _NEGATIVE.match(argv[i + 1]):
            out.append(f"{arg}={argv[i + 1]}")
            i += 2
            continue
        out.append(arg)
        i += 1
    return out


def main(argv: Sequence[str] | None = None) -> int:
    raw = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(command_of(raw))
    args = parser.parse_args(join_negative_values(raw, valued_options(parser)))
    logging.basicConfig(
        level=getattr(logging, args.log_level.upper()),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    run: Callable[[argparse.Namespace], int] | None = getattr(args, "_run", None)
    if run is None:
        parser.print_help()
        return 2
    from common.errors import TeleopError

    try:
        return run(args)
    except TeleopError as exc:
        print(f"teleop {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
