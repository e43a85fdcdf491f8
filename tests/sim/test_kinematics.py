"""The study's kinematic robots and in-process channel."""

from __future__ import annotations

import msgspec
import numpy as np
import pytest
from helpers import SCENARIOS

from protocol.scenario import Acoustic, Obstacle, intensity, load_scenario, parse_scenario
from sim_bridge.acoustic.channel import AcousticChannel
from sim_bridge.study.channel import SimpleChannel
from sim_bridge.study.kinematics import BEAMS, KinematicSwarm
from sim_bridge.study.run import RunOptions, make_channel
from sim_bridge.world.raycast import AxisSonar, axis_ranges, ranges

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


class ArraySwarm:
    """The reference: the kinematics as first written, vectorised over the robots."""

    def __init__(self, sc, positions):
        self.size = np.asarray(sc.world.size_m, dtype=np.float64)
        self.r = sc.robot_model.radius_m
        self.p = np.array(positions, dtype=np.float64)
        self.n = len(self.p)
        self.obst_c = np.array([o.center_m for o in sc.obstacles], dtype=np.float64).reshape(-1, 3)
        self.obst_r = np.array([o.radius_m for o in sc.obstacles], dtype=np.float64)
        self.targets = np.array([t.position_m for t in sc.targets], dtype=np.float64)
        self.signal = sc.signal
        self.path_m = np.zeros(self.n)
        self.collisions = 0
        self._touching = np.zeros(self.n, dtype=bool)

    def intensity(self):
        d = np.linalg.norm(self.p[:, None, :] - self.targets[None, :, :], axis=2)
        return intensity(d, self.signal).sum(axis=1)

    def sonar(self, max_range):
        beams = np.broadcast_to(BEAMS, (self.n, *BEAMS.shape))
        return ranges(self.p, beams, self.size, self.obst_c, self.obst_r, self.r, max_range)

    def step(self, goals, speeds, dt):
        delta = goals - self.p
        dist = np.linalg.norm(delta, axis=1)
        reach = np.minimum(speeds * dt, dist)
        move = np.where(dist[:, None] > 1e-12, delta / np.maximum(dist, 1e-12)[:, None], 0.0)
        q = self.p + move * reach[:, None]
        touching = np.zeros(self.n, dtype=bool)
        for c, rad in zip(self.obst_c, self.obst_r, strict=True):
            v = q - c
            d = np.linalg.norm(v, axis=1)
            inside = d < rad + self.r
            if inside.any():
                normal = v[inside] / np.maximum(d[inside], 1e-9)[:, None]
                q[inside] = c + normal * (rad + self.r + 1e-6)
                touching |= inside
        lo, hi = self.r, self.size - self.r
        out = np.any((q < lo) | (q > hi), axis=1)
        q = np.clip(q, lo, hi)
        touching |= out
        d = np.linalg.norm(q[:, None, :] - q[None, :, :], axis=2)
        np.fill_diagonal(d, np.inf)
        clash = np.any(d < 2 * self.r, axis=1)
        q[clash] = self.p[clash]
        touching |= clash
        self.collisions += int(np.sum(touching & ~self._touching))
        self._touching = touching
        self.path_m += np.linalg.norm(q - self.p, axis=1)
        self.p = q


def crowded(seed, n=8, obstacles=4, targets=3):
    """Robots packed near each other (some by a wall), obstacles and targets among them."""
    rng = np.random.default_rng(seed)
    text = PAPER_TEXT.split("[[robots]]")[0]
    for i in range(n):
        p = rng.uniform(35, 65, 3) if i % 3 else rng.uniform(0.2, 8, 3)
        text += f"\n[[robots]]\nid = {i + 1}\nposition_m = {p.tolist()}\n"
    for _ in range(targets):
        text += f"\n[[targets]]\nposition_m = {rng.uniform(30, 70, 3).tolist()}\n"
    spheres = [
        Obstacle(center_m=tuple(rng.uniform(30, 70, 3).tolist()), radius_m=rng.uniform(1, 6))
        for _ in range(obstacles)
    ]  # robots may start inside one: the first step pushes them out
    return msgspec.structs.replace(parse_scenario(text), obstacles=spheres)


@pytest.mark.parametrize("seed", range(6))
def test_the_loops_move_sense_and_count_as_the_vectorised_form_to_the_bit(seed):
    sc = crowded(seed, obstacles=seed % 4, targets=1 + seed % 3)
    start = np.array([r.position_m for r in sc.robots])
    fast, ref = KinematicSwarm(sc, start), ArraySwarm(sc, start)
    rng = np.random.default_rng(seed)
    goals = rng.uniform(-10, 110, (len(start), 3))
    for k in range(300):
        if k % 25 == 0:  # new goals: some at the robot, some outside the box
            goals = np.where(rng.random((len(start), 1)) < 0.2, fast.p, goals)
            goals = goals + rng.normal(0, 20, goals.shape) * (rng.random((len(start), 1)) < 0.5)
        speeds = rng.choice([0.0, 0.3, 0.5], size=len(start))
        fast.step(goals, speeds, 0.5)
        ref.step(goals, speeds, 0.5)
        assert np.array_equal(fast.p, ref.p)
        assert np.array_equal(fast.sonar(10.0), ref.sonar(10.0))
        assert np.array_equal(fast.intensity(), ref.intensity())
    assert np.array_equal(fast.path_m, ref.path_m) and fast.path_m.sum() == ref.path_m.sum()
    assert fast.collisions == ref.collisions
    assert sum(ref.path_m) > 10.0


def test_a_scalar_speed_and_many_targets_are_the_vectorised_forms_too():
    sc = crowded(9, n=5, obstacles=2, targets=9)  # 9 targets: numpy's pairwise sum
    start = np.array([r.position_m for r in sc.robots])
    fast, ref = KinematicSwarm(sc, start), ArraySwarm(sc, start)
    goals = start[::-1].copy()
    for _ in range(100):
        fast.step(goals, 0.5, 0.5)
        ref.step(goals, 0.5, 0.5)
    assert np.array_equal(fast.p, ref.p) and np.array_equal(fast.intensity(), ref.intensity())
    assert fast.collisions == ref.collisions


def test_axis_sonar_is_ranges_on_the_six_beams():
    rng = np.random.default_rng(4)
    size = np.array([100.0, 60.0, 40.0])
    centres = rng.uniform(0, size, (12, 3))
    radii = rng.uniform(0.5, 8, 12)
    p = np.concatenate([rng.uniform(-1, size + 1, (300, 3)), centres[:3], centres[3:6] + 0.1])
    beams = np.broadcast_to(BEAMS, (len(p), 6, 3))
    sonar = AxisSonar(size, centres, radii, 0.125)
    for max_range in (10.0, 0.5, 200.0):
        want = ranges(p, beams, size, centres, radii, 0.125, max_range)
        assert np.array_equal(sonar.ranges(p, max_range), want)
        assert np.array_equal(axis_ranges(p, size, centres, radii, 0.125, max_range), want)
    no_obstacles = ranges(p, beams, size, np.empty((0, 3)), [], 0.125, 10.0)
    assert np.array_equal(axis_ranges(p, size, np.empty((0, 3)), [], 0.125, 10.0), no_obstacles)
