"""Both 1 kHz loops while a browser shows the operator UI: what a user's small machine does.

Usage: python -m bench.bench_ui_load [--seconds S] [--no-browser] [--no-realtime] [--pages N]
                                     [--ui-rate HZ]

Starts what ``make demo`` starts, with its defaults: ``teleop slave`` and ``teleop master
--device viser`` on free loopback ports (the master also listening on one, so this process
hears its commands), and opens the page in headless Debian Chromium (software WebGL, normal
priority, as a user's browser) through playwright. Nobody touches the page. After a settling
time it measures, for ``--seconds``:

- each loop's tick times, from its own stamps: the slave stamps every ``feedback`` and the
  master every ``cmd`` when its tick starts; the rate and the p99 period error
  (|period − 1 ms|) come from their differences;
- each loop's late ticks (started > 0.5 ms after the deadline), from the overrun counts both
  daemons log each second (a late tick is late against the loop's own deadline grid, which
  the stamps alone cannot show: the master phase-locks its grid);
- the CPU time of every process;
- each page's own view of its main thread (a script installed before the page loads): frames
  drawn per second (requestAnimationFrame), tasks over 200 ms (PerformanceObserver
  'longtask') and how late a 50 ms timer ran at worst (the deadman heartbeat is such a
  timer, master/ui/heartbeat.py).

It prints them against the targets of docs/performance.md (≥ 990 Hz, ≤ 1 % late, p99 period
error ≤ 300 µs).
"""

from __future__ import annotations

import argparse
import math
import os
import re
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--ignore-gpu-blocklist",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
PAGE_PROBE = """
  window.__bench = {frames: 0, gaps: [], long: []};
  (() => {
    const b = window.__bench;
    let last = performance.now();
    setInterval(() => { const n = performance.now(); b.gaps.push([n, n - last]); last = n; }, 50);
    try {
      new PerformanceObserver((l) => {
        for (const e of l.getEntries()) b.long.push([e.startTime, e.duration]);
      }).observe({entryTypes: ["longtask"]});
    } catch (e) {}
    const f = () => { b.frames++; requestAnimationFrame(f); };
    requestAnimationFrame(f);
  })();
"""
"""Installed in each page before it loads: frame count, timer gaps, long tasks."""

LINE = re.compile(
    r"loop (?P<hz>\d+) Hz, (?P<late>[\d.]+) % late, p99 period error (?P<p99>\d+) us, "
    r"(?P<overruns>\d+) overruns"
)
SETTLE_S = 10.0
"""Seconds after the page is up before measuring (the page's first frames, the map upload)."""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of process ``pid`` and its reaped children [s]."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return sum(int(f) for f in fields[11:15]) / os.sysconf("SC_CLK_TCK")


def chromium_pids() -> list[int]:
    """PIDs of the chromium processes of this user (the browser playwright started)."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if (d / "comm").read_text().strip() in ("chromium", "chrome"):
                    out.append(int(d.name))
            except OSError:
                pass
    return out


def windows(log: Path, t_from: int) -> list[dict[str, float]]:
    """The status lines of ``log`` after its first ``t_from`` bytes, parsed."""
    text = log.read_bytes()[t_from:].decode(errors="replace")
    return [{k: float(v) for k, v in m.groupdict().items()} for m in LINE.finditer(text)]


def summary(name: str, stamps: list[float], rows: list[dict[str, float]]) -> str:
    if len(stamps) < 1000 or not rows:
        return f"{name}: too few ticks seen ({len(stamps)}) or no status lines (see its log)"
    t = np.sort(np.asarray(stamps))
    periods = np.diff(t)
    rate = len(periods) / (t[-1] - t[0])
    p99 = float(np.percentile(np.abs(periods - 1e-3), 99)) * 1e6
    worst = float(np.max(periods)) * 1e3
    late = statistics.mean(r["late"] for r in rows)
    overruns = rows[-1]["overruns"] - rows[0]["overruns"]
    ok = rate >= 990 and late <= 1.0 and p99 <= 300
    return (
        f"{name:6s} {rate:6.1f} Hz over {len(periods)} periods, p99 period error {p99:4.0f} us "
        f"(longest period {worst:.1f} ms), late ticks {late:.2f} % ({overruns:.0f} overruns)"
        f"  [{'meets' if ok else 'misses'} the targets]"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="measured time [s]")
    parser.add_argument("--no-browser", action="store_true", help="daemons only")
    parser.add_argument("--pages", type=int, default=1, help="browser pages on the UI")
    parser.add_argument(
        "--no-realtime", action="store_true", help="pass --no-realtime to both daemons"
    )
    parser.add_argument(
        "--ui-rate", type=float, help="pass --ui-rate HZ to the master (default: its own)"
    )
    args = parser.parse_args()
    rt = ["--no-realtime"] if args.no_realtime else []
    ui = ["--ui-rate", f"{args.ui_rate:g}"] if args.ui_rate is not None else []
    ep = f"tcp/127.0.0.1:{free_port()}"
    web = free_port()
    tmp = Path(tempfile.mkdtemp(prefix="bench-ui-load-"))
    cmd = [sys.executable, "-m", "lab.cli"]
    logs = {"slave": tmp / "slave.log", "master": tmp / "master.log"}
    procs: dict[str, subprocess.Popen[bytes]] = {}
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    procs["slave"] = subprocess.Popen(
        [*cmd, "slave", "--listen", ep, *rt],
        stdout=logs["slave"].open("wb"),
        stderr=subprocess.STDOUT,
        env=env,
    )
    master_ep = f"tcp/127.0.0.1:{free_port()}"
    zcfg = tmp / "master.json5"
    zcfg.write_text(
        f'{{ mode: "peer", connect: {{ endpoints: ["{ep}"] }}, '
        f'listen: {{ endpoints: ["{master_ep}"] }} }}\n'
    )
    master = ["master", "--device", "viser", "--zenoh-config", str(zcfg), "--port", str(web)]
    procs["master"] = subprocess.Popen(
        [*cmd, *master, *rt, *ui],
        stdout=logs["master"].open("wb"),
        stderr=subprocess.STDOUT,
        env=env,
    )
    try:
        deadline = time.monotonic() + 60
        while b"operator UI: open" not in logs["master"].read_bytes():
            if time.monotonic() > deadline or procs["master"].poll() is not None:
                sys.exit(f"the master did not start: {logs['master'].read_text()[-2000:]}")
            time.sleep(0.1)
        url = f"http://127.0.0.1:{web}"
        endpoints = [ep, master_ep]
        if args.no_browser:
            measure(args, logs, procs, None, url, endpoints)
            return
        from playwright.sync_api import sync_playwright

        with sync_playwright() as p:
            browser = p.chromium.launch(
                executable_path=str(CHROMIUM), headless=True, args=CHROMIUM_ARGS
            )
            try:
                pages = []
                for _ in range(args.pages):
                    page = browser.new_page(viewport={"width": 1280, "height": 800})
                    page.add_init_script(PAGE_PROBE)
                    page.goto(url, timeout=120_000)
                    page.wait_for_selector("canvas", timeout=120_000)
                    pages.append(page)
                measure(args, logs, procs, browser, url, endpoints, pages)
            finally:
                browser.close()
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()


def measure(
    args: argparse.Namespace,
    logs: dict[str, Path],
    procs: dict[str, subprocess.Popen[bytes]],
    browser: object | None,
    url: str,
    endpoints: list[str],
    pages: list[Any] | None = None,
) -> None:
    import zenoh

    from common.keys import Keys
    from common.zenoh_config import make_config

    what = f"{args.pages} page(s) of {url} in headless Chromium" if browser else "no browser"
    print(f"settling {SETTLE_S:.0f} s, then measuring {args.seconds:.0f} s ({what})", flush=True)
    time.sleep(SETTLE_S)
    stamps: dict[str, list[float]] = {"slave": [], "master": []}
    keys = Keys()
    measuring = [True]

    def stamp_of(name: str) -> Any:
        import msgpack

        def on_sample(sample: zenoh.Sample) -> None:
            if measuring[0]:
                stamps[name].append(float(msgpack.unpackb(sample.payload.to_bytes())["stamp"]))

        return on_sample

    session = zenoh.open(make_config("peer", listen=[], connect=endpoints))
    subs = [
        session.declare_subscriber(keys.feedback, stamp_of("slave")),
        session.declare_subscriber(keys.cmd, stamp_of("master")),
    ]
    marks = {k: p.stat().st_size for k, p in logs.items()}
    cpu0 = {k: cpu_seconds(p.pid) for k, p in procs.items()}
    chrome = chromium_pids()
    chrome0 = sum(cpu_seconds(pid) for pid in chrome)
    pages = pages or []
    probe = "() => [window.__bench.frames, performance.now()]"
    page0 = [page.evaluate(probe) for page in pages]
    t0 = time.monotonic()
    time.sleep(args.seconds)
    measuring[0] = False
    wall = time.monotonic() - t0
    page_lines = [page_summary(k, page, page0[k]) for k, page in enumerate(pages)]
    for sub in subs:
        sub.undeclare()
    session.close()
    cpu = {k: (cpu_seconds(p.pid) - cpu0[k]) / wall for k, p in procs.items()}
    alive = [pid for pid in chrome if Path(f"/proc/{pid}").exists()]
    chrome_cpu = (sum(cpu_seconds(pid) for pid in alive) - chrome0) / wall
    for name in ("slave", "master"):
        print(summary(name, stamps[name], windows(logs[name], marks[name])))
    setup = [
        line.split("loop: ", 1)[1]
        for line in logs["slave"].read_text(errors="replace").splitlines()
        if " loop: " in line
    ]
    print(f"loop set-up: {setup[0] if setup else '?'}")
    print(
        "CPU (share of one core): "
        + ", ".join(f"{k} {100 * v:.0f} %" for k, v in cpu.items())
        + (f", chromium {100 * chrome_cpu:.0f} %" if browser else "")
        + f"; load average {os.getloadavg()[0]:.2f}"
    )
    for line in page_lines:
        print(line)


def page_summary(k: int, page: Any, start: list[float]) -> str:
    """Page ``k``'s frames per second, long tasks and worst timer lateness since ``start``
    ([frames, page time in ms] read when the measurement began)."""
    frames, now, gaps, long = page.evaluate(
        "() => [window.__bench.frames, performance.now(), window.__bench.gaps, window.__bench.long]"
    )
    t_from = start[1]
    late = [g for t, g in gaps if t >= t_from]
    tasks = [d for t, d in long if t >= t_from]
    fps = (frames - start[0]) / max(1e-9, (now - t_from) / 1e3)
    worst = max(late, default=math.nan) - 50.0
    over = sum(1 for d in tasks if d > 200.0)
    return (
        f"page {k}: {fps:.1f} frames/s; 50 ms timer late by ≤ {worst:.0f} ms; "
        f"{len(tasks)} main-thread tasks over 50 ms, {over} over 200 ms "
        f"(longest {max(tasks, default=0.0):.0f} ms)"
    )


if __name__ == "__main__":
    main()
