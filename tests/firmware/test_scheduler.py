"""The agent's AP_Scheduler-style task table: rates, lateness, overruns and slips."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_py.scheduler import WINDOW, Scheduler, Task


class FakeWall:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def run_for(sched, seconds, step, wall=None):
    now = 0.0
    sched.start(now)
    while now < seconds - 1e-12:
        sched.run_due(now)
        now += step
        if wall is not None:
            wall.t += step


def test_tasks_run_at_their_rates_in_table_order():
    order = []
    fast = Task("fast", 50.0, 0.005, lambda t: order.append("fast"))
    slow = Task("stage", 5.0, 0.05, lambda t: order.append("stage"))
    s = Scheduler([fast, slow])
    run_for(s, 10.0, 0.001)
    f = s.figures()
    assert f["fast"].runs == 500 and f["stage"].runs == 50
    assert f["fast"].rate_hz == pytest.approx(50.0, rel=1e-3)
    assert order[:2] == ["fast", "stage"]
    assert f["fast"].overruns == 0 and f["fast"].slips == 0
    assert f["fast"].lateness_max_ms < 1.0  # the 1 ms polling grid


def test_an_injected_slow_task_overruns_and_makes_the_others_late_and_slip():
    wall = FakeWall()

    def slow_run(t):
        wall.t += 0.08  # 80 ms of work against a 20 ms budget

    fast = Task("fast", 50.0, 0.005, lambda t: None)
    slow = Task("slow", 5.0, 0.02, slow_run)
    s = Scheduler([fast, slow], timer=wall)
    now = 0.0
    s.start(now)
    while now < 10.0:
        s.run_due(now)
        # the agent's clock follows the wall here: the slow task's work delays everyone
        now = max(now + 0.001, wall.t)
        wall.t = now
    f = s.figures()
    assert f["slow"].overruns == f["slow"].runs > 0
    assert f["fast"].slips > 0  # 80 ms late is four of its 20 ms periods
    assert f["fast"].lateness_max_ms >= 60.0
    assert f["fast"].lateness_p99_ms >= 40.0
    assert f["fast"].overruns == 0


def test_a_slipped_task_is_not_run_twice_to_catch_up():
    n = []
    t = Task("t", 10.0, 1.0, lambda now: n.append(now))
    s = Scheduler([t])
    s.start(0.0)
    s.run_due(0.0)
    s.run_due(1.0)  # ten periods late
    s.run_due(1.0)
    assert n == [0.0, 1.0]
    assert t.slips == 1
    assert t.next_due == pytest.approx(1.1)


def test_a_task_late_by_more_than_a_period_returns_to_its_grid():
    """The agent runs its table once a tick, at the fast task's own rate: a fast run taken
    1.5 periods late once must not leave every later run late (it cannot run twice in a
    tick to catch up); the slot it missed is dropped."""
    t = Task("fast", 50.0, 1.0, lambda now: None)
    s = Scheduler([t])
    s.start(0.0)
    ticks = [0.0, 0.02, 0.07, 0.08, 0.10, 0.12]  # the third 1.5 periods late
    for now in ticks:
        s.run_due(now)
    late = t.lateness[: t.runs]
    assert late[2] == pytest.approx(0.03)
    assert late[3:] == pytest.approx([0.0, 0.0, 0.0], abs=1e-9)
    assert t.runs == 6 and t.slips == 0


def test_lateness_figures_are_numpys_percentiles_of_the_last_window():
    """Median and p99 over the newest WINDOW runs only, once the ring has wrapped."""
    t = Task("t", 1.0, 1.0, lambda now: None)
    s = Scheduler([t])
    s.start(0.0)
    late = np.random.default_rng(0).uniform(0.0, 0.5, WINDOW + 700)
    for k, d in enumerate(late):
        s.run_due(k + d)  # due at k, started d later
    kept = late[-WINDOW:] * 1e3
    f = t.figures()
    assert f.runs == len(late)
    assert f.lateness_median_ms == pytest.approx(np.median(kept), rel=1e-12)
    assert f.lateness_p99_ms == pytest.approx(np.percentile(kept, 99), rel=1e-12)
    assert f.lateness_max_ms == pytest.approx(late.max() * 1e3)
