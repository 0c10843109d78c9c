"""The phase lock against a simulated pair of loops (the sawtooth RTT = c + wait)."""

from __future__ import annotations

import random

import pytest

from common.errors import ConfigError
from master.phase_lock import PhaseLock, PhaseLockParams

T = 0.001
C = 0.0006
"""Transits and the slave's work [s]."""


class Pair:
    """A master sending at phase ``phase`` and a slave ticking at 0 (mod T), plus noise."""

    def __init__(self, phase: float, jitter: float = 0.0, seed: int = 0) -> None:
        self.phase = phase
        self.jitter = jitter
        self.rng = random.Random(seed)
        self.seq = 0

    def wait(self) -> float:
        """How long the command waits for the slave's tick [s]."""
        arrival = (self.phase + 0.5 * C + self.rng.uniform(-self.jitter, self.jitter)) % T
        return (-arrival) % T

    def run(self, lock: PhaseLock, commands: int) -> list[float]:
        waits = []
        for _ in range(commands):
            self.seq += 1
            w = self.wait()
            waits.append(w)
            self.phase += lock.observe(self.seq, C + w)
        return waits


@pytest.mark.parametrize("phase", [0.0, 0.0001, 0.00035, 0.0005, 0.0008, 0.00099])
def test_locks_with_commands_arriving_just_before_the_slave_tick(phase: float) -> None:
    lock = PhaseLock(T)
    pair = Pair(phase)
    pair.run(lock, 100 * 15)  # at most T / step + 1 windows to find the tick
    assert lock.locked
    waits = pair.run(lock, 1000)
    p = lock.params
    assert all(p.margin - 1e-9 <= w <= p.margin + p.step + 1e-9 for w in waits)
    assert lock.median == pytest.approx(C + max(waits), abs=p.step)


def test_jitter_keeps_most_commands_on_their_tick() -> None:
    lock = PhaseLock(T)
    pair = Pair(0.0003, jitter=0.00005, seed=3)
    pair.run(lock, 100 * 15)
    assert lock.locked
    waits = sorted(pair.run(lock, 2000))
    assert waits[len(waits) // 2] < 0.0004  # the unlocked median is 0.5 ms
    assert waits[int(0.99 * len(waits))] < 0.0005


def test_a_slip_of_the_loops_starts_a_new_search_and_locks_again() -> None:
    lock = PhaseLock(T)
    pair = Pair(0.0002)
    pair.run(lock, 100 * 15)
    assert lock.locked and lock.searches == 1
    pair.phase -= 0.0006  # e.g. the slave restarted: its ticks are elsewhere now
    pair.run(lock, 100 * 16)
    assert lock.locked and lock.searches == 2
    waits = pair.run(lock, 1000)
    assert max(waits) <= lock.params.margin + lock.params.step + 1e-9


def test_repeated_echoes_of_one_command_and_bad_values_are_ignored() -> None:
    lock = PhaseLock(T, PhaseLockParams(window=20))
    for _ in range(100):
        assert lock.observe(1, C) == 0.0  # the same command echoed by idle slave ticks
    assert lock.observe(2, float("nan")) == 0.0
    assert lock.median is None
    shifts = [lock.observe(seq, C) for seq in range(3, 22)]  # seq 1 counted once: 1 + 19
    assert shifts[:-1] == [0.0] * 18 and shifts[-1] == lock.params.step


def test_restart_forgets_the_lock() -> None:
    lock = PhaseLock(T)
    pair = Pair(0.0)
    pair.run(lock, 100 * 15)
    assert lock.locked
    lock.restart()
    assert not lock.locked and lock.searches == 2
    assert lock.observe(1, C) == 0.0  # sequence numbers start again (a new master session)


def test_bad_parameters_fail_naming_the_key() -> None:
    with pytest.raises(ConfigError, match=r"phase_lock\.window"):
        PhaseLockParams(window=1)
