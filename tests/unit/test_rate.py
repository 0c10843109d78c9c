"""RateLoop behaviour with an injected fake clock (no real timing is asserted here)."""

from __future__ import annotations

import os
import sys
import threading
from typing import Any

import pytest

from common.errors import ConfigError
from common.rate import BESIDE_PRIORITY, BesideThreads, RateLoop, Realtime, prepare_thread

P = 0.001


class FakeTime:
    """A clock that only moves when slept on, worked in, or (optionally) read."""

    def __init__(self, start: float = 100.0, oversleep: float = 0.0, per_read: float = 0.0):
        self.t = start
        self.oversleep = oversleep
        self.per_read = per_read
        self.sleeps: list[float] = []

    def clock(self) -> float:
        self.t += self.per_read
        return self.t

    def sleep(self, dt: float) -> None:
        assert dt > 0.0
        self.sleeps.append(dt)
        self.t += dt + self.oversleep

    def work(self, dt: float) -> None:
        self.t += dt


def make(ft: FakeTime, **kw: Any) -> RateLoop:
    kw.setdefault("spin_s", 0.0)
    return RateLoop(P, clock=ft.clock, sleep=ft.sleep, **kw)


def test_first_wait_anchors_the_grid_without_sleeping() -> None:
    ft = FakeTime()
    loop = make(ft)
    assert loop.next_deadline is None
    assert loop.wait() == 0.0
    assert ft.sleeps == [] and loop.ticks == 1
    assert loop.next_deadline == pytest.approx(100.0 + P)


def test_ticks_land_on_absolute_deadlines_despite_work() -> None:
    ft = FakeTime()
    loop = make(ft)
    loop.wait()
    starts = []
    for k in range(1, 1001):
        ft.work(0.4 * P if k % 2 else 0.1 * P)
        loop.wait()
        starts.append(ft.t)
        assert ft.t == pytest.approx(100.0 + k * P, abs=1e-9)
    assert loop.overruns == 0 and loop.skipped == 0
    assert ft.t == pytest.approx(100.0 + 1000 * P)  # no drift: not 1000 * (P + work)


def test_oversleep_within_threshold_is_not_an_overrun_but_beyond_is() -> None:
    ft = FakeTime(oversleep=0.3 * P)
    loop = make(ft)
    loop.wait()
    assert loop.wait() == pytest.approx(0.3 * P)
    assert loop.overruns == 0
    ft.oversleep = 0.6 * P
    assert loop.wait() == pytest.approx(0.6 * P)
    assert loop.overruns == 1 and loop.skipped == 0


@pytest.mark.parametrize(
    ("work", "overrun", "skipped"),
    [(1.3 * P, 0, 0), (1.7 * P, 1, 0), (3.2 * P, 1, 2), (10.05 * P, 1, 9)],
)
def test_long_work_counts_overruns_and_skips_missed_deadlines(
    work: float, overrun: int, skipped: int
) -> None:
    ft = FakeTime()
    loop = make(ft)
    loop.wait()
    ft.work(work)
    t_late = ft.t
    loop.wait()
    assert ft.sleeps == []  # already late: no sleep
    assert (loop.overruns, loop.skipped) == (overrun, skipped)
    # No burst: the next tick waits for the next grid point after the late tick.
    loop.wait()
    assert ft.t > t_late
    k = round((ft.t - 100.0) / P)
    assert ft.t == pytest.approx(100.0 + k * P, abs=1e-9)
    assert ft.t - t_late <= P + 1e-12
    assert loop.overruns == overrun


def test_badly_late_loop_does_not_run_catch_up_ticks() -> None:
    ft = FakeTime()
    loop = make(ft)
    loop.wait()
    ft.work(50.5 * P)
    loop.wait()
    for _ in range(5):
        loop.wait()
    assert len(ft.sleeps) == 5 and ft.sleeps[0] == pytest.approx(0.5 * P)
    assert all(s == pytest.approx(P) for s in ft.sleeps[1:])
    assert loop.ticks == 7 and loop.skipped == 49


def test_spin_covers_the_last_part_of_the_wait() -> None:
    ft = FakeTime(per_read=0.01 * P)
    loop = make(ft, spin_s=0.2 * P)
    loop.wait()
    deadline = loop.next_deadline
    assert deadline is not None
    loop.wait()
    assert ft.sleeps and ft.sleeps[0] == pytest.approx(0.8 * P - 0.01 * P, abs=1e-9)
    assert deadline <= ft.t <= deadline + 0.011 * P


@pytest.mark.parametrize("yield_in_spin", [False, True])
def test_the_spin_yields_the_gil_only_when_asked(
    yield_in_spin: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    yields: list[int] = []
    monkeypatch.setattr("common.rate.os.sched_yield", lambda: yields.append(1))
    ft = FakeTime(per_read=0.01 * P)
    loop = RateLoop(P, spin_s=0.2 * P, yield_in_spin=yield_in_spin, clock=ft.clock, sleep=ft.sleep)
    loop.wait()
    loop.wait()
    assert (len(yields) > 10) if yield_in_spin else not yields


def test_measured_rate() -> None:
    ft = FakeTime()
    loop = make(ft, rate_window_s=0.5)
    for _ in range(1501):
        loop.wait()
    assert loop.rate_hz == pytest.approx(1000.0)
    ft.oversleep = 1.5 * P  # every tick now takes two periods (one deadline skipped)
    for _ in range(1000):
        loop.wait()
    assert loop.rate_hz == pytest.approx(500.0, rel=0.01)


def test_reset_restarts_the_grid_without_counting_the_pause() -> None:
    ft = FakeTime()
    loop = make(ft)
    loop.wait()
    loop.wait()
    loop.reset()
    ft.work(5.0)
    assert loop.wait() == 0.0
    assert loop.overruns == 0 and loop.skipped == 0
    assert loop.next_deadline == pytest.approx(ft.t + P)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"period_s": 0.0},
        {"period_s": -1.0},
        {"period_s": P, "late_fraction": 0.0},
        {"period_s": P, "spin_s": 2 * P},
        {"period_s": P, "rate_window_s": 0.0},
    ],
)
def test_bad_parameters_raise_config_error(kwargs: dict[str, float]) -> None:
    with pytest.raises(ConfigError):
        RateLoop(**kwargs)  # type: ignore[arg-type]


@pytest.mark.parametrize("realtime", [False, True])
def test_prepare_thread_reports_instead_of_raising(realtime: bool) -> None:
    got: list[Realtime] = []
    # Its own thread, so the test process keeps its scheduling.
    worker = threading.Thread(target=lambda: got.append(prepare_thread(realtime=realtime)))
    worker.start()
    worker.join(timeout=5.0)
    (rt,) = got
    assert rt.notes and all(isinstance(n, str) for n in rt.notes)
    if not realtime:
        assert not rt.granted and not rt.refused
    elif rt.granted:  # as root: both asked for, both granted
        assert rt.refused == "" and any("SCHED_FIFO priority" in n for n in rt.notes)
        assert any("wake-up latency held" in n for n in rt.notes)
    else:  # the operator is told what was refused and what to do
        assert "refused" in rt.refused and "root" in rt.refused
    with pytest.raises(ConfigError, match="priority"):
        prepare_thread(realtime=True, priority=0)


def test_periods_count_the_deadlines_a_late_tick_missed() -> None:
    ft = FakeTime()
    loop = make(ft)
    loop.wait()
    loop.wait()
    assert loop.periods == 1
    ft.work(3.4 * P)  # the tick after this one starts 2.4 periods late: 3 deadlines passed
    loop.wait()
    assert loop.periods == 3 and loop.skipped == 2
    loop.wait()
    assert loop.periods == 1


def test_window_reports_rate_late_share_and_p99_period_error() -> None:
    ft = FakeTime()
    loop = make(ft, rate_window_s=1.0)
    loop.wait()
    for k in range(1, 1200):
        if k % 100 == 0:
            ft.work(1.6 * P)  # 1 % of the ticks start 0.6 ms late (an overrun each)
        loop.wait()
    w = loop.window
    assert w.ticks >= 1000
    assert w.rate_hz == pytest.approx(1000.0, rel=0.01)
    assert w.late_share == pytest.approx(0.01, abs=0.002)
    # a late tick's period is 1.6 ms, the next one 0.4 ms: 2 % of the periods err by 0.6 ms
    assert w.period_error_p99 == pytest.approx(0.6e-3, abs=2e-5)


def test_shift_moves_the_grid_once_without_an_overrun() -> None:
    ft = FakeTime()
    loop = make(ft)
    loop.wait()
    t0 = ft.t
    loop.wait()
    assert ft.t == pytest.approx(t0 + P)
    loop.shift(0.0003)
    loop.wait()
    assert ft.t == pytest.approx(t0 + 2 * P + 0.0003)  # one stretched period
    loop.wait()
    assert ft.t == pytest.approx(t0 + 3 * P + 0.0003)  # then the grid holds the new phase
    loop.shift(-0.0004)
    loop.wait()
    assert ft.t == pytest.approx(t0 + 4 * P - 0.0001)  # one shortened period
    assert loop.overruns == 0


def test_shift_beyond_half_a_period_is_refused() -> None:
    loop = make(FakeTime())
    with pytest.raises(ConfigError):
        loop.shift(0.6 * P)


def _policy_in_thread(beside: BesideThreads, calls: int = 2) -> int:
    """The scheduling policy of a fresh thread after ``calls`` × ``beside.join()``."""
    got: list[int] = []

    def run() -> None:
        for _ in range(calls):
            beside.join()
        got.append(os.sched_getscheduler(0) & ~getattr(os, "SCHED_RESET_ON_FORK", 0))

    worker = threading.Thread(target=run)
    worker.start()
    worker.join(timeout=5.0)
    (policy,) = got
    return policy


def _fifo_allowed() -> bool:
    """Whether this process may put a thread at SCHED_FIFO (root or CAP_SYS_NICE)."""
    ok: list[bool] = []

    def probe() -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
            ok.append(True)
        except OSError:
            ok.append(False)

    worker = threading.Thread(target=probe)
    worker.start()
    worker.join(timeout=5.0)
    return ok[0]


@pytest.mark.skipif(sys.platform != "linux", reason="thread scheduling policies are Linux's")
def test_threads_beside_a_realtime_loop_join_sched_fifo_below_it_once_enabled() -> None:
    beside = BesideThreads()
    assert _policy_in_thread(beside) == os.SCHED_OTHER  # not enabled: nothing changes
    assert beside.count == 0
    beside.enable()
    policy = _policy_in_thread(beside)
    assert beside.count == 1  # a thread joins once, however often it calls
    if _fifo_allowed():
        assert policy == os.SCHED_FIFO
        assert BESIDE_PRIORITY < 10  # below the loop's own priority (prepare_thread)
    else:  # refused without privilege: skipped quietly, the thread keeps its policy
        print("SCHED_FIFO not permitted here: checked that a refusal changes nothing")
        assert policy == os.SCHED_OTHER
