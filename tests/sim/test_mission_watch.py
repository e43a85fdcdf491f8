"""What the launcher keeps of a mission from the mesh (pure: messages in, figures out)."""

from __future__ import annotations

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
