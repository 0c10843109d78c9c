"""Slave-side shaping of the look-ahead distance L commanded by the operator (eq. 19).

L arrives at 1 kHz from the master and may jump (a stylus flick, a lost packet). The
controller needs L, L̇ and L̈ that are consistent with each other, so the slave runs L through a
critically damped second-order filter with a rate limit, and feeds its exact derivatives to
the controller (which compensates them, see :mod:`slave.control`). Pure: ``step`` returns a new
state.
"""

from __future__ import annotations

import dataclasses

from common.config import param, validate
from slave.control import Lookahead


@dataclasses.dataclass(frozen=True, slots=True)
class LookaheadParams:
    """Shaping of L."""

    bandwidth: float = param(3.0, 0.1, 200.0, doc="natural frequency of the L filter [rad/s]")
    max_rate: float = param(0.5, 0.01, 10.0, doc="|dL/dt| limit [m/s]")
    min_L: float = param(0.05, 0.001, 5.0, doc="floor of L [m] (safety: Φ must stay invertible)")
    max_L: float = param(2.0, 0.01, 10.0, doc="ceiling of L [m]")

    def __post_init__(self) -> None:
        validate(self, "lookahead.")


def initial(L: float, params: LookaheadParams) -> Lookahead:
    """L at rest."""
    return Lookahead(min(max(L, params.min_L), params.max_L), 0.0, 0.0)


def plan(look: Lookahead, L_cmd: float, params: LookaheadParams, dt: float) -> Lookahead:
    """Choose L̈ for the coming tick of ``dt`` [s] toward ``L_cmd`` [m] (rate-limited).

    Returns the current (L, L̇) with the planned L̈: this is what the controller compensates.
    """
    target = min(max(L_cmd, params.min_L), params.max_L)
    wn = params.bandwidth
    L, Ld = look.L, look.L_dot
    Ldd = wn * wn * (target - L) - 2.0 * wn * Ld
    Ld_next = min(max(Ld + Ldd * dt, -params.max_rate), params.max_rate)
    return Lookahead(L, Ld, (Ld_next - Ld) / dt)


def advance(look: Lookahead, params: LookaheadParams, dt: float) -> Lookahead:
    """Integrate the planned L̈ exactly over ``dt`` [s]; L never drops below ``min_L``."""
    L = look.L + look.L_dot * dt + 0.5 * look.L_ddot * dt * dt
    Ld = look.L_dot + look.L_ddot * dt
    if L < params.min_L:
        return Lookahead(params.min_L, 0.0, 0.0)
    return Lookahead(L, Ld, 0.0)
