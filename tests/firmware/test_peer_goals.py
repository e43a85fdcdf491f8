"""STATUS ``goal``: a robot tells where it is heading, and its peers leave that ground to it."""

from __future__ import annotations

import numpy as np
from brains import KEYS, Net, config

from firmware_py.search import BrainInput, make_brain
from protocol import acoustic as ac


def test_a_status_carries_where_the_robot_is_heading():
    brain = make_brain("iabc", config(1, [1, 2]))
    p = np.array([10.0, 10.0, 10.0])
    sent = []
    for k in range(120):  # 60 s, the robot at its goal by each next step
        out = brain.step(BrainInput(t=0.5 * k, position=tuple(p), yaw_rad=0.0, intensity=0.0,
                                    sonar=None, sonar_max_m=10.0))  # fmt: skip
        sent += [(KEYS.decode(f, 0.5 * k), brain.goal.point.copy()) for f in out.frames]
        p = out.goal
    statuses = [(m, g) for m, g in sent if isinstance(m, ac.Status)]
    assert len(statuses) >= 5
    for msg, goal in statuses:
        assert np.allclose(msg.goal, goal, atol=0.05)  # quantised to the field's 0.1 m
        assert msg.goal != msg.position


def test_a_peer_hears_where_the_robot_heads():
    net = Net({1: (10.0, 10.0, 10.0), 2: (90.0, 90.0, 90.0)})
    net.run(30.0)
    last = [m for _, src, m in net.of_type(ac.Status) if src == 1][-1]
    assert net.brains[2].knowledge.peer_goals(net.t, 60.0).tolist() == [list(last.goal)]


def test_a_heard_goal_keeps_the_hearers_cruise_off_that_ground():
    start = np.array([50.0, 50.0, 50.0])
    goal = (62.0, 50.0, 50.0)  # a peer heads 12 m off
    status = ac.Status(1, 0, (90.0, 90.0, 90.0), ac.Stage.CRUISE, ac.StatusFlag(0), goal=goal)
    walked = {}
    for told in (False, True):
        brain = make_brain("iabc", config(2, [1, 2]))
        p, goals = start, []
        for k in range(60):  # 30 s, the robot at its goal by each next step
            t = 0.5 * k
            frames = (KEYS.encode(status, t),) if told and k % 20 == 0 else ()
            out = brain.step(BrainInput(t=t, position=tuple(p), yaw_rad=0.0, intensity=0.0,
                                        sonar=None, sonar_max_m=10.0, frames=frames))  # fmt: skip
            p = out.goal
            goals.append(p)
        walked[told] = np.linalg.norm(np.array(goals) - goal, axis=1).min()
    clearance = brain.prm.peer_goal_fraction * brain.notice_radius
    assert walked[False] < clearance  # untold, it walks there as anywhere
    assert walked[True] >= clearance


def test_only_a_cruising_peers_goal_is_left_to_it():
    brain = make_brain("iabc", config(2, [1, 2]))
    goal = (62.0, 50.0, 50.0)
    for k, stage in enumerate((ac.Stage.CRUISE, ac.Stage.CAPTURE)):
        status = ac.Status(1, k, (90.0, 90.0, 90.0), stage, ac.StatusFlag(0), goal=goal)
        brain.step(BrainInput(t=float(k), position=(10.0, 10.0, 10.0), yaw_rad=0.0,
                              intensity=0.0, sonar=None, sonar_max_m=10.0,
                              frames=(KEYS.encode(status, float(k)),)))  # fmt: skip
        heard = brain.knowledge.peer_goals(float(k), 60.0).tolist()
        # a capturing peer's goal lies in the sphere its alliance claims: nothing to leave
        assert heard == ([list(goal)] if stage is ac.Stage.CRUISE else [])
