"""Turn the slave's resultant repulsive force into a safe device force (design §1, §5).

Pipeline, once per servo tick (``output``), all in the master's clock passed in as ``now``:

1. world → device axes (X → x, Y → y, z = 0) and scale (device N per world N);
2. NaN/∞ → 0, counted as a fault, after which the force ramps in again;
3. clamp the magnitude to ``max_force``;
4. staleness: feedback older than ``stale_after`` fades linearly to zero over ``stale_ramp``
   (a stale force is never held); when it comes back, it ramps in again;
5. engage ramp: 0 → 100 % over ``engage_ramp`` after engaging and after any fault (after a
   fault the output first goes all the way to zero, then the ramp starts);
6. impulse limit: the output moves at most ``max_step`` per tick (a jolt-free stylus).

The output is always finite, ``|F| ≤ max_force`` and ``|F(n) − F(n−1)| ≤ max_step``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from common.config import param, validate
from common.fastmath import finite, finite3
from master.device import ZERO3, Vec2, Vec3
from master.mapping import world_to_device


@dataclass(frozen=True, slots=True)
class ForceRenderParams:
    """Parameters of the force renderer.

    The default scale 0.1 maps the slave's default repulsion (slave/potential.py, 1-kg virtual
    point: ≈ 4.7 N at K = 0.3 m, ≈ 12 N at K = 0.2 m) to ≈ 0.5–1.2 N at the stylus, and
    saturates at the Omni's 3.3 N for world forces ≥ 33 N (K ≲ 0.12 m).
    """

    scale: float = param(0.1, 0.0, 10.0, doc="device force per world force [N/N]")
    max_force: float = param(3.3, 0.0, 20.0, lo_open=True, doc="largest output magnitude [N]")
    stale_after: float = param(0.1, 0.0, 10.0, doc="feedback age at which fading starts [s]")
    stale_ramp: float = param(0.1, 0.0, 10.0, doc="fade from full to zero once stale [s]")
    max_step: float = param(
        0.05, 0.0, 20.0, lo_open=True, doc="largest output change per tick [N] (1 ms tick)"
    )
    engage_ramp: float = param(1.0, 0.0, 10.0, doc="ramp 0 → 100 % after engage/fault [s]")

    def __post_init__(self) -> None:
        validate(self, "force_render.")


@dataclass(frozen=True, slots=True)
class RenderStats:
    """Counters of the force renderer (monotone, for logs and the UI)."""

    faults: int
    """All faults: non-finite feedback or time, feedback from the future, ``fault()`` calls."""
    nonfinite: int
    """Feedback messages or times that were NaN/∞."""
    clamped: int
    """Feedback whose scaled magnitude exceeded ``max_force``."""
    stale: int
    """Times the feedback went stale (older than ``stale_after``)."""
    step_limited: int
    """Ticks on which the impulse limit cut the change."""


def _norm3(v: Vec3) -> float:
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


def _scaled(v: Vec3, s: float) -> Vec3:
    return (v[0] * s, v[1] * s, v[2] * s)


class ForceRenderer:
    """Stateful force-rendering stage of the master loop (no clock reads: times are passed)."""

    def __init__(self, params: ForceRenderParams | None = None) -> None:
        self.params = params if params is not None else ForceRenderParams()
        self._force: Vec3 = ZERO3  # scaled, clamped, device frame
        self._received_at: float | None = None
        self._ramp_start: float | None = None
        self._restart = False  # restart the engage ramp at the next tick
        self._draining = False  # after a fault: hold the level at 0 until the output is 0
        self._was_stale = False
        self._out: Vec3 = ZERO3
        self._faults = 0
        self._nonfinite = 0
        self._clamped = 0
        self._stale = 0
        self._step_limited = 0

    @property
    def last_output(self) -> Vec3:
        """The force returned by the latest ``output`` call [N, device frame]."""
        return self._out

    @property
    def stats(self) -> RenderStats:
        return RenderStats(
            self._faults, self._nonfinite, self._clamped, self._stale, self._step_limited
        )

    def fault(self) -> None:
        """Count a fault and restart the engage ramp from zero at the next tick."""
        self._faults += 1
        self._restart = True

    def update_feedback(self, force_world: Vec2, received_at: float) -> None:
        """Take the slave's resultant force [N, world frame] received at ``received_at`` [s].

        ``received_at`` is on the same (monotonic) clock as ``output``'s ``now``.
        """
        if not finite(received_at):
            self._nonfinite += 1
            self.fault()
            self._force = ZERO3
            self._received_at = None
            return
        self._received_at = float(received_at)
        fx, fy = force_world
        s = self.params.scale
        device = world_to_device((fx * s, fy * s)) if s > 0.0 else ZERO3
        if not finite3(device):
            self._nonfinite += 1
            self.fault()
            self._force = ZERO3
            return
        n = _norm3(device)
        if n > self.params.max_force:
            self._clamped += 1
            device = _scaled(device, self.params.max_force / n)
        self._force = device

    def _freshness(self, now: float) -> float:
        """1 while fresh, fading to 0 over ``stale_ramp`` once older than ``stale_after``."""
        p = self.params
        if self._received_at is None:
            return 0.0
        if self._received_at > now:
            # A receive time from the future would keep a force "fresh" forever.
            self._faults += 1
            self._received_at = now
        age = now - self._received_at
        if age <= p.stale_after:
            return 1.0
        if p.stale_ramp <= 0.0:
            return 0.0
        return max(0.0, 1.0 - (age - p.stale_after) / p.stale_ramp)

    def _engage(self, now: float, engaged: bool) -> float:
        p = self.params
        if self._restart:
            self._restart = False
            self._ramp_start = now
            self._draining = True
        if self._draining:
            if self._out != ZERO3:
                self._ramp_start = now
                return 0.0
            self._draining = False
        if not engaged:
            self._ramp_start = None
            return 0.0
        if self._ramp_start is None:
            self._ramp_start = now
        if p.engage_ramp <= 0.0:
            return 1.0
        return min(1.0, max(0.0, (now - self._ramp_start) / p.engage_ramp))

    def output(
        self, now: float, engaged: bool, adjust: Callable[[Vec3], Vec3] | None = None
    ) -> Vec3:
        """The device force [N, device frame] for the tick at ``now`` [s].

        ``engaged`` is the deadman state; call once per servo tick (the impulse limit is per
        call). ``adjust`` (e.g. the device's passivity damper) may change the target force
        before the impulse limit and the clamp, which still bound what it returns.
        """
        p = self.params
        if finite(now):
            fresh = self._freshness(now)
            stale = fresh < 1.0 and self._received_at is not None
            if stale and not self._was_stale:
                self._stale += 1
            if fresh <= 0.0:
                self._restart = True  # nothing (fresh) to render: ramp in when feedback comes
            self._was_stale = stale
            level = fresh * self._engage(now, engaged)
            target = _scaled(self._force, level)
            if adjust is not None:
                target = adjust(target)
        else:
            self._nonfinite += 1
            self.fault()
            target = ZERO3
        delta = (target[0] - self._out[0], target[1] - self._out[1], target[2] - self._out[2])
        n = _norm3(delta)
        if n > p.max_step:
            self._step_limited += 1
            delta = _scaled(delta, p.max_step / n)
        out = (self._out[0] + delta[0], self._out[1] + delta[1], self._out[2] + delta[2])
        if _norm3(out) > p.max_force:  # rounding only: out lies between two bounded forces
            out = _scaled(out, p.max_force / _norm3(out))
        self._out = out
        return out
