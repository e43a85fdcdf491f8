"""The sim's pacing and lockstep barrier (pure logic, no sleeping)."""

from __future__ import annotations

import math

from sim_bridge.world.clock import MAX_CAN_FRAMES_PER_TICK, Barrier, Pacer


def test_pacer_deadlines():
    p = Pacer(speedup=10.0)
    p.start(wall=100.0)
    assert p.wall_deadline(5.0) == 100.5
    assert p.real_time_factor(101.0, 10.0) == 10.0
    assert Pacer(math.inf).wall_deadline(1e9) == -math.inf


def test_barrier_waits_for_every_registered_agent():
    b = Barrier(timeout_s=1.0)
    assert b.ready(0, wall=0.0, can_received={})  # nobody registered yet
    b.ack(1, 0, 0, 0)
    b.ack(2, 0, 0, 0)
    assert b.ready(0, 0.0, {})
    b.ack(1, 1, 0, 1)
    assert not b.ready(1, 0.1, {})  # 2 has not finished tick 1
    b.ack(2, 1, 0, 1)
    assert b.ready(1, 0.2, {})


def test_expected_agents_are_awaited_before_they_first_ack():
    b = Barrier(timeout_s=5.0, expected={1, 2})
    b.ack(1, 0, 0, 0)
    assert not b.ready(0, 0.0, {})
    b.ack(2, 0, 0, 0)
    assert b.ready(0, 1.0, {})


def test_an_expected_agent_has_the_join_timeout_to_start():
    b = Barrier(timeout_s=5.0, expected={1, 2}, join_timeout_s=60.0)
    b.ack(1, 0, 0, 0)
    assert not b.ready(0, 0.0, {})
    assert not b.ready(0, 30.0, {})  # robot 2 is still starting: nobody is dropped
    assert b.dropped == []
    assert not b.ready(0, 60.0 - 1e-6, {})
    assert b.ready(0, 60.0, {}) and b.dropped == [(2, 0)]


def test_an_agent_that_joins_late_gets_a_full_tick_timeout_from_when_it_joined():
    # it acks tick 0 at 30 s with 4 CAN frames the sim has not read yet: not a reason to
    # drop it at once because the wait began 30 s ago
    b = Barrier(timeout_s=5.0, expected={1, 2}, join_timeout_s=60.0)
    b.ack(1, 0, 0, 0)
    assert not b.ready(0, 0.0, {})
    b.ack(2, 0, 4, 0)
    assert not b.ready(0, 30.0, {2: 0}) and b.dropped == []
    assert b.ready(0, 30.01, {2: 4}) and b.dropped == []


def test_a_late_member_is_dropped_while_an_expected_agent_is_still_awaited():
    b = Barrier(timeout_s=2.0, expected={1, 2}, join_timeout_s=60.0)
    b.ack(1, 0, 0, 0)
    assert not b.ready(1, 0.0, {})
    assert not b.ready(1, 2.0, {}) and b.dropped == [(1, 1)]  # 1 is late; 2 still starting
    b.ack(2, 1, 0, 1)
    assert b.ready(1, 2.1, {})


def test_silent_agent_is_dropped_after_the_timeout_and_rejoins():
    b = Barrier(timeout_s=2.0)
    b.ack(1, 0, 0, 0)
    b.ack(2, 0, 0, 0)
    b.ack(1, 1, 0, 1)
    assert not b.ready(1, wall=10.0, can_received={})
    assert not b.ready(1, wall=11.9, can_received={})
    assert b.ready(1, wall=12.0, can_received={})
    assert b.dropped == [(2, 1)]
    b.ack(1, 2, 0, 2)
    assert b.ready(2, 12.1, {})  # 2 is no longer waited on
    b.ack(2, 3, 0, 3)  # it comes back
    b.ack(1, 3, 0, 3)
    assert 2 in b.members
    assert b.ready(3, 12.2, {})  # both have acknowledged tick 3
    b.ack(2, 4, 0, 4)
    assert not b.ready(4, 12.3, {})  # 1 is waited on again


def test_barrier_waits_for_the_can_frames_an_agent_sent():
    b = Barrier(timeout_s=5.0)
    b.ack(1, 0, 3, 0)
    assert not b.ready(0, 0.0, {1: 2})  # one frame still on its way
    assert b.ready(0, 0.1, {1: 3})


def test_an_ack_that_cannot_be_an_agents_is_refused_and_changes_nothing():
    b = Barrier(timeout_s=5.0)
    assert b.ack(1, 10, 40, now_tick=10)
    assert not b.ack(1, 11, 44, now_tick=10)  # a tick not yet stepped
    assert not b.ack(1, 9, 40, now_tick=10)  # goes back
    assert not b.ack(1, 10, -1, now_tick=10)
    assert not b.ack(1, 10, 41, now_tick=10)  # more frames, the same tick
    assert not b.ack(1, 11, 40 + MAX_CAN_FRAMES_PER_TICK + 1, now_tick=11)
    assert b.ack(1, 11, 40 + MAX_CAN_FRAMES_PER_TICK, now_tick=11)
    assert b.members == {1: 11}


def test_a_forged_frame_count_does_not_stall_the_lockstep():
    """The attack of issue 16: one ack claiming 2**40 CAN frames had every later tick wait
    the whole timeout for frames that never came."""
    b = Barrier(timeout_s=5.0)
    b.ack(1, 0, 4, 0)
    assert not b.ack(1, 1, 2**40, now_tick=1)
    b.ack(1, 1, 8, 1)
    assert b.ready(1, 0.0, {1: 8})
    # a forgery inside the bound costs at most until the agent's own next ack
    assert b.ack(1, 2, 8 + MAX_CAN_FRAMES_PER_TICK, now_tick=2)
    assert not b.ready(2, 0.1, {1: 12})
    b.ack(1, 2, 12, 2)
    assert b.ready(2, 0.2, {1: 12}) and b.dropped == []
