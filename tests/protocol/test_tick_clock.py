"""The clock every process follows, and what it refuses (pure: the wall time is passed in)."""

from __future__ import annotations

import math

import pytest

from protocol.clock import AckCheck, ClockError, TickClock
from protocol.messages import Clock

DT = 0.02


def tick(n: int, mode: str = "lockstep", dt: float = DT, t: float | None = None) -> Clock:
    return Clock(n, n * dt if t is None else t, dt, mode, math.inf)


def test_new_ticks_are_taken_and_a_repeat_is_not_new():
    c = TickClock()
    assert not c.started
    assert c.on_tick(tick(0), wall=0.0) and c.started and c.lockstep
    assert c.on_tick(tick(1), 0.1) and c.t == DT
    assert not c.on_tick(tick(1), 0.2)  # the sim re-announcing while it waits
    assert c.on_tick(tick(1 + 50), 0.3)  # a whole sim second skipped is still the sim's


def test_paced_time_runs_on_with_the_wall_between_ticks():
    c = TickClock()
    c.on_tick(Clock(10, 10 * DT, DT, "speedup", 2.0), wall=5.0)
    assert c.now(5.5) == pytest.approx(10 * DT + 1.0)


@pytest.mark.parametrize(
    "bad, says",
    [
        (tick(2**62), "jumps"),  # the attack: one such tick froze every agent
        (tick(61), "jumps"),  # 51 ticks: more than a sim second
        (tick(9), "goes back"),
        (tick(11, t=5.0), "is not tick x"),
        (tick(11, dt=0.01), "step or mode changed"),
        (tick(11, mode="speedup"), "step or mode changed"),
        (tick(11, mode="warp"), "unknown mode"),
        (Clock(11, math.nan, math.nan, "lockstep", 1.0), "not positive"),
        (Clock(11, 11 * DT, DT, "lockstep", math.nan), "not positive"),
        (tick(-1), "is not tick x"),
        (Clock(11, 11 * DT, DT, "lockstep", math.inf, 99), "epoch or start changed"),
        (Clock(11, 11 * DT, DT, "lockstep", 1.0, 0, 1.8e9), "epoch or start changed"),
    ],
)
def test_a_tick_that_cannot_be_the_sims_is_refused_and_changes_nothing(bad, says):
    c = TickClock()
    c.on_tick(tick(10), wall=0.0)
    with pytest.raises(ClockError, match=says):
        c.on_tick(bad, 1.0)
    assert (c.tick, c.t, c.dt, c.mode) == (10, 10 * DT, DT, "lockstep")
    assert c.on_tick(tick(11), 2.0)  # and the sim's next is taken as ever


def test_the_first_tick_is_judged_on_its_own():
    with pytest.raises(ClockError):
        TickClock().on_tick(tick(3, t=1.0), 0.0)
    assert TickClock().on_tick(tick(5000), 0.0)  # an agent started late, or restarted


def test_ack_check_bounds_the_count_by_the_ticks_gone_by():
    a = AckCheck(per_tick=4, lead=2)
    assert a.frames(1) == 0
    assert a.take(1, 0, 4, now_tick=0)
    assert a.take(1, 2, 12, now_tick=0)  # within the lead: heard before the sim's tick
    assert not a.take(1, 3, 12, now_tick=0)
    assert not a.take(1, 2, 13, now_tick=2)
    assert a.take(1, 2, 3, now_tick=2)  # fewer: a restarted agent counts from zero
    assert a.frames(1) == 3 and a.frames(2) == 0
