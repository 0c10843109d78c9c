"""The master's per-tick logic, free of Zenoh: device → eq. (19) command, feedback → force.

Used by the master daemon (paced by the wall clock, over Zenoh) and by the lockstep
scenario runner (no network, simulated time), so both run exactly the same operator side.

Engage rule (the master's half of "a fresh enable edge"): commands carry ``enable`` only
after the master itself has seen the deadman *pressed* while the link was up. A stylus
button held down when the master starts, or when the link comes back, does nothing until it
is released and pressed again.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

from common.config import param, validate
from master.device import DeviceSample, HapticDevice, Vec2, Vec3
from master.force_render import ForceRenderer, ForceRenderParams
from master.mapping import MappedCommand, MappingParams, map_sample
from master.operator import HandParams
from master.sim_omni import OmniParams


@dataclasses.dataclass(frozen=True, slots=True)
class MasterParams:
    """Everything ``teleop master --config FILE`` can set (one TOML table per field)."""

    rate: float = param(1000.0, 50.0, 5000.0, doc="haptic/command loop rate [Hz]")
    log_every: float = param(1.0, 0.1, 3600.0, doc="status log line period [s]")
    link_timeout: float = param(0.25, 0.01, 10.0, doc="link down without feedback this long [s]")
    mapping: MappingParams = dataclasses.field(default_factory=MappingParams)
    render: ForceRenderParams = dataclasses.field(default_factory=ForceRenderParams)
    omni: OmniParams = dataclasses.field(default_factory=OmniParams)
    hand: HandParams = dataclasses.field(default_factory=HandParams)

    def __post_init__(self) -> None:
        validate(self, "")


class MasterTick(NamedTuple):
    sample: DeviceSample
    command: MappedCommand
    """what goes on the wire (enable already gated by the engage rule)"""
    engaged: bool
    device_force: Vec3
    """force rendered on the device this tick, device frame [N]"""


class MasterCore:
    """Mutable operator-side state around a :class:`HapticDevice`."""

    def __init__(self, device: HapticDevice, params: MasterParams) -> None:
        self.device = device
        self.params = params
        self.renderer = ForceRenderer(params.render)
        self.engaged = False
        self._deadman_prev = True  # a button held at start is not an edge
        self.last_force_world: Vec2 = (0.0, 0.0)

    def feedback(self, force_world: Vec2, received_at: float) -> None:
        """A feedback force arrived (world frame, N) at master time ``received_at`` [s]."""
        self.last_force_world = force_world
        self.renderer.update_feedback(force_world, received_at)

    def fault(self) -> None:
        """Drop the force to zero now and ramp it in again later (e.g. a loop overrun)."""
        self.renderer.fault()

    def tick(self, now: float, sample: DeviceSample, link_up: bool) -> MasterTick:
        """Map ``sample`` into a command and render the force for time ``now`` [s]."""
        mapped = map_sample(sample, self.params.mapping)
        pressed = sample.deadman
        if not pressed or not link_up:
            self.engaged = False
        elif not self._deadman_prev:
            self.engaged = True
        self._deadman_prev = pressed or not link_up
        if not self.engaged and mapped.enable:
            mapped = MappedCommand(False, mapped.L, (0.0, 0.0), (0.0, 0.0))
        force = self.renderer.output(now, self.engaged)
        self.device.render(force)
        return MasterTick(sample, mapped, self.engaged, force)
