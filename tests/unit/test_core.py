"""The master's per-tick logic: the engage rule and the force path."""

from __future__ import annotations

import itertools
import math

from common.messages import State
from master.core import MasterCore, MasterParams
from master.device import DeviceSample, Vec3
from master.messages_out import slave_refuses


class FakeDevice:
    name = "fake"
    max_force = 3.3

    def __init__(self) -> None:
        self.rendered: list[Vec3] = []

    def read(self) -> DeviceSample:
        raise NotImplementedError

    def render(self, force: Vec3) -> None:
        self.rendered.append(force)

    def close(self) -> None:
        pass


def sample(t: float, deadman: bool, y: float = 0.04) -> DeviceSample:
    return DeviceSample(t=t, position=(0.0, y, 0.0), velocity=(0.0, 0.0, 0.0), deadman=deadman)


def test_a_button_held_at_start_does_not_engage() -> None:
    core = MasterCore(FakeDevice(), MasterParams())
    for i in range(100):
        tick = core.tick(i * 1e-3, sample(i * 1e-3, True), link_up=True)
        assert not tick.engaged and not tick.command.enable
        assert tick.command.vel == (0.0, 0.0)
    core.tick(0.2, sample(0.2, False), True)
    tick = core.tick(0.201, sample(0.201, True), True)
    assert tick.engaged and tick.command.enable and tick.command.vel[1] > 0.5


def test_link_loss_disengages_and_needs_a_new_press() -> None:
    core = MasterCore(FakeDevice(), MasterParams())
    core.tick(0.0, sample(0.0, False), True)
    assert core.tick(0.001, sample(0.001, True), True).engaged
    assert not core.tick(0.002, sample(0.002, True), False).engaged  # link down
    assert not core.tick(0.003, sample(0.003, True), True).engaged  # back up, still held
    core.tick(0.004, sample(0.004, False), True)
    assert core.tick(0.005, sample(0.005, True), True).engaged


def test_a_slave_stop_disengages_and_needs_a_new_press() -> None:
    core = MasterCore(FakeDevice(), MasterParams())
    core.tick(0.0, sample(0.0, False), True)
    assert core.tick(0.001, sample(0.001, True), True).engaged
    core.disengage()  # the node saw the slave stop the robot (e.g. cmd_timeout)
    tick = core.tick(0.002, sample(0.002, True), True)
    assert not tick.engaged and not tick.command.enable and tick.command.vel == (0.0, 0.0)
    core.tick(0.003, sample(0.003, False), True)
    assert core.tick(0.004, sample(0.004, True), True).engaged


def state(mode: str, reason: str = "", controller: str = "me") -> State:
    return State(
        seq=1, stamp=1.0, pose=(0.0, 0.0, 0.0), wheel_speeds=(0.0, 0.0), speed=(0.0, 0.0),
        ref_point=(0.0, 0.0), target=(0.0, 0.0), L=0.3, mode=mode, stop_reason=reason,
        contacts=0, min_clearance=1.0, virtual_obstacle=(0.0, 0.0), locked=False,
        force=(0.0, 0.0), controller=controller, rejects={}, overruns=0, loop_hz=1000.0,
        energy_observed=0.0, damping=0.0, dissipated=0.0,
    )  # fmt: skip


def test_the_slave_refuses_when_it_stopped_or_another_master_holds_control() -> None:
    assert not slave_refuses(state("driving"), "me")
    assert not slave_refuses(state("driving", controller=""), "me")
    for reason in ("cmd_timeout", "needs_enable_edge", "scan_stale", "control_passed"):
        assert slave_refuses(state("stopped", reason), "me")
        assert slave_refuses(state("stopping", reason), "me")
    assert slave_refuses(state("driving", controller="other"), "me")


def test_force_reaches_the_device_bounded_and_fades_when_stale() -> None:
    dev = FakeDevice()
    params = MasterParams()
    core = MasterCore(dev, params)
    core.tick(0.0, sample(0.0, False), True)
    t = 0.0
    for i in range(3000):  # 3 s engaged with a steady 100 N world force (clamped)
        t = 0.001 * (i + 1)
        core.feedback((0.0, -100.0), t)
        core.tick(t, sample(t, True), True)
    f = dev.rendered[-1]
    assert abs(f[1]) == params.render.max_force and f[1] < 0  # pushes the stylus back
    for _ in range(500):  # feedback stops
        t += 0.001
        core.tick(t, sample(t, True), True)
    assert dev.rendered[-1] == (0.0, 0.0, 0.0)


def run_pushed_back(device_control: bool) -> tuple[MasterCore, list[Vec3]]:
    """3 s engaged against a steady world force while the stylus yields along the rendered
    force at 5 cm/s: the device hands energy to the operator (one-port E falls)."""
    from common.passivity import PassivityParams

    params = MasterParams(passivity=PassivityParams(device_control=device_control))
    dev = FakeDevice()
    core = MasterCore(dev, params)
    core.tick(0.0, sample(0.0, False), True)
    vel: Vec3 = (0.0, 0.0, 0.0)
    for i in range(3000):
        t = 0.001 * (i + 1)
        core.feedback((0.0, -20.0), t)
        s = DeviceSample(t=t, position=(0.0, 0.0, 0.0), velocity=vel, deadman=True)
        f = core.tick(t, s, True).device_force
        n = math.sqrt(sum(c * c for c in f))
        vel = tuple(0.05 * c / n for c in f) if n > 0.0 else (0.0, 0.0, 0.0)  # type: ignore[assignment]
    return core, dev.rendered


def test_device_damper_keeps_the_one_port_passive_within_the_device_limits() -> None:
    free, _ = run_pushed_back(device_control=False)
    assert free.device_port.observed < -0.01  # observed only: the operator gains energy
    assert free.device_port.dissipated == 0.0
    core, rendered = run_pushed_back(device_control=True)
    assert core.device_port.observed >= -1e-9
    assert core.device_port.dissipated > 0.0
    limits = core.params.render
    norms = [math.sqrt(sum(c * c for c in f)) for f in rendered]
    assert max(norms) <= limits.max_force + 1e-9
    steps = [math.dist(a, b) for a, b in itertools.pairwise(rendered)]
    assert max(steps) <= limits.max_step + 1e-9
    assert core.renderer.last_output == rendered[-1]  # what the status reports is what was rendered
