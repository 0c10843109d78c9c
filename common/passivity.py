"""Time-domain passivity: observers and controllers of energy ports (pure maths, no I/O).

After Hannaford & Ryu (2002) and Ryu, Kwon & Hannaford (2004); design §9, docs/passivity.md.

A *port* exchanges power P = effort · flow. Each :class:`Port` splits the power through it
into two monotone counters, ``energy_in`` (into the element the port belongs to) and
``energy_out`` (out of it), both ≥ 0 and nondecreasing, in J. The *observed energy* is

* one-port (the haptic device): ``W = E_in − E_out``, the energy the operator has put in;
* two-port side (one end of the delayed channel): ``W = E_in,remote − E_out``, where
  ``E_in,remote`` is the other end's input counter *as last received*. The channel is
  passive if at each end what came out never exceeds what went in at the other end
  (Ryu, Kwon & Hannaford 2004); a delayed, jittered or lost packet only leaves an older,
  smaller remote counter, which makes ``W`` smaller: safe.

When a step would make ``W`` negative, the controller adds exactly the damping that
dissipates the deficit, ``coef = −W / (ΔT·n²)`` (n the flow for an impedance port, the effort
for an admittance port), so that ``W`` returns to 0. Guards: nothing is done when n² is
(nearly) zero — the deficit is carried to the next step instead of dividing by ~0 — and
the caller can cap ``coef`` (e.g. so a device force stays within its limit); an uncovered
deficit is carried as well.

Sign conventions of this project (world frame; docs/passivity.md):

* device one-port: power into the device from the operator ``P_in = −f_dev · ḋ``
  (f_dev the force rendered on the stylus, ḋ the stylus velocity); controller
  ``f_dev ← f_dev − α ḋ``;
* master end of the channel: power into the channel ``−F_m · v_m`` (F_m the force the
  channel delivers to the master, v_m = ŷ̇ sent); controller ``F_m ← F_m − α v_m``;
* slave end: power out of the channel into the slave ``−F_s · v_s`` (F_s the force sent,
  v_s = ŷ̇ received); controller ``v_s ← v_s + β F_s``.
"""

from __future__ import annotations

import dataclasses
import math

from common.config import param, validate
from common.fastmath import finite


@dataclasses.dataclass(frozen=True, slots=True)
class PassivityParams:
    """Switches and guards of the passivity layer (``[passivity]`` of master and slave)."""

    enabled: bool = True
    """Run the passivity controllers (the observers always run, for the logs and plots)."""
    device_control: bool = False
    """Master only: also damp the device one-port (always observed). Off by default: with
    rate control the operator does no work against a force that appears while the stylus
    is held still, so the damper removes the force feedback (docs/passivity.md)."""
    min_norm: float = param(
        1e-6, 0.0, 1.0, doc="|flow| (m/s) or |effort| (N) below which no damping is added"
    )
    controller: str = "tdpa"
    """How a channel end removes a deficit: ``tdpa``, ``ref_energy``, ``smooth`` or
    ``gradient`` (common/passivity_control.py, docs/passivity.md)."""
    tau: float = param(
        0.1, 1e-3, 100.0, doc="ref_energy: W decays at most this fast; smooth: damper release [s]"
    )
    gradient: float = param(
        20.0, 1e-3, 1e6, doc="gradient: largest release rate of the correction [N/s or m/s^2]"
    )
    reflect: bool = True
    """Slave only: pass the energy its tank holds beyond ``tank_keep`` back to the master
    (energy reflection, slave/tank.py): the master's controller then acts less. On by
    default: bench/bench_chatter.py (docs/passivity.md) found it the one variant that stops
    the device force chattering."""
    tank_keep: float = param(
        1.0, 0.0, 1e3, doc="slave: energy its tank starts with and keeps for itself [J]"
    )
    tank_max: float = param(2.0, 0.0, 1e3, doc="slave: largest energy its tank holds [J]")
    feedforward_limit: float = param(
        3.0, 0.0, 1e6, doc="slave: largest ŷ̈ added as the derivative of its controller's ŷ̇ [m/s^2]"
    )
    budget_max: float = param(
        1.0, 0.0, 1e9, lo_open=True, doc="largest observed energy a channel end keeps [J]"
    )

    def __post_init__(self) -> None:
        validate(self, "passivity.")
        from common.errors import ConfigError

        if self.controller not in ("tdpa", "ref_energy", "smooth", "gradient"):
            raise ConfigError(
                f"passivity.controller = {self.controller!r} must be one of tdpa, ref_energy, "
                "smooth, gradient"
            )
        if self.tank_keep > self.tank_max:
            raise ConfigError(
                f"passivity.tank_keep = {self.tank_keep!r} must not exceed passivity.tank_max "
                f"= {self.tank_max!r}"
            )


@dataclasses.dataclass(frozen=True, slots=True)
class Port:
    """Energy counters of one port [J]; see the module docstring."""

    energy_in: float = 0.0
    """Energy that went in through this port (monotone, ≥ 0) [J]."""
    energy_out: float = 0.0
    """Energy that came out through this port (monotone, ≥ 0) [J]."""
    dissipated: float = 0.0
    """Energy the controller has dissipated at this port (monotone, ≥ 0) [J]."""
    remote: float | None = None
    """Two-port: the other end's ``energy_in`` as last received; None for a one-port."""
    remote_base: float = 0.0
    """Two-port: remote counter at the last re-baseline (a peer restart) [J]."""
    out_base: float = 0.0
    """Two-port: own ``energy_out`` at the last re-baseline [J]."""

    @property
    def observed(self) -> float:
        """Observed energy W [J]: ≥ 0 while the port (or the channel end) is passive."""
        if self.remote is None:
            return self.energy_in - self.energy_out
        return (self.remote - self.remote_base) - (self.energy_out - self.out_base)


ONE_PORT = Port()
"""A fresh one-port (observer W = E_in − E_out)."""
TWO_PORT = Port(remote=0.0)
"""A fresh two-port end (observer W = E_in,remote − E_out); nothing received yet."""


def receive(port: Port, remote_in: float) -> Port:
    """``port`` after the other end's input counter ``remote_in`` [J] arrived.

    The value is used as received. A counter lower than the last one means the peer
    restarted (a new session counts from 0): the observer is re-baselined there, keeping a
    deficit but dropping any surplus, so the restart grants no energy.
    """
    if port.remote is None or not finite(remote_in):
        return port
    if remote_in >= port.remote:
        return Port(
            port.energy_in,
            port.energy_out,
            port.dissipated,
            remote_in,
            port.remote_base,
            port.out_base,
        )
    w = port.observed
    return Port(
        port.energy_in,
        port.energy_out,
        port.dissipated,
        remote_in,
        remote_in,
        port.energy_out + min(w, 0.0),
    )


def book(port: Port, power_out: float, dt: float, dissipated: float = 0.0) -> Port:
    """``port`` after ``dt`` [s] of ``power_out`` [W] flowing *out* (negative: in).

    ``dissipated`` [J] is what the controller removed during the step (added to the total).
    """
    e = power_out * dt
    if not (finite(e) and finite(dissipated)):
        return port  # a non-finite signal is not energy: the counters stay finite
    # Port(...) and not port._replace(...): _replace is interpreted Python even when this
    # module is compiled (docs/scenarios.md).
    if e >= 0.0:
        return Port(
            port.energy_in,
            port.energy_out + e,
            port.dissipated + dissipated,
            port.remote,
            port.remote_base,
            port.out_base,
        )
    return Port(
        port.energy_in - e,
        port.energy_out,
        port.dissipated + dissipated,
        port.remote,
        port.remote_base,
        port.out_base,
    )


def damping(port: Port, power_out: float, norm2: float, dt: float, min_norm: float) -> float:
    """The damping coefficient that keeps ``port`` passive through the next step.

    ``power_out`` [W] is the power that would flow out this step without control and
    ``norm2`` the squared norm of the signal the damper multiplies (flow² for
    ``effort ← effort − coef·flow``, effort² for ``flow ← flow + coef·effort``); the damper
    lowers the outflow by ``coef·norm2``. Returns ``coef = −W/(dt·norm2) ≥ 0`` with
    ``W = observed − dt·power_out``, or 0 when W ≥ 0 or ``norm2 ≤ min_norm²`` (guard).

    A one-port repays a carried deficit with extra damping (what it absorbs counts in
    ``energy_in``); a two-port end only stops its outflow (``coef·norm2 ≤ power_out``):
    what it absorbs goes into the channel and is the *other* end's to use.
    """
    w = port.observed - dt * power_out
    if not (-math.inf < w < 0.0 and min_norm * min_norm < norm2 < math.inf and dt > 0.0):
        return 0.0  # passive (or NaN), or too small a signal to damp: carry the deficit
    need = -w / dt
    if port.remote is not None:
        need = min(need, max(power_out, 0.0))
    return need / norm2


def dot(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    """Dot product of two equal-length vectors (ValueError if their lengths differ)."""
    # An index loop, not zip(..., strict=True): compiled, a call with a keyword argument goes
    # through the generic call path. Tuples, not any Sequence: compiled, an item of a tuple
    # is read in C, an item of a Sequence through the generic protocol (docs/scenarios.md).
    n = len(a)
    if len(b) != n:
        raise ValueError(f"dot of vectors of lengths {n} and {len(b)}")
    total = 0.0
    for i in range(n):
        total += a[i] * b[i]
    return total


def max_gain(force: tuple[float, ...], along: tuple[float, ...], limit: float) -> float:
    """Largest g ≥ 0 with |force − g·along| ≤ ``limit`` (inf if ``along`` is zero).

    Caps a damper so the damped force stays within a device's force limit. A ``force``
    already beyond the limit (e.g. by rounding, at the clamp) may be damped as long as its
    magnitude does not grow.
    """
    a2 = dot(along, along)
    if a2 <= 0.0:
        return math.inf
    fa = dot(force, along)
    c = min(0.0, dot(force, force) - limit * limit)
    return max(0.0, (fa + math.sqrt(fa * fa - a2 * c)) / a2)


@dataclasses.dataclass(frozen=True, slots=True)
class Impedance:
    """Result of :func:`impedance_step` (effort out, flow in)."""

    effort: tuple[float, ...]
    """The controlled effort (force) [N]."""
    coef: float
    """Damping α added [N·s/m] (0: none)."""
    port: Port


def impedance_step(
    port: Port,
    effort: tuple[float, ...],
    flow: tuple[float, ...],
    dt: float,
    params: PassivityParams,
    limit: float = math.inf,
) -> Impedance:
    """One step of a port whose element outputs ``effort`` [N] and takes ``flow`` [m/s].

    Power out is ``effort · flow`` (the force pushes along the motion); the controller is
    ``effort ← effort − α·flow`` (α capped so |effort| ≤ ``limit``); the step is booked.
    """
    p_out = dot(effort, flow)
    n2 = dot(flow, flow)
    alpha = damping(port, p_out, n2, dt, params.min_norm) if params.enabled else 0.0
    if alpha > 0.0 and finite(limit):
        alpha = min(alpha, max_gain(effort, flow, limit))
    if alpha <= 0.0:
        return Impedance(effort, 0.0, book(port, p_out, dt))
    out = tuple([effort[i] - alpha * flow[i] for i in range(len(effort))])
    return Impedance(out, alpha, book(port, p_out - alpha * n2, dt, dt * alpha * n2))


@dataclasses.dataclass(frozen=True, slots=True)
class Admittance:
    """Result of :func:`admittance_step` (flow out, effort in)."""

    flow: tuple[float, ...]
    """The controlled flow (velocity) [m/s]."""
    coef: float
    """Damping β added [m/(N·s)] (0: none)."""
    port: Port


def admittance_step(
    port: Port,
    effort: tuple[float, ...],
    flow: tuple[float, ...],
    dt: float,
    params: PassivityParams,
) -> Admittance:
    """One step of a port whose element outputs ``flow`` [m/s] against ``effort`` [N].

    The effort opposes the flow when energy flows out (e.g. ŷ̇ pushed into a repulsive
    force): power out is ``−effort · flow``; the controller is ``flow ← flow + β·effort``.
    """
    p_out = -dot(effort, flow)
    n2 = dot(effort, effort)
    beta = damping(port, p_out, n2, dt, params.min_norm) if params.enabled else 0.0
    if beta <= 0.0:
        return Admittance(flow, 0.0, book(port, p_out, dt))
    out = tuple([flow[i] + beta * effort[i] for i in range(len(flow))])
    return Admittance(out, beta, book(port, p_out - beta * n2, dt, dt * beta * n2))
