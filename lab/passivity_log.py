"""The passivity signals of a run: recorded columns and every-tick extremes (docs/passivity.md).

Shared by the lockstep runner (both ends in one process) and anything that reads runs: the
CSV / MCAP ``extra`` names of :data:`PASSIVITY_COLUMNS`, and :class:`PassivityLog`, which
keeps the lowest observed energy per port over *every* tick (the recording holds only the
state ticks) and the largest device force; :func:`response` measures how a force answered a
push and hold (peak, bounces, residual swing) for the delay experiment.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from math import hypot
from typing import Final, NamedTuple

from common.messages import Feedback
from master.core import MasterTick

PASSIVITY_COLUMNS: Final = (
    "E_master", "E_slave", "E_device",
    "damping_master", "damping_slave", "damping_device",
    "dissipated_master", "dissipated_slave", "dissipated_device",
    "energy_in_master", "energy_in_slave",
)  # fmt: skip
"""``E_*``: observed energies W_M, W_S and the device one-port's E [J]; ``damping_*``: the
controllers' α [N·s/m] (master, device) and β [m/(N·s)] (slave) of that tick;
``dissipated_*``: energy each controller has dissipated [J]; ``energy_in_*``: the channel
input-energy counters E_in,M and E_in,S [J]."""


class PassivityLog:
    """Every-tick extremes of the observers (feed each master tick and each feedback)."""

    def __init__(self) -> None:
        # Floats in attributes, not a dict by port name: this runs every tick, and compiled,
        # an attribute is a C field where a dict item is a hashed look-up.
        self.low_master = self.low_slave = self.low_device = math.inf
        self.max_device_force = 0.0

    def master(self, tick: MasterTick) -> None:
        """Take one master tick."""
        p = tick.passivity
        if p is not None:
            if p.channel < self.low_master:
                self.low_master = p.channel
            if p.device < self.low_device:
                self.low_device = p.device
        f = tick.device_force
        n = hypot(f[0], f[1], f[2])
        if n > self.max_device_force:
            self.max_device_force = n

    def slave(self, fb: Feedback) -> None:
        """Take one feedback the slave sent."""
        if fb.energy_observed < self.low_slave:
            self.low_slave = fb.energy_observed

    @staticmethod
    def columns(tick: MasterTick | None, fb: Feedback) -> dict[str, float]:
        """The :data:`PASSIVITY_COLUMNS` values of a state tick."""
        p = tick.passivity if tick is not None else None
        nan = math.nan
        return {
            "E_master": p.channel if p else nan,
            "E_slave": fb.energy_observed,
            "E_device": p.device if p else nan,
            "damping_master": p.channel_damping if p else nan,
            "damping_slave": fb.damping,
            "damping_device": p.device_damping if p else nan,
            "dissipated_master": p.channel_dissipated if p else nan,
            "dissipated_slave": fb.dissipated,
            "dissipated_device": p.device_dissipated if p else nan,
            "energy_in_master": tick.energy_in if tick is not None else nan,
            "energy_in_slave": fb.energy_in,
        }

    def summary(self) -> dict[str, float]:
        """``min_E_<port>_J`` (0 if a port never ticked) and ``max_device_force_N``."""
        low = {"master": self.low_master, "slave": self.low_slave, "device": self.low_device}
        out = {f"min_E_{k}_J": (v if math.isfinite(v) else 0.0) for k, v in low.items()}
        out["max_device_force_N"] = self.max_device_force
        return out


class Response(NamedTuple):
    """How the force answered a push and hold (world |F| sampled over time)."""

    peak: float
    """Largest |F| of the hold [N]."""
    bounces: int
    """Force peaks with a prominence of at least ``prominence`` [N] during the hold."""
    late_swing: float
    """max − min of |F| over the last ``late`` seconds of the hold [N]."""
    late_peak: float
    """Largest |F| over the last ``late`` seconds of the hold [N]."""


def response(
    t: Sequence[float],
    force: Sequence[float],
    hold_end: float,
    *,
    onset: float = 0.5,
    late: float = 2.0,
    prominence: float = 1.0,
) -> Response:
    """The :class:`Response` of ``force`` [N] over times ``t`` [s]: the hold runs from the
    first |F| ≥ ``onset`` [N] to ``hold_end`` [s]."""
    start = next((ti for ti, f in zip(t, force, strict=True) if f >= onset), None)
    if start is None:
        return Response(0.0, 0, 0.0, 0.0)
    hold = [f for ti, f in zip(t, force, strict=True) if start <= ti <= hold_end]
    tail = [f for ti, f in zip(t, force, strict=True) if hold_end - late <= ti <= hold_end]
    tail = tail or hold[-1:]
    # imported here: scipy.signal took 2.6 s of the 3.2 s `import lab.lockstep` took
    # (python -X importtime), i.e. of every `teleop run`'s start, for this one offline call
    from scipy.signal import find_peaks

    bounces = len(find_peaks(hold, prominence=prominence)[0])
    return Response(max(hold), bounces, max(tail) - min(tail), max(tail))
