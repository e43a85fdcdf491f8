"""The sim bridge's sensors, sonar ray casting and sound speed."""

from __future__ import annotations

import msgspec
import numpy as np
import pytest
from helpers import SCENARIOS

from protocol import messages as m
from protocol import topics
from protocol.scenario import Obstacle, Robot, load_scenario
from protocol.scenario import intensity as eq1
from protocol.vehicle import GRAVITY_M_S2, rotation
from sim_bridge.study.kinematics import BEAMS, KinematicSwarm
from sim_bridge.world.raycast import ranges
from sim_bridge.world.sensors import SensorSuite, per_robot
from sim_bridge.world.water import sound_speed_mackenzie

PAPER = load_scenario(SCENARIOS / "paper.toml")
ZERO = np.zeros((6, 3))  # the paper's six robots at rest, level


def with_sensors(sc, **tables):
    """The scenario with some sensor tables' fields replaced: name={field: value}."""
    s = sc.sensors
    for name, fields in tables.items():
        s = msgspec.structs.replace(
            s, **{name: msgspec.structs.replace(getattr(s, name), **fields)}
        )
    return msgspec.structs.replace(sc, sensors=s)


def run(suite, t_end, dt, position, attitude=None, rates=None, accel=None, t0=0.0):
    """Every (call time, robot index, message) over [t0, t_end] at a fixed tick."""
    zero = np.zeros_like(np.asarray(position, dtype=float))
    truth = [zero if a is None else a for a in (zero, attitude, rates, accel)]
    out = []
    for k in range(round((t_end - t0) / dt) + 1):
        t = t0 + k * dt
        out += [(t, i, msg) for i, msg in suite.due(t, position, *truth)]
    return out


def of(readings, kind, robot=None):
    return [msg for _, i, msg in readings if type(msg) is kind and robot in (None, i)]


def paper_positions(sc=PAPER):
    return np.array([r.position_m for r in sc.robots])


def check_stats(samples, mean, sd):
    x = np.asarray(samples, dtype=np.float64)
    assert abs(x.mean() - mean) < 4 * sd / np.sqrt(len(x)), (x.mean(), mean)
    assert x.std(ddof=1) == pytest.approx(sd, rel=0.05)


# ---- sound speed ---------------------------------------------------------------------


def test_mackenzie_matches_the_papers_check_value_and_its_nine_terms():
    T, S, D = 25.0, 35.0, 1000.0
    by_hand = (
        1448.96 + 4.591 * T - 5.304e-2 * T**2 + 2.374e-4 * T**3 + 1.340 * (S - 35)
        + 1.630e-2 * D + 1.675e-7 * D**2 - 1.025e-2 * T * (S - 35) - 7.139e-13 * T * D**3
    )  # fmt: skip
    assert sound_speed_mackenzie(T, S, D) == pytest.approx(1550.744, abs=1e-3)
    assert sound_speed_mackenzie(T, S, D) == pytest.approx(by_hand, abs=1e-9)
    # element-wise; salinity and temperature terms move it the right way
    c = sound_speed_mackenzie([10.0, 10.0, 10.0], [35.0, 30.0, 35.0], [0.0, 0.0, 100.0])
    assert c[0] == pytest.approx(1489.8, abs=0.1) and c[1] < c[0] < c[2]


# ---- ray casting ---------------------------------------------------------------------


def _marched(origin, direction, size, centres, radii, r, max_range, step=0.005):
    """Reference: walk along the beam until it leaves the box or enters an obstacle."""
    d = np.arange(0.0, max_range + r, step)
    q = origin + d[:, None] * direction
    hit = np.any((q < 0) | (q > size), axis=1)
    hit |= np.any(np.linalg.norm(q[:, None] - centres[None], axis=2) < radii, axis=1)
    return max(d[np.argmax(hit)] - r, 0.0) if hit.any() else max_range


def test_ranges_match_a_marched_reference():
    sc = load_scenario(SCENARIOS / "obstacles.toml")
    rng = np.random.default_rng(3)
    swarm = KinematicSwarm(sc, paper_positions(sc))
    size = np.asarray(sc.world.size_m)
    pos = rng.uniform(1.0, 99.0, (60, 3))
    outside = np.all(np.linalg.norm(pos[:, None] - swarm.obst_c[None], axis=2) > swarm.obst_r, 1)
    pos = pos[outside]
    dirs = rng.normal(size=(len(pos), 6, 3))
    dirs = np.concatenate([np.broadcast_to(BEAMS, (len(pos), 6, 3)), dirs], axis=1)
    dirs /= np.linalg.norm(dirs, axis=2, keepdims=True)
    got = ranges(pos, dirs, size, swarm.obst_c, swarm.obst_r, swarm.r, 30.0)
    for i, p in enumerate(pos):
        for b, u in enumerate(dirs[i]):
            want = _marched(p, u, size, swarm.obst_c, swarm.obst_r, swarm.r, 30.0)
            assert abs(got[i, b] - want) < 0.01, (p, u, got[i, b], want)


def test_oblique_beams_walls_spheres_and_edge_cases():
    size, r = (10.0, 10.0, 10.0), 0.1
    diag = np.array([-1.0, -1.0, 0.0]) / np.sqrt(2)
    up_x = np.array([1.0, 0.0, 0.0])
    origins = np.array([[1.0, 1.0, 5.0], [2.0, 5.0, 5.0], [2.0, 5.0, 5.0], [5.0, 5.0, 5.0]])
    dirs = np.array([[diag], [up_x], [[0.0, 0.6, 0.8]], [up_x]])  # (4, 1, 3)
    centres, radii = np.array([[6.0, 5.0, 5.0]]), np.array([1.5])
    got = ranges(origins, dirs, size, centres, radii, r, 20.0)[:, 0]
    assert got[0] == pytest.approx(np.sqrt(2) - r)  # into the corner
    assert got[1] == pytest.approx(4.0 - 1.5 - r)  # the sphere's near side
    assert got[2] == pytest.approx(5.0 / 0.8 - r)  # misses the sphere, meets z = 10
    assert got[3] == 0.0  # inside an obstacle: touching, never negative
    assert ranges(origins, dirs, size, np.empty((0, 3)), [], r, 1.0).max() == 1.0  # capped


# ---- IMU -----------------------------------------------------------------------------


def test_level_robot_at_rest_is_pushed_up_and_free_fall_reads_zero():
    sc = with_sensors(PAPER, imu={"accel_noise_m_s2": 0.0})
    att = np.zeros((6, 3))
    att[1] = (np.pi / 2, 0.0, 0.0)  # rolled right side down
    att[2] = (0.0, 0.3, 1.2)
    accel = np.zeros((6, 3))
    accel[2] = (0.0, 0.0, GRAVITY_M_S2)  # free fall
    readings = run(SensorSuite(sc, 1), 0.009, 0.001, paper_positions(), att, None, accel)
    imu = {i: msg for _, i, msg in readings if type(msg) is m.Imu}
    assert len(imu) == 6
    # physical sign: the water holds it up against gravity, so it feels +g upwards (-z)
    assert imu[0].accel_m_s2 == pytest.approx((0.0, 0.0, -GRAVITY_M_S2))
    assert imu[1].accel_m_s2 == pytest.approx((0.0, -GRAVITY_M_S2, 0.0), abs=1e-12)
    assert imu[2].accel_m_s2 == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)


def test_imu_noise_and_bias():
    c = {"rate_hz": 100.0, "accel_noise_m_s2": 0.05, "accel_bias_m_s2": 0.1}
    c |= {"gyro_noise_rad_s": 0.01, "gyro_bias_rad_s": -0.02, "attitude_noise_deg": 2.0}
    sc = with_sensors(PAPER, imu=c)
    att = np.tile([0.1, -0.2, 1.0], (6, 1))
    rates = np.tile([0.3, -0.1, 0.05], (6, 1))
    accel = np.tile([0.1, -0.2, 0.3], (6, 1))
    imu = of(run(SensorSuite(sc, 5), 9.0, 0.01, paper_positions(), att, rates, accel), m.Imu)
    assert len(imu) >= 5000
    f = rotation(*att[0]).T @ (accel[0] - [0.0, 0.0, GRAVITY_M_S2])
    a, g, q = (np.array([getattr(x, k) for x in imu]) for k in m.Imu.__struct_fields__[1:])
    for axis in range(3):
        check_stats(a[:, axis], f[axis] + 0.1, 0.05)
        check_stats(g[:, axis], rates[0, axis] - 0.02, 0.01)
        check_stats(q[:, axis], att[0, axis], np.radians(2.0))


# ---- depth, intensity, fix noise -----------------------------------------------------


def test_depth_intensity_and_fix_noise_and_bias():
    sc = with_sensors(
        PAPER,
        depth={"rate_hz": 100.0, "noise_m": 0.1, "bias_m": 0.3},
        intensity={"rate_hz": 100.0, "noise": 0.5, "bias": 1.0},
        fix={"rate_hz": 100.0, "noise_m": 0.4, "bias_m": -0.2},
    )
    targets = np.array([t.position_m for t in sc.targets])
    pos = targets[0] + np.array([[2.0 + i, 0.0, 0.0] for i in range(6)])
    readings = run(SensorSuite(sc, 2), 9.0, 0.01, pos)
    for i in range(6):
        s = eq1(np.linalg.norm(targets - pos[i], axis=1), sc.signal).sum()
        check_stats([x.depth_m for x in of(readings, m.Depth, i)], pos[i, 2] + 0.3, 0.1)
        check_stats([x.value for x in of(readings, m.Intensity, i)], s + 1.0, 0.5)
        fixes = of(readings, m.Fix, i)
        assert {x.sd_m for x in fixes} == {0.4}
        for axis in range(3):
            check_stats([x.position_m[axis] for x in fixes], pos[i, axis] - 0.2, 0.4)


def test_surface_depth_is_not_clipped_and_intensity_is():
    sc = with_sensors(PAPER, depth={"rate_hz": 100.0}, intensity={"rate_hz": 100.0})
    pos = np.array([[0.0, 100.0, 0.0]] * 6)  # at the surface, beyond every target's reach
    readings = run(SensorSuite(sc, 4), 1.0, 0.01, pos)
    depth = [x.depth_m for x in of(readings, m.Depth)]
    assert min(depth) < 0.0 < max(depth)
    assert min(x.value for x in of(readings, m.Intensity)) == 0.0


# ---- scheduling ----------------------------------------------------------------------


def test_each_sensor_at_its_rate_with_robots_out_of_phase():
    suite = SensorSuite(PAPER, 1)
    readings = run(suite, 10.0, 0.01, paper_positions())
    kinds = {"imu": m.Imu, "depth": m.Depth, "intensity": m.Intensity}
    for table, kind in (kinds | {"sonar": m.Sonar, "fix": m.Fix}).items():
        rate = getattr(PAPER.sensors, table).rate_hz
        for i in range(6):
            assert abs(len(of(readings, kind, i)) - rate * 10) <= 1, (table, i)
        assert suite.counters[f"{table}_skipped"] == 0
        assert suite.counters[f"{table}_emitted"] == len(of(readings, kind))
    first = {}  # robot i of 6 first reads depth (10 Hz) at i / 60 s: on the first tick after
    for t, i, msg in readings:
        if type(msg) is m.Depth:
            first.setdefault(i, t)
    for i in range(6):
        assert i / 60 - 1e-9 <= first[i] < i / 60 + 0.01
    assert len(set(first.values())) == 6


def test_a_late_call_reads_once_and_counts_the_skipped():
    suite = SensorSuite(PAPER, 1)
    suite.due(0.0, paper_positions(), ZERO, ZERO, ZERO, ZERO)
    out = suite.due(1.0, paper_positions(), ZERO, ZERO, ZERO, ZERO)
    imu = [i for i, msg in out if type(msg) is m.Imu]
    assert sorted(imu) == list(range(6))  # one each, not a hundred
    # robot 0 read at 0 and now at 1.0: 99 passed over; robots 1..5 (first due after 0): 99 each
    assert suite.counters["imu_skipped"] == 6 * 99
    assert suite.counters["depth_skipped"] == 6 * 9


# ---- sonar ---------------------------------------------------------------------------


def sonar_scene(**sonar):
    sc = msgspec.structs.replace(
        with_sensors(PAPER, sonar={"rate_hz": 100.0, **sonar}),
        robots=[Robot(id=1, position_m=(20.0, 50.0, 5.0))],
        obstacles=[Obstacle(center_m=(30.0, 50.0, 5.0), radius_m=2.0)],
    )
    return sc, np.array([[20.0, 50.0, 5.0]])


def sonar_at(sc, pos, attitude_deg):
    att = np.radians([attitude_deg])
    out = SensorSuite(sc, 1).due(0.0, pos, [[0, 0, 0]], att, [[0, 0, 0]], [[0, 0, 0]])
    (reading,) = [msg for _, msg in out if type(msg) is m.Sonar]
    return np.array(reading.ranges_m)


def test_sonar_sees_obstacles_and_walls_in_the_body_frame():
    sc, pos = sonar_scene(noise_m=0.0)
    r = sc.robot_model.radius_m
    near, up = 10.0 - 2.0 - r, 5.0 - r  # to the obstacle's surface, to the water's
    # beams: +x, -x, +y, -y, +z (down), -z (up); 10 is max_range: nothing seen
    assert sonar_at(sc, pos, (0, 0, 0)) == pytest.approx([near, 10, 10, 10, 10, up])
    # yaw -90: nose to -y, right side to +x, so the obstacle moves to the +y beam
    assert sonar_at(sc, pos, (0, 0, -90)) == pytest.approx([10, 10, near, 10, 10, up])
    # yaw +90: nose to +y, right side to -x, the obstacle on the left (-y)
    assert sonar_at(sc, pos, (0, 0, 90)) == pytest.approx([10, 10, 10, near, 10, up])
    # pitch +90: nose up, so +x sees the surface and +z (the belly, now forward) the obstacle
    assert sonar_at(sc, pos, (0, 90, 0)) == pytest.approx([up, 10, 10, 10, near, 10])


def test_sonar_noise_never_leaves_range_and_nothing_seen_reads_max_exactly():
    sc, pos = sonar_scene(noise_m=0.5, bias_m=0.1)
    readings = of(run(SensorSuite(sc, 8), 20.0, 0.01, pos), m.Sonar)
    r = np.array([x.ranges_m for x in readings])
    assert len(r) >= 2000 and r.min() >= 0.0 and r.max() <= 10.0
    assert np.all(r[:, 1:5] == 10.0)
    check_stats(r[:, 0], 7.875 + 0.1, 0.5)
    assert {x.max_range_m for x in readings} == {10.0}


# ---- fix -----------------------------------------------------------------------------


def test_fix_is_late_by_range_over_mackenzie_sound_speed():
    suite = SensorSuite(PAPER, 1)
    pos = paper_positions()
    beacon = np.array([50.0, 50.0, 0.0])
    w = PAPER.world
    calls = run(suite, 30.0, 0.01, pos)
    fixes = [(t, i, x) for t, i, x in calls if type(x) is m.Fix]
    assert len(fixes) >= 6 * 5
    for t, i, fix in fixes:
        c = sound_speed_mackenzie(w.temperature_c, w.salinity_ppt, pos[i, 2] / 2)
        delay = np.linalg.norm(pos[i] - beacon) / c
        assert fix.t - fix.t_measured == pytest.approx(delay, abs=1e-3)
        assert fix.t <= t < fix.t + 0.01  # handed out on the first tick after it arrives
        assert fix.sd_m == PAPER.sensors.fix.noise_m


def test_fix_beacon_is_a_constructor_argument():
    pos = paper_positions()
    suite = SensorSuite(PAPER, 1, beacon_m=pos[0])
    (fix,) = [x for i, x in suite.due(0.0, pos, ZERO, ZERO, ZERO, ZERO) if type(x) is m.Fix]
    assert fix.t == fix.t_measured == 0.0  # at the beacon: no travel


# ---- dropout, determinism, wire ------------------------------------------------------


def test_dropout_suppresses_and_then_resumes():
    suite = SensorSuite(PAPER, 1)
    pos = paper_positions()
    run(suite, 1.0, 0.01, pos)
    suite.dropout(2, "depth", 3.0)
    suite.dropout(4, "fix", 9.0)
    later = run(suite, 6.0, 0.01, pos, t0=1.01)
    depth2 = [t for t, i, x in later if i == 2 and type(x) is m.Depth]
    assert min(depth2) >= 3.0 and len(depth2) == 30  # back at 10 Hz from 3 s
    assert len([1 for _, i, x in later if i == 1 and type(x) is m.Depth]) == 50
    assert not [x for _, i, x in later if i == 4 and type(x) is m.Fix]
    assert suite.counters["depth_suppressed"] == 20
    assert suite.counters["fix_suppressed"] == 1
    assert suite.counters["imu_suppressed"] == 0
    with pytest.raises(ValueError, match="unknown sensor"):
        suite.dropout(0, "gps", 5.0)


def test_deterministic_by_seed_and_every_reading_goes_in_its_robots_readings():
    pos = paper_positions()
    a = run(SensorSuite(PAPER, 11), 6.0, 0.01, pos)
    b = run(SensorSuite(PAPER, 11), 6.0, 0.01, pos)
    c = run(SensorSuite(PAPER, 12), 6.0, 0.01, pos)
    assert a == b and a != c
    for t in sorted({t for t, _, _ in a}):
        due = [(i, msg) for u, i, msg in a if u == t]
        clock = m.Clock(round(t / 0.01), t, 0.01, "lockstep", 1.0)
        out = [topics.SENSORS.decode(topics.SENSORS.encode(r)) for r in per_robot(clock, due, 6)]
        assert all(r.clock == clock for r in out)
        got = [(i, x) for i, r in enumerate(out) for x in (r.imu, r.depth, r.intensity, r.sonar)]
        got += [(i, f) for i, r in enumerate(out) for f in r.fixes]
        assert sorted(map(repr, (g for g in got if g[1] is not None))) == sorted(map(repr, due))
