"""The master's per-tick logic: the engage rule and the force path."""

from __future__ import annotations

from master.core import MasterCore, MasterParams
from master.device import DeviceSample, Vec3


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
