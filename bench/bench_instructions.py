"""Instructions per control tick of the lockstep runner, counted by valgrind (box-independent).

Usage: python -m bench.bench_instructions [--scenario NAME] [--seconds S] [--top N] [--self N]

The real-time factor of ``bench.bench_scenarios`` moves 2-5x from one day to another on the
same kind of VM (its reference loop shows it), which drowns a 10 % change. Instructions do not
move: ``valgrind --tool=callgrind`` counts the instructions the process retires, the same count
for the same binary and inputs whatever else the machine does. This runs the scenario in
lockstep twice under callgrind, for 1 s and for 1 + S simulated seconds (both at once, one per
core), and prints the difference divided by the extra control ticks: start-up (imports, map,
route plan) cancels out. It also prints what that count means in time at the rate this box
retires instructions right now (the same run timed natively), so a reader can see which
share of a tick is the count and which the box.

With ``--top N`` it also lists the N compiled functions that cost the most per tick (inclusive:
with what they call), from ``callgrind_annotate`` of the same two runs, differenced the same way.
With ``--self N`` it lists the N functions of any kind (CPython's float boxing, numpy,
chipmunk, the compiled ones) that cost the most per tick by themselves (exclusive).

Takes 2-6 minutes on the 2-core VM (callgrind runs code ~50x slower). Needs valgrind (Debian
package ``valgrind``; not needed by the tests, so ``make system-deps`` does not install it).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import lab.lockstep as lockstep
from common import native
from lab.scenario import load_scenario

BASE_S = 1.0
"""Simulated seconds of the short run, whose count is subtracted (start-up and the first tick)."""
DT = 1e-3
"""Control period of the shipped scenarios [s]."""
COLLECTED = re.compile(r"Collected\s*:\s*(\d+)")
ANNOTATED = re.compile(r"^\s*([\d,]+) \([\s\d.]+%\)\s+\S*?:(CPyDef_\w+)")
"""A ``callgrind_annotate --inclusive=yes`` line of a compiled (mypyc) function."""
ANY = re.compile(r"^\s*([\d,]+) \([\s\d.]+%\)\s+(\S+)")
"""A ``callgrind_annotate`` line of any function (``file:function``)."""


def child(name: str, seconds: float) -> None:
    """Run ``name`` in lockstep for ``seconds`` simulated (the measured process)."""
    sc = load_scenario(name).with_duration(seconds)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        outcome = lockstep.run_lockstep(sc, tmp)
        wall = time.perf_counter() - t0
    print(f"ticks {round(outcome.sim_time / DT)} wall {wall:.6f}")


def counted(name: str, seconds: float, out_dir: Path) -> subprocess.Popen[str]:
    """Start ``child(name, seconds)`` under callgrind; its count is on its stderr."""
    env = {**os.environ, "PYTHONHASHSEED": "0"}
    cmd = [
        "valgrind",
        "--tool=callgrind",
        f"--callgrind-out-file={out_dir / f'callgrind.{seconds:g}.out'}",
        sys.executable,
        "-m",
        "bench.bench_instructions",
        "--child",
        name,
        "--seconds",
        repr(seconds),
    ]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def collected(proc: subprocess.Popen[str], what: str) -> tuple[int, int]:
    """(instructions, ticks) of a finished :func:`counted` run; exits with its stderr if not."""
    out, err = proc.communicate()
    match = COLLECTED.search(err)
    ticks = re.search(r"ticks (\d+)", out)
    if proc.returncode != 0 or match is None or ticks is None:
        sys.exit(
            f"bench_instructions: the {what} run failed (exit {proc.returncode}):\n{err[-3000:]}"
        )
    return int(match.group(1)), int(ticks.group(1))


def inclusive(out_file: Path, exclusive: bool = False) -> dict[str, int]:
    """Inclusive instructions of each compiled function in a callgrind output file; with
    ``exclusive``, each function's own instructions, every function (not only compiled)."""
    flags = ["--auto=no"] if exclusive else ["--inclusive=yes"]
    text = subprocess.run(
        ["callgrind_annotate", *flags, "--threshold=100", str(out_file)],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    costs: dict[str, int] = {}
    for line in text.splitlines():
        match = (ANY if exclusive else ANNOTATED).match(line)
        if match:
            name = match.group(2).rsplit(":", 1)[-1]
            if name == "PROGRAM":  # the header's total, not a function
                continue
            costs[name] = costs.get(name, 0) + int(match.group(1).replace(",", ""))
    return costs


def per_tick(
    out_dir: Path, seconds: float, extra: int, n: int, exclusive: bool
) -> list[tuple[float, str]]:
    """The ``n`` costliest functions per tick: the long run's costs less the short run's."""
    short = inclusive(out_dir / f"callgrind.{BASE_S:g}.out", exclusive)
    long = inclusive(out_dir / f"callgrind.{BASE_S + seconds:g}.out", exclusive)
    return sorted(((c - short.get(f, 0)) / extra, f) for f, c in long.items())[::-1][:n]


def readable(symbol: str) -> str:
    """``CPyDef_sim___SimRobot___step`` → ``sim.SimRobot.step``."""
    return symbol.removeprefix("CPyDef_").replace("___", ".")


def native_us_per_tick(name: str, seconds: float) -> float:
    """Wall-clock µs per tick of the same run, natively now (best of 2; the box's speed).

    :attr:`~lab.lockstep.Outcome.wall_time` is the loop's own time (no imports, no map
    loading or route planning), so no short run needs subtracting here.
    """
    sc = load_scenario(name).with_duration(BASE_S + seconds)
    best = float("inf")
    for _ in range(2):
        with tempfile.TemporaryDirectory() as tmp:
            outcome = lockstep.run_lockstep(sc, tmp)
        best = min(best, outcome.wall_time / (outcome.sim_time / DT) * 1e6)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="amroffice-tour", help="shipped scenario name")
    parser.add_argument(
        "--seconds", type=float, default=2.0, help="simulated seconds counted (after the first)"
    )
    parser.add_argument(
        "--top", type=int, default=0, metavar="N", help="also list the N costliest functions"
    )
    parser.add_argument(
        "--self",
        type=int,
        default=0,
        metavar="N",
        help="also list the N functions of any kind costliest by themselves (exclusive)",
    )
    parser.add_argument("--child", metavar="NAME", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args.child, args.seconds)
        return
    if not args.seconds > 0.0:
        parser.error(f"--seconds {args.seconds!r} must be > 0")
    if shutil.which("valgrind") is None:
        sys.exit("bench_instructions: valgrind not found (apt-get install valgrind)")
    compiled = native.compiled()
    print(
        f"lockstep instructions per control tick, {args.scenario}, simulated "
        f"{BASE_S:g}..{BASE_S + args.seconds:g} s, {len(compiled)} of {len(native.MODULES)} "
        f"per-tick modules compiled with mypyc (valgrind --tool=callgrind)"
    )
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        short = counted(args.scenario, BASE_S, Path(tmp))
        long = counted(args.scenario, BASE_S + args.seconds, Path(tmp))
        ir_short, ticks_short = collected(short, f"{BASE_S:g} s")
        ir_long, ticks_long = collected(long, f"{BASE_S + args.seconds:g} s")
        took = time.perf_counter() - t0
        extra = ticks_long - ticks_short
        top = per_tick(Path(tmp), args.seconds, extra, args.top, False) if args.top else []
        own = per_tick(Path(tmp), args.seconds, extra, args.self, True) if args.self else []
    count = (ir_long - ir_short) / extra
    print(f"  {ir_short:,} and {ir_long:,} instructions ({took:.0f} s under callgrind)")
    print(f"  {count:,.0f} instructions per 1 ms control tick")
    if top:
        print("  costliest compiled functions, instructions per tick with what they call:")
        for cost, symbol in top:
            print(f"    {cost:10,.0f}  {100.0 * cost / count:5.1f} %  {readable(symbol)}")
    if own:
        print("  costliest functions by themselves (exclusive), instructions per tick:")
        for cost, symbol in own:
            print(f"    {cost:10,.0f}  {100.0 * cost / count:5.1f} %  {readable(symbol)}")
    us = native_us_per_tick(args.scenario, args.seconds)
    rate = count / us
    print(
        f"  natively now: {us:.0f} us per tick, i.e. this box retires {rate:,.0f} instructions "
        f"per us; 20x real time (50 us a tick) needs {50.0 * rate:,.0f} per tick at that rate"
    )


if __name__ == "__main__":
    main()
