"""The phase lock against a simulated pair of loops: command age = C + wait (+T on a miss)."""

from __future__ import annotations

import random

import pytest

from common.errors import ConfigError
from master.phase_lock import PhaseLock, PhaseLockParams

T = 0.001
C = 0.0006
"""Transits and the slave's work [s]."""


class Pair:
    """A master sending at ``phase`` and a slave ticking at 0 (mod T), with arrival jitter."""

    def __init__(self, phase: float, jitter: float = 0.0, seed: int = 0) -> None:
        self.phase = phase
        self.jitter = jitter
        self.rng = random.Random(seed)
        self.misses = 0

    def age(self) -> float:
        """Age of the command in force at the slave tick this command aimed for [s]."""
        nominal = (-(self.phase + 0.5 * C)) % T  # wait without jitter
        late = self.rng.uniform(-self.jitter, self.jitter)
        if late > nominal:  # carried past its tick: that tick used the previous command
            self.misses += 1
            return C + nominal + T
        return C + nominal - late

    def run(self, lock: PhaseLock, feedbacks: int) -> list[float]:
        ages = []
        for _ in range(feedbacks):
            a = self.age()
            ages.append(a)
            shift = lock.observe(a)
            assert abs(shift) <= 0.5 * T  # what RateLoop.shift accepts: the short way round
            self.phase += shift
        return ages


def best_mean_age(jitter: float, seed: int = 1) -> float:
    """Brute force over phases: the lowest mean age this jitter allows [s]."""
    best = 1.0
    for k in range(100):
        pair = Pair(k * T / 100, jitter, seed)
        best = min(best, sum(pair.age() for _ in range(2000)) / 2000)
    return best


def sweep_len(lock: PhaseLock) -> int:
    return lock.params.window * round(T / lock.params.step)


@pytest.mark.parametrize("phase", [0.00003, 0.00013, 0.00038, 0.00053, 0.00083, 0.00097])
def test_without_jitter_it_locks_with_commands_just_before_the_tick(phase: float) -> None:
    lock = PhaseLock(T)
    pair = Pair(phase)
    pair.run(lock, sweep_len(lock))
    assert lock.locked and lock.sweeps == 1
    ages = pair.run(lock, 1000)
    assert max(ages) <= C + lock.params.step + 1e-9  # waits under one step
    assert lock.locked_age == pytest.approx(ages[0])


def test_with_jitter_it_trades_the_wait_against_misses() -> None:
    lock = PhaseLock(T)
    pair = Pair(0.0003, jitter=0.0003, seed=1)
    pair.run(lock, sweep_len(lock))
    assert lock.locked
    ages = pair.run(lock, 4000)
    mean = sum(ages) / len(ages)
    assert mean <= best_mean_age(0.0003) + 0.00005  # within 50 µs of the best phase
    assert mean < C + 0.5 * T - 0.0001  # clearly better than a phase left to chance
    assert pair.misses / 4000 < 0.2


def test_a_slip_of_the_loops_sweeps_again_and_locks_again() -> None:
    lock = PhaseLock(T)
    pair = Pair(0.0002)
    pair.run(lock, sweep_len(lock))
    assert lock.locked
    pair.phase += 0.0003  # e.g. the slave restarted: its ticks are elsewhere now
    pair.run(lock, lock.params.window * 2)
    assert not lock.locked and lock.sweeps == 2
    pair.run(lock, sweep_len(lock))
    assert lock.locked
    assert max(pair.run(lock, 1000)) <= C + lock.params.step + 1e-9


def test_bad_ages_are_ignored() -> None:
    lock = PhaseLock(T, PhaseLockParams(window=20))
    for bad in (float("nan"), float("inf"), -1.0):
        assert lock.observe(bad) == 0.0
    assert lock.mean_age is None
    shifts = [lock.observe(C) for _ in range(20)]
    assert shifts[:-1] == [0.0] * 19 and shifts[-1] == lock.params.step
    assert lock.mean_age == pytest.approx(C)


def test_bad_parameters_fail_naming_the_key() -> None:
    with pytest.raises(ConfigError, match=r"phase_lock\.window"):
        PhaseLockParams(window=1)
