"""The study's kinematic robots and in-process channel."""

from __future__ import annotations

import msgspec
import numpy as np
import pytest
from helpers import SCENARIOS

from protocol.scenario import Acoustic, load_scenario, parse_scenario
from sim_bridge.acoustic.channel import AcousticChannel
from sim_bridge.study.channel import SimpleChannel
from sim_bridge.study.kinematics import KinematicSwarm
from sim_bridge.study.run import RunOptions, make_channel

PAPER_TEXT = (SCENARIOS / "paper.toml").read_text()
WITH_OBSTACLE = PAPER_TEXT + "\n[[obstacles]]\ncenter_m = [60.0, 80.0, 10.0]\nradius_m = 5.0\n"


def swarm(text=PAPER_TEXT, positions=None):
    sc = parse_scenario(text)
    pos = positions if positions is not None else [r.position_m for r in sc.robots]
    return KinematicSwarm(sc, np.array(pos, dtype=float))


def test_moves_at_the_speed_limit_and_stops_at_the_goal():
    s = swarm()
    goals = s.p + np.array([0.0, 0.0, 5.0])
    for _ in range(8):
        s.step(goals, np.full(6, 0.5), 0.5)
    assert s.path_m == pytest.approx(np.full(6, 2.0))
    for _ in range(100):
        s.step(goals, np.full(6, 0.5), 0.5)
    assert np.allclose(s.p, goals) and s.path_m == pytest.approx(np.full(6, 5.0))
    assert s.collisions == 0


def test_wall_contact_is_counted_once_and_clipped():
    s = swarm()
    goals = s.p.copy()
    goals[0] = [10.0, 80.0, -5.0]  # above the surface
    for _ in range(100):
        s.step(goals, np.full(6, 0.5), 0.5)
    assert s.p[0][2] == pytest.approx(s.r)
    assert s.collisions == 1


def test_obstacle_is_slid_around_never_entered():
    s = swarm(WITH_OBSTACLE)
    goals = s.p.copy()
    goals[0] = [80.0, 80.0, 10.0]  # straight through the obstacle at (60, 80, 10)
    for _ in range(400):
        s.step(goals, np.full(6, 0.5), 0.5)
        assert np.linalg.norm(s.p[0] - [60.0, 80.0, 10.0]) >= 5.0 + s.r - 1e-6
    assert s.collisions >= 1


def test_robots_never_overlap():
    s = swarm(
        positions=[
            [10, 10, 10],
            [12, 10, 10],
            [50, 50, 50],
            [60, 60, 60],
            [70, 70, 70],
            [80, 80, 80],
        ]
    )
    goals = s.p.copy()
    goals[0], goals[1] = s.p[1], s.p[0]  # head-on swap
    for _ in range(40):
        s.step(goals, np.full(6, 0.5), 0.5)
        assert np.linalg.norm(s.p[0] - s.p[1]) >= 2 * s.r - 1e-9
    assert s.collisions >= 2


def test_sonar_ranges_to_walls_and_obstacles():
    s = swarm(WITH_OBSTACLE)
    ranges = s.sonar(10.0)
    # robot 1 at (10, 80, 10): +x free (obstacle 45 m away), -x wall at 10 m (capped), z- surface
    assert ranges[0][1] == pytest.approx(10.0 - s.r)
    assert ranges[0][5] == pytest.approx(10.0 - s.r)
    s.p[0] = [50.0, 80.0, 10.0]  # 5 m in front of the obstacle's surface along +x
    assert s.sonar(10.0)[0][0] == pytest.approx(5.0 - s.r)


def test_intensity_is_eq1_summed():
    sc = load_scenario(SCENARIOS / "paper.toml")
    s = swarm(
        positions=[
            [42, 53, 20],
            [73, 37, 52],
            [0, 0, 0],
            [99, 99, 99],
            [42, 53, 10.5],
            [50, 50, 50],
        ]
    )
    got = s.intensity()
    assert got[0] == pytest.approx(10.0)  # 10 m from the first target, far from the second
    assert got[1] == pytest.approx(50.0)
    assert got[2] == 0.0 and got[3] == 0.0
    assert got[4] == pytest.approx(sc.signal.i_max)


def test_channel_delay_and_loss():
    ch = SimpleChannel([1, 2, 3], delay_s=1.0, loss=0.0)
    ch.send(0.0, 1, b"x")
    assert ch.receive(0.5) == {}
    assert ch.receive(1.0) == {2: [b"x"], 3: [b"x"]}
    lossy = SimpleChannel([1, 2], loss=0.3, seed=1)
    for _ in range(5000):
        lossy.send(0.0, 1, b"y")
    assert abs(lossy.lost / 5000 - 0.3) < 0.03
    assert lossy.lost + len(lossy.receive(0.0)[2]) == 5000


def test_either_channel_takes_the_runs_calls_and_accounts_for_every_copy():
    sc = parse_scenario(PAPER_TEXT)
    ids = [r.id for r in sc.robots]
    modem = msgspec.structs.replace(sc, acoustic=Acoustic(profile="micromodem-rate0"))
    simple = make_channel(sc, ids, RunOptions(delay_s=1.0), seed=0)
    acoustic = make_channel(modem, ids, RunOptions(), seed=0)
    assert isinstance(simple, SimpleChannel) and isinstance(acoustic, AcousticChannel)
    positions = {r.id: r.position_m for r in sc.robots}
    for ch in (simple, acoustic):
        got: dict[int, list[bytes]] = {}
        ch.set_positions(0.0, positions)
        ch.send(0.0, 1, b"abcdefgh")
        for t in np.arange(0.5, 30.0, 0.5):
            ch.set_positions(float(t), positions)
            for dst, frames in ch.receive(float(t)).items():
                got.setdefault(dst, []).extend(frames)
        assert ch.sent == 1 and ch.bytes_sent[1] == 8
        assert 1 not in got and all(frames == [b"abcdefgh"] for frames in got.values())
        assert len(got) + ch.lost == len(ids) - 1  # one outcome per other robot
    assert simple.lost == 0  # ideal but for its delay
