"""The agent's task table, in the manner of ArduPilot's AP_Scheduler.

One table of (task, rate, time budget). ``run_due(now)`` runs, in table order, every task
whose next start has come, and keeps honest figures per task: the achieved rate,
lateness (how long after its due time a run started: median, p99, max), overruns (a run
that took longer than its budget) and slips (a run that started two or more periods
late). Lateness is on the agent's clock (sim seconds, which in real time are wall
seconds). Run time is the task's own CPU time (the thread's), because a budget is CPU
the robot has: on a sim host shared with other processes, their load shows up as
lateness, not as this task overrunning.
A late task is not run twice to catch up: the slots it missed are dropped, and it keeps
its grid.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from protocol.messages import LoopFigures

WINDOW = 2000  # lateness samples kept per task for the percentiles


@dataclass
class Task:
    name: str
    rate_hz: float
    budget_s: float
    run: Callable[[float], None]  # called with the agent's time
    next_due: float = 0.0
    runs: int = 0
    overruns: int = 0
    slips: int = 0
    first: float | None = None
    last: float | None = None
    # the last WINDOW lateness samples, a ring: the 1 Hz status reads every task's, and
    # converting eight deques of 2 000 floats for numpy took it 7 ms
    lateness: np.ndarray = field(default_factory=lambda: np.zeros(WINDOW))
    worst_late: float = 0.0
    worst_run: float = 0.0
    total_run: float = 0.0

    @property
    def period(self) -> float:
        return 1.0 / self.rate_hz

    def figures(self) -> LoopFigures:
        late = np.sort(self.lateness[: min(self.runs, WINDOW)] if self.runs else np.zeros(1))
        median, p99 = _quantile(late, 0.5) * 1e3, _quantile(late, 0.99) * 1e3
        span = (self.last - self.first) if self.first is not None and self.last else 0.0
        rate = (self.runs - 1) / span if span > 0 else 0.0
        return LoopFigures(
            rate_hz=round(rate, 3),
            runs=self.runs,
            lateness_median_ms=float(median),
            lateness_p99_ms=float(p99),
            lateness_max_ms=self.worst_late * 1e3,
            overruns=self.overruns,
            slips=self.slips,
            run_mean_ms=1e3 * self.total_run / self.runs if self.runs else 0.0,
            run_max_ms=1e3 * self.worst_run,
        )


def _quantile(ordered: np.ndarray, q: float) -> float:
    """The q-quantile of sorted samples, interpolated as numpy's default (linear) does;
    one sort serves both figures, where np.percentile costs 0.3 ms a call."""
    h = (len(ordered) - 1) * q
    lo = int(h)
    hi = min(lo + 1, len(ordered) - 1)
    return float(ordered[lo] + (h - lo) * (ordered[hi] - ordered[lo]))


class Scheduler:
    def __init__(self, tasks: list[Task], timer: Callable[[], float] = time.thread_time) -> None:
        self.tasks = tasks
        self.timer = timer

    def start(self, now: float, phase: float = 0.0, step_s: float = 0.0) -> None:
        """Start every task at ``now``, or ``phase`` (0 to 1) of its own period later,
        rounded down to a whole ``step_s`` (the clock's tick, where the loop wakes), so that
        the tasks of robots that share a host spread over their periods instead of all
        coming due on one tick."""
        for task in self.tasks:
            shift = phase * task.period
            if step_s > 0.0:
                shift = math.floor(shift / step_s + 1e-9) * step_s
            task.next_due = now + shift

    def run_due(self, now: float) -> int:
        """Run every task that is due at ``now``; returns how many ran."""
        ran = 0
        for task in self.tasks:
            if now + 1e-6 < task.next_due:  # a microsecond: the grid is summed in floats
                continue
            late = max(0.0, now - task.next_due)
            if late >= 2 * task.period:
                task.slips += 1
            task.lateness[task.runs % WINDOW] = late
            task.worst_late = max(task.worst_late, late)
            t0 = self.timer()
            task.run(now)
            took = self.timer() - t0
            task.worst_run = max(task.worst_run, took)
            task.total_run += took
            if took > task.budget_s:
                task.overruns += 1
            task.runs += 1
            task.first = now if task.first is None else task.first
            task.last = now
            # the next start stays on the task's grid: a slot missed is dropped, not made up
            # and not moved (re-basing on now left a task at the loop's own rate a fraction
            # of a period late for good: it runs once a tick, so it never caught up)
            task.next_due += task.period
            if task.next_due <= now:
                task.next_due += (math.floor((now - task.next_due) / task.period) + 1) * task.period
            ran += 1
        return ran

    def figures(self) -> dict[str, LoopFigures]:
        return {t.name: t.figures() for t in self.tasks}
