"""The slave's end of the delayed channel: observer, controller, feed-forward, tank (pure).

One tick of it, in the order the slave's loop runs it (docs/passivity.md):

1. :func:`step` before the target step. The received master counter is taken, the budget
   capped; the three-port observer books the power out through the channel port
   (−F_s·v_s, F_s the force this tick's feedback sends, v_s the ŷ̇ received) and through the
   L port (−F_o·L̇e_φ: ŷ moves with L̇ e_φ, against the obstacle field) together; when it
   would go below zero the controller changes the flow, v_s ← v_s + δ (δ = β F_s for TDPA,
   :mod:`common.passivity_control` for the variants). The change δ gets its own feed-forward
   δ̇ (the backward difference, at most ``feedforward_limit``), so that the ŷ̈ the loop uses
   stays the derivative of the ŷ̇ it uses.
2. :func:`settle` after the energy ledger booked the tick: the tank takes the tick's internal
   supplies and dissipation (:mod:`slave.tank`); a deficit it cannot pay is booked as outflow
   of the channel, so the controller has to remove it on the next ticks.

The input counter the slave sends is ``energy_in`` (:attr:`SlaveChannel.energy_in`): its own
channel counter plus what the tank reflected to the master. World frame; SI units.
"""

from __future__ import annotations

import dataclasses
from math import hypot

from common import passivity_control as pcl
from common.passivity import TWO_PORT, PassivityParams, Port, book, receive
from slave import tank as tk

Vec2 = tuple[float, float]


@dataclasses.dataclass(frozen=True, slots=True)
class SlaveChannel:
    """State of the slave's channel end."""

    port: Port = TWO_PORT
    memory: pcl.Memory = pcl.NO_MEMORY
    delta: Vec2 = (0.0, 0.0)
    """the controller's change of ŷ̇ on the last tick [m/s]"""
    tank: tk.Tank = tk.EMPTY

    @property
    def energy_in(self) -> float:
        """The input counter to send: E_in,S plus the energy reflected to the master [J]."""
        return self.port.energy_in + self.tank.reflected


def initial(params: PassivityParams) -> SlaveChannel:
    """A fresh end whose tank holds ``tank_keep``."""
    return SlaveChannel(tank=tk.Tank(level=params.tank_keep))


@dataclasses.dataclass(frozen=True, slots=True)
class ChannelStep:
    """What :func:`step` gives the loop."""

    end: SlaveChannel
    flow: Vec2
    """ŷ̇ after the controller, v_s + δ [m/s]"""
    feedforward: Vec2
    """δ̇, to add to ŷ̈ [m/s²]"""
    coef: float
    """the controller's damping this tick (β for TDPA) [m/(N·s)]"""


def step(
    end: SlaveChannel,
    remote_in: float,
    force: Vec2,
    f_o: Vec2,
    heading: Vec2,
    l_dot: float,
    v_s: Vec2,
    enabled: bool,
    dt: float,
    params: PassivityParams,
) -> ChannelStep:
    """One tick of the end: master counter ``remote_in`` [J] received, force sent F_s
    ``force`` [N] of which ``f_o`` [N] is the obstacle field's, e_φ ``heading``, L̇ ``l_dot``
    [m/s], ŷ̇ received ``v_s`` [m/s] (zero while disabled)."""
    port = pcl.cap(receive(end.port, remote_in), params.budget_max)
    l_out = -(f_o[0] * heading[0] + f_o[1] * heading[1]) * l_dot if enabled else 0.0
    out, memory = pcl.admittance_control(port, force, v_s, dt, params, end.memory, l_out)
    flow = (out.flow[0], out.flow[1])
    delta = (flow[0] - v_s[0], flow[1] - v_s[1]) if enabled else (0.0, 0.0)
    ddx, ddy = (delta[0] - end.delta[0]) / dt, (delta[1] - end.delta[1]) / dt
    n = hypot(ddx, ddy)
    if n > params.feedforward_limit:  # a step of the flow: the ledger books the rest
        ddx, ddy = ddx * params.feedforward_limit / n, ddy * params.feedforward_limit / n
    nxt = SlaveChannel(out.port, memory, delta, end.tank)
    return ChannelStep(nxt, flow, (ddx, ddy), out.coef)


def settle(
    end: SlaveChannel, dissipated: float, injected: float, dt: float, params: PassivityParams
) -> SlaveChannel:
    """The end after the ledger booked the tick: ``dissipated`` [J] by the damper and the
    braking field, ``injected`` [J] by the internal supplies (slave/energy.py)."""
    tank = tk.step(end.tank, dissipated, injected, params)
    port = end.port
    if tank.charged > end.tank.charged:  # observed even with the controllers off
        port = book(port, (tank.charged - end.tank.charged) / dt, dt)
    return SlaveChannel(port, end.memory, end.delta, tank)
