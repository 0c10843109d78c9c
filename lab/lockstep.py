"""Headless lockstep run of a scenario: both daemons' per-tick code, one simulated clock.

One loop advances simulated time in control periods (1 ms). Each period:

* **master** (every ``1 / master.rate``): the daemon's own tick, :class:`~master.step.MasterStep`:
  what the slave → master link delivered (the newest feedback acts; states also go to the
  goal-seeking operator), the simulated Omni stepped under the operator's hand, the command
  mapped (eq. 19) and the force rendered; the ``cmd`` goes into the master → slave link;
* **slave**: the daemon's own tick, :class:`~slave.step.SlaveStep`: the commands the link
  delivered this tick (the newest valid one acts, older ones are ``superseded``, as in the
  daemon; the master's liveliness token counts as alive), the
  :class:`~slave.sim.SimRobot` stepped, ``feedback`` every tick, ``state`` at
  ``slave.state_rate`` and ``scan`` per laser scan into the slave → master link.

Each link is a :class:`~common.delay_shim.DelayShim` with the scenario's delay, jitter and loss
(seeded from the run seed). Messages cross it as dataclasses: the msgpack codec is the only
daemon code not run (it is tested on its own). Nothing reads the wall clock except the
progress bar and the real-time factor, so the same seed gives the same run, to the byte.

Recording (:class:`~lab.recording.Recorder`, slave's view, ``t`` = simulated time): every
state (50 Hz) with the device force and the ``extra`` columns of :data:`EXTRA`, every scan
(10 Hz), and cmd and feedback decimated to the state ticks (the feedback recorded just before
each state, so the CSV's F_o/F_v are of that tick); ``full_rate`` records all of them (1 kHz).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import sys
import time
from collections.abc import Callable
from math import hypot
from pathlib import Path
from typing import Any, Final, NamedTuple

from common import codec
from common.delay_shim import DelayShim
from common.errors import ConfigError
from common.messages import Cmd, Feedback, Scan, State
from common.rate import startup_objects_frozen
from common.world.mapfile import load_map
from lab import energy_log
from lab.passivity_log import PASSIVITY_COLUMNS, PassivityLog
from lab.recording import SUMMARY_NAME, Recorder
from lab.scenario import Goal, LinkParams, Scenario
from master.device import DeviceSample
from master.sim.goal_operator import GoalHand
from master.sim.omni import SimulatedOmni
from master.sim.operator import ScriptedHand, step_with_hand
from master.sim.route import plan_route
from master.step import MasterStep
from slave.sim import SimRobot
from slave.step import SlaveStep
from slave.world import World, start_pose

log = logging.getLogger(__name__)

SESSION: Final = "lockstep"
"""Master session id of lockstep runs (fixed, so runs are reproducible)."""
EXTRA: Final = (
    "stylus_x", "stylus_y", "cmd_vx", "cmd_vy", "clearance_now",
    *PASSIVITY_COLUMNS, "goal_dist", *energy_log.LEDGER_COLUMNS,
)  # fmt: skip
"""Extra CSV columns: stylus displacement [m, device x/y = world X/Y], commanded ŷ̇ [m/s],
current footprint clearance [m], the passivity observers (:data:`PASSIVITY_COLUMNS`), the
distance of P0 to the current goal [m] (only with goals) and the slave's energy ledger
(:data:`lab.energy_log.LEDGER_COLUMNS`, J)."""
REST_SPEED: Final = 1e-3
"""Below this |v| [m/s] and |ω| [rad/s] the robot counts as at rest."""

Pose = tuple[float, float, float]


def seeds(run_seed: int) -> dict[str, int]:
    """The seeds of one run's random streams, derived from the run seed."""
    return {
        "laser": run_seed,
        "to_slave": (run_seed * 2 + 1_000_003) % 2**31,
        "to_master": (run_seed * 2 + 2_000_003) % 2**31,
    }


def build_world(sc: Scenario) -> tuple[World, Pose, str]:
    """The scenario's world and start pose (with a note saying where it came from)."""
    world = World(load_map(sc.world_file), sc.slave.sim.robot)
    pose, why = start_pose(world, sc.start)
    return world, pose, why


def operator_hand(
    sc: Scenario, seed: int, world: World | None = None, start: Pose | None = None
) -> ScriptedHand:
    """The scenario's operator: the scripted hand, or the goal-seeking one if it has goals
    (which plans its route in ``world`` from ``start``: both are needed then)."""
    script = sc.script_for(seed)
    hand = sc.master.hand
    if not sc.goals:
        return ScriptedHand(script, hand)
    if world is None or start is None:
        raise ValueError("a goal-seeking operator needs the world and the start pose")
    legs = plan_route(world.grid, start[:2], [g.xy for g in sc.goals], sc.route)
    return GoalHand(script, legs, [g.radius for g in sc.goals], sc.master.mapping, sc.seek, hand)


def make_shim(link: LinkParams, seed: int) -> DelayShim[Any]:
    return DelayShim(
        link.delay_ms / 1000.0, link.jitter_ms / 1000.0, link.loss, seed, link.keep_order
    )


class GoalResult(NamedTuple):
    label: str
    xy: tuple[float, float]
    radius: float
    reached_at: float | None
    """Simulated time the robot's P0 first came within ``radius`` [s], None if never."""


class GoalTracker:
    """The goals in order, checked against the true pose: goal i counts once i − 1 has."""

    def __init__(self, goals: tuple[Goal, ...]) -> None:
        self.goals = goals
        self.reached: list[float] = []

    @property
    def current(self) -> Goal | None:
        i = len(self.reached)
        return self.goals[i] if i < len(self.goals) else None

    def distance(self, x: float, y: float) -> float:
        g = self.current or (self.goals[-1] if self.goals else None)
        return math.nan if g is None else hypot(x - g.xy[0], y - g.xy[1])

    def update(self, t: float, x: float, y: float) -> Goal | None:
        """The goal reached at ``t`` by P0 at (x, y), if any."""
        g = self.current
        if g is not None and hypot(x - g.xy[0], y - g.xy[1]) <= g.radius:
            self.reached.append(t)
            return g
        return None

    def results(self) -> list[GoalResult]:
        return [
            GoalResult(g.label, g.xy, g.radius, self.reached[i] if i < len(self.reached) else None)
            for i, g in enumerate(self.goals)
        ]


@dataclasses.dataclass
class Outcome:
    """What a run did (also written to ``summary.json`` under ``"scenario"``)."""

    scenario: str
    seed: int
    mode: str
    out_dir: Path
    sim_time: float
    """Simulated (lockstep) or wall-clock (realtime) time run [s]."""
    wall_time: float
    """Wall-clock time the loop took [s]."""
    ended: str
    """Why the run ended: ``done`` (operator done, robot at rest) or ``duration``."""
    goals: list[GoalResult]
    contacts: int
    min_speed: float
    """Lowest forward speed v of the run [m/s] (negative: it reversed)."""
    max_force: float
    """Largest |F_o + F_v| sent to the master [N]."""
    rtt_p50_ms: float | None
    passivity: dict[str, float] = dataclasses.field(default_factory=dict)
    """Lowest observed energy per port over every tick [J], largest device force [N]
    (:meth:`lab.passivity_log.PassivityLog.summary`)."""
    rejects: dict[str, int] = dataclasses.field(default_factory=dict)
    """The slave's rejected commands by reason (``superseded``: older arrivals of a tick)."""
    energy_ledger: dict[str, Any] = dataclasses.field(default_factory=dict)
    """The slave's energy ledger at the end (:func:`lab.energy_log.summary`)."""

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return self.sim_time / self.wall_time if self.wall_time > 0.0 else math.inf

    @property
    def success(self) -> bool | None:
        """Every goal reached with no contact (None for a scenario without goals)."""
        if not self.goals:
            return None
        return self.contacts == 0 and all(g.reached_at is not None for g in self.goals)

    def to_json(self) -> dict[str, Any]:
        return {
            "name": self.scenario,
            "seed": self.seed,
            "mode": self.mode,
            "sim_time_s": self.sim_time,
            "wall_time_s": self.wall_time,
            "realtime_factor": self.realtime_factor,
            "ended": self.ended,
            "success": self.success,
            "contacts": self.contacts,
            "min_forward_speed_mps": self.min_speed,
            "max_feedback_force_N": self.max_force,
            "passivity": self.passivity,
            "slave_rejects": self.rejects,
            "goals": [
                {
                    "label": g.label,
                    "xy": list(g.xy),
                    "radius_m": g.radius,
                    "reached_at_s": g.reached_at,
                }
                for g in self.goals
            ],
        }


def add_outcome(out_dir: Path, outcome: Outcome) -> None:
    """Add the outcome to the run's ``summary.json`` (written by the recorder on close)."""
    path = out_dir / SUMMARY_NAME
    summary = json.loads(path.read_text(encoding="utf-8"))
    summary["scenario"] = outcome.to_json()
    if outcome.energy_ledger:
        summary["energy_ledger"] = outcome.energy_ledger
    path.write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")


def run_meta(sc: Scenario, seed: int, mode: str) -> dict[str, Any]:
    return {
        "scenario": sc.name,
        "scenario_file": str(sc.source),
        "seed": seed,
        "mode": mode,
        "world": sc.world_file.stem,
        "world_file": str(sc.world_file),
        "operator": sc.script_source,
        "novice": sc.script.novice,
        "link": dataclasses.asdict(sc.link),
        "goals": [{"label": g.label, "xy": list(g.xy), "radius": g.radius} for g in sc.goals],
    }


Progress = Callable[[float], None]


def run_lockstep(
    sc: Scenario,
    out_dir: str | Path,
    seed: int | None = None,
    *,
    full_rate: bool = False,
    progress: bool = False,
    wire: bool = False,
) -> Outcome:
    """Run ``sc`` in lockstep, recording into ``out_dir``; returns what happened.

    ``seed`` defaults to the scenario's; ``progress`` shows a tqdm bar on stderr. ``wire``
    sends every message across the links as the daemons do, encoded by the codec and
    decoded (validated) on arrival, instead of as dataclasses (slower; the same run: the
    tests compare the two).
    """
    seed = sc.seed if seed is None else seed
    out = Path(out_dir)
    world, start, why = build_world(sc)
    s = seeds(seed)
    cfg = sc.slave
    p = cfg.sim
    dt = p.dt
    mp = sc.master
    per = round(1.0 / (mp.rate * dt))
    if per < 1 or abs(per * mp.rate * dt - 1.0) > 1e-9:
        raise ConfigError(
            f"master.rate = {mp.rate:g} Hz must be the control rate {1 / dt:g} Hz divided by a "
            "whole number in a lockstep run"
        )
    state_every = max(1, round(1.0 / (cfg.state_rate * dt)))
    tracker = GoalTracker(sc.goals)
    first_goal = sc.goals[0].xy if sc.attract and sc.goals else None
    robot = SimRobot(world, p, start, seed=s["laser"], goal=first_goal)
    slave = SlaveStep(robot, cfg, start)
    slave.token(SESSION, True)
    omni = SimulatedOmni(mp.omni)
    hand = operator_hand(sc, seed, world, start)
    goal_hand = hand if isinstance(hand, GoalHand) else None
    master = MasterStep(omni, mp, SESSION)
    master.slave_alive = True  # the slave is there from the start

    def device(dt_: float, link_up: bool) -> DeviceSample:
        return step_with_hand(omni, hand, dt_)

    plog = PassivityLog()
    up: DelayShim[Cmd | bytes] = make_shim(sc.link, s["to_slave"])
    down: DelayShim[Feedback | State | Scan | bytes] = make_shim(sc.link, s["to_master"])

    def wire_in(msgs: list[Feedback | State | Scan | bytes]) -> list[Feedback | State | Scan]:
        """What the master receives: decoded and validated if they crossed as bytes."""
        return [codec.decode_any(m) if isinstance(m, bytes) else m for m in msgs]

    n_ticks = math.ceil(sc.duration / dt - 1e-9)
    cmd: Cmd | None = None
    mtick = None
    engaged = False
    min_speed = math.inf
    max_force = 0.0
    contacts = 0
    ended = "duration"
    rest_ticks = 0
    pbar = _progress(sc, progress)
    wall0 = time.perf_counter()
    with Recorder(out, run_meta(sc, seed, "lockstep")) as rec, startup_objects_frozen():
        rec.event(0.0, "start", f"{sc.name} seed {seed}, lockstep; {why}")
        k = 0
        for k in range(n_ticks):
            now = k * dt
            # -- master ---------------------------------------------------------------------
            if k % per == 0:
                newest: Feedback | None = None  # the newest of the tick acts, as in the daemon
                for msg in wire_in(down.pop_ready(now)):
                    if isinstance(msg, Feedback):
                        newest = msg
                    elif isinstance(msg, State):
                        master.state(msg, now)
                        if goal_hand is not None:
                            goal_hand.observe(omni.t, msg.pose, msg.speed[0])
                if newest is not None:
                    master.feedback(newest, now)
                mo = master.tick(now, device)
                mtick, cmd = mo.tick, mo.cmd
                plog.master(mtick)
                up.push(codec.encode(cmd) if wire else cmd, now)
                if mtick.engaged != engaged:
                    engaged = mtick.engaged
                    rec.event(now, "engaged" if engaged else "released", "")
                if full_rate:
                    rec.cmd(now, cmd)
            # -- slave ----------------------------------------------------------------------
            so = slave.tick(now, up.pop_ready(now))
            tick, fb = so.tick, so.feedback
            if so.scan is not None:
                down.push(codec.encode(so.scan) if wire else so.scan, now)
                rec.scan(now, so.scan)
            down.push(codec.encode(fb) if wire else fb, now)
            plog.slave(fb)
            v = tick.speed[0]
            if v < min_speed:
                min_speed = v
            f2 = fb.force[0] * fb.force[0] + fb.force[1] * fb.force[1]
            if f2 > max_force:
                max_force = f2
            if robot.contacts != contacts:
                contacts = robot.contacts
                rec.event(now, "contact", f"at ({tick.pose[0]:.3f}, {tick.pose[1]:.3f}) m")
            if full_rate:
                rec.feedback(now, fb)
            if so.state is not None:
                st = so.state
                down.push(codec.encode(st) if wire else st, now)
                x, y = tick.pose[0], tick.pose[1]
                reached = tracker.update(now, x, y)
                if reached is not None:
                    rec.event(now, "goal_reached", reached.label)
                    nxt = tracker.current
                    if sc.attract:
                        robot.goal = nxt.xy if nxt is not None else None
                if not full_rate:
                    assert cmd is not None
                    rec.cmd(now, cmd)
                    rec.feedback(now, fb)
                assert mtick is not None
                pos, f_dev = mtick.sample.position, mtick.device_force
                extra = {
                    "stylus_x": pos[0],
                    "stylus_y": pos[1],
                    "cmd_vx": cmd.vel[0] if cmd is not None else 0.0,
                    "cmd_vy": cmd.vel[1] if cmd is not None else 0.0,
                    "clearance_now": min(robot.last_clearance, 1e3),
                    **plog.columns(mtick, fb),
                }
                if sc.goals:
                    extra["goal_dist"] = tracker.distance(x, y)
                extra.update(energy_log.columns(robot.ledger, robot.end.tank))
                rec.state(now, st, device_force=(f_dev[0], f_dev[1]), extra=extra)
                if k % 1000 < state_every:
                    pbar(now)
            at_rest = abs(v) < REST_SPEED and abs(tick.speed[1]) < REST_SPEED
            rest_ticks = rest_ticks + 1 if at_rest else 0
            if sc.end_when_done and rest_ticks > state_every and hand.done(omni.t):
                ended = "done"
                break
        sim_time = (k + 1) * dt
        rec.event(sim_time, "end", ended)
        rec.set_rtt(master.rtt_all)
    wall = time.perf_counter() - wall0
    pbar(math.inf)
    outcome = Outcome(
        scenario=sc.name,
        seed=seed,
        mode="lockstep",
        out_dir=out,
        sim_time=sim_time,
        wall_time=wall,
        ended=ended,
        goals=tracker.results(),
        contacts=robot.contacts,
        min_speed=min_speed if math.isfinite(min_speed) else 0.0,
        max_force=math.sqrt(max_force),
        rtt_p50_ms=median(master.rtt_all),
        passivity=plog.summary(),
        rejects=slave.rejects.snapshot(),
        energy_ledger=energy_log.summary(robot.ledger, robot.end.tank),
    )
    add_outcome(out, outcome)
    return outcome


def median(values: list[float]) -> float | None:
    if not values:
        return None
    ordered = sorted(values)
    return ordered[len(ordered) // 2]


def _progress(sc: Scenario, enabled: bool) -> Progress:
    """A callback showing simulated time on a tqdm bar (stderr); ``inf`` closes it."""
    if not enabled:
        return lambda t: None
    from tqdm import tqdm  # type: ignore[import-untyped]  # (no stubs shipped)

    bar = tqdm(
        total=round(sc.duration, 1),
        unit="s",
        desc=f"{sc.name} (simulated s)",
        file=sys.stderr,
        dynamic_ncols=True,
        bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} [{elapsed}, {rate_fmt}]",
    )

    def update(t: float) -> None:
        if math.isinf(t):
            bar.close()
            return
        bar.update(round(t, 1) - bar.n)

    return update
