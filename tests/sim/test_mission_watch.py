"""What the launcher keeps of a mission from the mesh (pure: messages in, figures out)."""

from __future__ import annotations

import pytest
from helpers import ONE_ROBOT

from protocol import messages as m
from protocol.mission_key import default_key
from protocol.scenario import parse_scenario
from sim_bridge.mission.watch import Watch


def truth(t: float, x: float) -> m.Truth:
    return m.Truth(t, 1, (x, 50.0, 20.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0)


def test_time_and_truth_stop_at_the_end_while_final_counters_still_come():
    w = Watch(parse_scenario(ONE_ROBOT, "one.toml"), default_key())
    w.on_clock(m.Clock(50, 1.0, 0.02, "speedup", 4.0))
    w.on_truth(truth(0.5, 10.0))
    w.on_truth(truth(1.0, 12.0))
    w.end()
    # a paced sim runs on while the processes stop: none of that is the mission's
    w.on_clock(m.Clock(75, 1.5, 0.02, "speedup", 4.0))
    w.on_truth(truth(1.5, 15.0))
    assert w.t == 1.0 and w.path_m[1] == 2.0 and w.truth[1].t == 1.0
    counters = m.AgentCounters(can=m.CanCounts(sent=400))
    w.on_status(m.AgentStatus(1.5, 1, 1, {}, counters, (12.0, 50.0, 20.0), 0.1))
    assert w.status[1].counters.can.sent == 400


def _watch_with_a_pass_by_the_target() -> Watch:
    """Robot 1's truth: far, then 1 m from the target (42, 53, 10) at 0.5 s, then far."""
    w = Watch(parse_scenario(ONE_ROBOT, "one.toml"), default_key())
    for t, p in ((0.0, (10.0, 50.0, 20.0)), (0.5, (42.0, 53.0, 11.0)), (1.0, (60.0, 50.0, 20.0))):
        w.on_truth(m.Truth(t, 1, p, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0))
    return w


def status_with_locks(t: float, *locks: float) -> m.AgentStatus:
    return m.AgentStatus(
        t, 1, 1, {}, m.AgentCounters(), locks=tuple((x, (0.0,) * 3) for x in locks)
    )


def test_a_lock_in_the_status_is_judged_where_the_robot_truly_was_then():
    w = _watch_with_a_pass_by_the_target()
    w.on_status(status_with_locks(2.0, 0.6))  # nearest truth: 0.5 s, 1 m from the target
    assert w.locked_at == {0: (0.6, 1)} and w.all_locked
    w.on_status(status_with_locks(3.0, 0.6))  # the same lock again: nothing changes
    assert w.locked_at == {0: (0.6, 1)}


def test_a_lock_made_where_no_target_is_does_not_count():
    w = _watch_with_a_pass_by_the_target()
    w.on_status(status_with_locks(2.0, 0.9, 5.0))  # nearest truth: 1.0 s, and the last one
    assert w.locked_at == {} and not w.all_locked


def test_a_lock_older_than_the_full_rate_window_is_judged_on_the_kept_track():
    w = _watch_with_a_pass_by_the_target()
    for i in range(1, 40):  # 20 s more, far from the target: the pass leaves the window
        w.on_truth(truth(1.0 + 0.5 * i, 60.0))
    assert w.truth_recent[1][0].t > 0.5
    w.on_status(status_with_locks(21.0, 0.6))
    assert w.locked_at == {0: (0.6, 1)}


def test_ten_hours_of_a_mission_keep_the_watch_the_same_size():
    w = Watch(parse_scenario(ONE_ROBOT, "one.toml"), default_key())
    sizes = []
    for hour in range(10):
        for k in range(3600 * 10):  # truth at 10 Hz
            t = hour * 3600.0 + k / 10
            w.on_truth(truth(t, 10.0))
            if k % 10 == 0:  # a status a second, the stage changing every 10 min
                stage = 1 + (k // 6000) % 2
                st = m.AgentStatus(t, 1, stage, {}, m.AgentCounters(), (11.0, 50.0, 20.0), 0.1)
                w.on_status(st)
        sizes.append((len(w.truth_track[1]), len(w.ekf_track[1]), len(w.truth_recent[1])))
    assert all(n <= 4096 for size in sizes for n in size[:2])
    assert max(n for *_, n in sizes) <= 10 * 10 + 1  # RECENT_S of 10 Hz truth
    assert len(w.stages[1]) == 60  # the stage runs: one per change, not one per status
    assert w.ekf_error[1].rms == pytest.approx(1.0)
    assert w.truth_track[1].t[-1] > 9.9 * 3600  # the kept track still reaches the end
