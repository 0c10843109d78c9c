"""The master's end of the link to its browser-UI process (``teleop master --device viser``).

The operator UI (viser's web server, the page's scene, plots and controls) runs in a process
of its own (:mod:`master.ui.process`), so its Python threads never hold the GIL the 1 kHz
haptic loop needs: in one process they made the loop late by up to 0.7 ms on 1-2 % of its
ticks, with no browser connected at all (docs/performance.md, "The UI beside the loop").

Over a ``multiprocessing`` pipe (pickled dicts, a few kB/s):

- UI → master, at 50 Hz and at once on a change: ``("input", {...})`` — the deadman as the
  UI decides it (controller, ticked, heartbeat fresh, no E-stop), the hand on the stylus,
  the *Force scale* and *Max speed* sliders; ``("reset", id)`` for *Reset pose*;
  ``("ready", url)`` once the web server listens.
- master → UI, at the UI rate: ``("view", {...})`` — the newest ``state`` and ``scan`` as
  received (bytes; the UI decodes them), the force, where the stylus is, the engagement, the
  master's link, loop and real-time figures and why it last let go of an engagement;
  ``("reset_reply", id, reason)``.

Safety: the deadman the master uses is the UI's, and only while its input is fresh: no
input for :data:`INPUT_TIMEOUT` (the UI process hung or died) is a released deadman. The
bridge's thread does little Python per call (attribute reads, a pickle): it shares the GIL
with the loop.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import multiprocessing
import threading
import time
from typing import Any

from master.mapping import MappedCommand
from master.node import MasterNode
from master.ui.link import cap_speed
from master.ui.process import UiSettings, run_ui
from master.ui.stylus import BrowserStylus

log = logging.getLogger("master")

INPUT_TIMEOUT = 0.5
"""The UI's deadman counts only while its last input is younger than this [s]."""
STATUS_PERIOD = 0.2
"""How often the view carries the slower figures (RTT percentiles, loop, real-time) [s]."""
START_TIMEOUT = 90.0
"""How long the UI process may take to start its web server [s]."""


class UiBridge:
    """Starts the UI process and keeps it and the master in step; see the module docstring."""

    def __init__(self, node: MasterNode, stylus: BrowserStylus, settings: UiSettings) -> None:
        self.node, self.stylus, self.settings = node, stylus, settings
        self._input: dict[str, Any] = {}
        self._input_at = -math.inf
        self._ready = threading.Event()
        self.url = ""
        self._stop = threading.Event()
        self._send_lock = threading.Lock()
        self.last_command: MappedCommand | None = None
        full = node.params.mapping.max_speed

        def limit(command: MappedCommand) -> MappedCommand:
            self.last_command = out = cap_speed(command, self.max_speed, full)
            return out

        node.command_filter = limit
        node.forward_scans = True
        ctx = multiprocessing.get_context("spawn")
        self._conn, child = ctx.Pipe(duplex=True)
        self._proc = ctx.Process(
            target=run_ui, args=(child, settings), name="teleop-ui", daemon=True
        )
        self._thread = threading.Thread(target=self._run, name="ui-bridge", daemon=True)
        self._stale_logged = False

    # -- what the device and the loop read (any thread) ------------------------------------

    def fresh(self, now: float) -> bool:
        """Whether the UI's input is recent enough to be trusted."""
        return now - self._input_at <= INPUT_TIMEOUT

    def deadman(self) -> bool:
        """The UI's deadman, while its input is fresh."""
        return bool(self._input.get("deadman", False)) and self.fresh(time.monotonic())

    def force_scale(self) -> float:
        return float(self._input.get("force_scale", 1.0))

    @property
    def max_speed(self) -> float:
        return float(self._input.get("max_speed", self.node.params.mapping.max_speed))

    # -- lifecycle ------------------------------------------------------------------------------

    def start(self) -> str:
        """Start the UI process and wait until its web server listens; return its URL."""
        self._proc.start()
        self._thread.start()
        deadline = time.monotonic() + START_TIMEOUT
        while not self._ready.wait(0.1):
            if not self._proc.is_alive():
                raise RuntimeError(f"the operator UI process exited ({self._proc.exitcode})")
            if time.monotonic() > deadline:
                raise RuntimeError(f"the operator UI did not start within {START_TIMEOUT} s")
        return self.url

    def alive(self) -> bool:
        return self._proc.is_alive()

    def close(self) -> None:
        """Tell the UI process to stop, wait for it (then end it), stop the thread."""
        self._stop.set()
        self._send(("quit",))
        self._proc.join(timeout=5.0)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(timeout=2.0)
        self._thread.join(timeout=2.0)
        self._conn.close()

    def __enter__(self) -> UiBridge:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the bridge thread ----------------------------------------------------------------------

    def _send(self, msg: tuple[Any, ...]) -> None:
        # a UI process that is gone cannot be told: its deadman goes stale, the loop stops
        with self._send_lock, contextlib.suppress(OSError, EOFError, ValueError):
            self._conn.send(msg)

    def _run(self) -> None:
        period = 1.0 / self.settings.rate_hz
        next_view = next_status = 0.0
        sent_state = sent_scan = b""
        status: dict[str, Any] = {}
        while not self._stop.is_set():
            self.node.beside.join()
            try:
                if self._conn.poll(min(period, 0.02)):
                    self._handle(self._conn.recv())
            except (EOFError, OSError):
                if not self._stop.is_set():
                    log.error("the operator UI process is gone: deadman released")
                self._input_at = -math.inf
                return
            now = time.monotonic()
            if not self.fresh(now) and self._ready.is_set() and not self._stale_logged:
                self._stale_logged = True
                log.warning(
                    "no input from the operator UI for %.1f s: deadman released",
                    now - self._input_at,
                )
            if now < next_view:
                continue
            next_view = now + period
            node = self.node
            view: dict[str, Any] = {
                "force_world": node.core.last_force_world,
                "stylus": self.stylus.state.position,
                "stylus_force": self.stylus.force,
                "engaged": node.core.engaged,
                "release": node.release,
                "link": node.link_up(now),
            }
            state, scan = node.latest_state_bytes, node.latest_scan_bytes
            if state is not sent_state:
                view["state"], sent_state = state, state
            if scan is not sent_scan:
                view["scan"], sent_scan = scan, scan
            if now >= next_status:
                next_status = now + STATUS_PERIOD
                status = self._status()
                view["status"] = status
            self._send(("view", view))

    def _status(self) -> dict[str, Any]:
        """The master's slower figures for the page's status panel and the facts file."""
        node = self.node
        try:
            p50, p99 = node.rtt_percentiles()
        except RuntimeError:  # the deque grew while being read; next time
            p50 = p99 = math.nan
        w = node.loop.window
        cmd = self.last_command
        return {
            "session": node.session_id,
            "rtt_p50": p50 / 1e3,
            "rtt_p99": p99 / 1e3,
            "loop": (w.rate_hz, w.late_share, w.period_error_p99, node.loop.overruns),
            "realtime": (node.rt.granted, node.rt.refused),
            "fault": node.step.status.fault,
            "enable": cmd.enable if cmd is not None else False,
            "vel": cmd.vel if cmd is not None else (0.0, 0.0),
        }

    def _handle(self, msg: tuple[Any, ...]) -> None:
        kind = msg[0]
        if kind == "input":
            data: dict[str, Any] = msg[1]
            self._input = data
            self._input_at = time.monotonic()
            self._stale_logged = False
            if data.get("dragging"):
                self.stylus.drag(tuple(data["hand"]))  # type: ignore[arg-type]
            elif self.stylus.dragging:
                self.stylus.release()
        elif kind == "ready":
            self.url = str(msg[1])
            self._ready.set()
        elif kind == "reset":
            threading.Thread(target=self._reset, args=(msg[1],), daemon=True).start()

    def _reset(self, rid: int) -> None:
        """*Reset pose* from the page (its own thread: the slave's answer takes a while)."""
        try:
            reply = self.node.request_reset()
            why = "" if reply.done else reply.reason or "refused by the slave"
        except Exception as exc:  # TeleopError (no answer) or anything unforeseen
            why = str(exc)
        self._send(("reset_reply", rid, why))


def settings_from(args: Any, node: MasterNode, stylus: BrowserStylus, world: str) -> UiSettings:
    """The UI process's settings from ``teleop master``'s arguments."""
    return UiSettings(
        world=world,
        host=args.host,
        port=args.port,
        rate_hz=args.ui_rate,
        heartbeat_s=args.heartbeat_s,
        heartbeat_ceiling_s=args.heartbeat_ceiling_s,
        facts_path=str(args.ui_facts) if args.ui_facts else "",
        mapping=node.params.mapping,
        stylus=dataclasses.replace(stylus.params),
        log_level=logging.getLogger().level,
    )
