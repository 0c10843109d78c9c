"""Run a command and say where the box's CPU went meanwhile, by kind of process.

Usage: python tools/cpu_census.py [--interval S] -- COMMAND [ARG ...]

Samples /proc every ``--interval`` seconds (0.5) while COMMAND runs, and prints the CPU
seconds (user + system) each kind of process used: ``teleop slave``, ``teleop master`` and
the other subcommands, pytest and its xdist workers, Chromium, AMRISim, Xvfb, the rest by
name. Every process on the box is counted, not only COMMAND's: a run on a busy box shows the
box. A process that starts and ends between two samples is missed (it is counted from its
first sample on), so use it for the large shares, not for exact totals. Exits with
COMMAND's exit code. This is how docs/performance.md (CI) found that the suite's CPU went to
its daemons' start-ups.
"""

from __future__ import annotations

import argparse
import collections
import os
import re
import subprocess
import sys
import time

TICK = os.sysconf("SC_CLK_TCK")


def kind(cmdline: str) -> str:
    """A short label for a process by its command line."""
    m = re.search(r"lab\.cli (\S+)|bin/teleop (\S+)", cmdline)
    if m:
        return "teleop " + (m.group(1) or m.group(2))
    if "exec(eval(sys.stdin.readline()))" in cmdline or "pytest" in cmdline:
        return "pytest and its workers"
    if "multiprocessing" in cmdline:
        return "python multiprocessing children"
    lowered = cmdline.lower()
    for name in ("chromium", "amrisim", "xvfb"):
        if name in lowered:
            return name
    return os.path.basename(cmdline.split(" ")[0]) or "?"


def sample(seen: dict[int, list[object]], first: bool) -> None:
    """Add every process of /proc to ``seen`` (pid -> [kind, cpu at first sight, cpu now])."""
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        pid = int(entry)
        try:
            with open(f"/proc/{pid}/stat") as f:
                stat = f.read()
            fields = stat[stat.rindex(")") + 2 :].split()
            cpu = (int(fields[11]) + int(fields[12])) / TICK
            if pid not in seen:
                with open(f"/proc/{pid}/cmdline") as f:
                    cmdline = f.read().replace("\0", " ").strip()
                if not cmdline:
                    continue  # a kernel thread
                # processes already running when the census began count from now
                seen[pid] = [kind(cmdline), cpu if first else 0.0, cpu]
            else:
                seen[pid][2] = cpu
        except (OSError, ValueError, IndexError):
            continue  # ended meanwhile


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--interval", type=float, default=0.5, help="seconds between samples")
    parser.add_argument("command", nargs=argparse.REMAINDER, help="-- COMMAND [ARG ...]")
    args = parser.parse_args()
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not command:
        parser.error("give the command to run after --")
    seen: dict[int, list[object]] = {}
    sample(seen, first=True)
    t0 = time.monotonic()
    proc = subprocess.Popen(command)
    while proc.poll() is None:
        time.sleep(args.interval)
        sample(seen, first=False)
    wall = time.monotonic() - t0
    total: collections.Counter[str] = collections.Counter()
    count: collections.Counter[str] = collections.Counter()
    for label, before, now in seen.values():
        assert isinstance(label, str) and isinstance(before, float) and isinstance(now, float)
        if now - before > 0.0:
            total[label] += now - before
            count[label] += 1
    print(f"\ncpu_census: {' '.join(command)}: {wall:.0f} s of wall time", file=sys.stderr)
    for label, seconds in total.most_common(15):
        print(f"  {seconds:8.1f} s of CPU  {count[label]:5d} processes  {label}", file=sys.stderr)
    cpu = sum(total.values())
    print(f"  {cpu:8.1f} s of CPU in all, {cpu / wall:.2f} cores on average", file=sys.stderr)
    return proc.returncode


if __name__ == "__main__":
    sys.exit(main())
