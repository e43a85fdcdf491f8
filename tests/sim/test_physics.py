"""The robots' rigid-body dynamics: drag, buoyancy, righting, jets, nozzles, contacts."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers import SCENARIOS

from protocol.scenario import load_scenario, parse_scenario
from protocol.vehicle import CG_BELOW_M, JET_AZIMUTH_RAD, JET_BELOW_M, JET_RADIUS_M, rotation
from sim_bridge.world import physics as P
from sim_bridge.world.physics import Physics, quaternion

HEAD = """
name = "physics"
seed = 3

[world]
size_m = [{size}, {size}, {size}]
current_m_s = {current}

[signal]
i_max = 100.0
i_min = 0.0
dis_min_m = 1.0
dis_max_m = 30.0
notice = 3.4
lock = 50.0

[limits]
max_time_s = 100.0

[[targets]]
position_m = [1.0, 1.0, 1.0]

[robot_model]
net_buoyancy_n = {buoyancy}
"""


def vec(v):
    return "[" + ", ".join(repr(float(x)) for x in v) + "]"


def scenario(robots, obstacles=(), current=(0.0, 0.0, 0.0), buoyancy=0.0, size=20.0):
    """A box of ``size`` m with robots [(position, yaw_deg)] and obstacles [(centre, radius)]."""
    text = HEAD.format(size=size, current=vec(current), buoyancy=buoyancy)
    for i, (pos, yaw) in enumerate(robots):
        text += f"\n[[robots]]\nid = {i + 1}\nposition_m = {vec(pos)}\nyaw_deg = {yaw}\n"
    for c, r in obstacles:
        text += f"\n[[obstacles]]\ncenter_m = {vec(c)}\nradius_m = {r}\n"
    return parse_scenario(text)


def model(sc):
    """(translational mass incl. added mass, drag k with F = k |v| v) of the scenario's robot."""
    m, rho = sc.robot_model, sc.world.water_density_kg_m3
    mass = m.mass_kg + m.added_mass_coefficient * rho * 4 / 3 * math.pi * m.radius_m**3
    return mass, 0.5 * rho * m.drag_coefficient * math.pi * m.radius_m**2


FULL = [1.0] * 4
ZERO = [0.0] * 4
R = 0.125  # the default robot's radius


def test_initial_state_from_the_scenario():
    sc = scenario([((5.0, 6.0, 7.0), 90.0), ((10.0, 10.0, 10.0), 180.0), ((15, 5, 5), -135.0)])
    ph = Physics(sc)
    assert ph.ids == [1, 2, 3] and ph.index(3) == 2
    assert np.array_equal(ph.position, [[5, 6, 7], [10, 10, 10], [15, 5, 5]])
    assert not ph.velocity.any() and not ph.rates.any() and not ph.thrust.any()
    assert np.allclose(ph.attitude[:, :2], 0.0)
    assert ph.attitude[:, 2] == pytest.approx([math.pi / 2, math.pi, -3 * math.pi / 4])
    assert ph.t == 0.0 and ph.advance(0.02) == 8 and ph.t == pytest.approx(0.02)
    with pytest.raises(KeyError):
        ph.index(9)
    with pytest.raises(ValueError):
        ph.attitude[0, 0] = 1.0  # read-only: the state is the quaternion


def test_robot_at_the_surface_starts_in_contact_without_a_collision():
    ph = Physics(scenario([((5.0, 5.0, 0.0), 0.0)], buoyancy=1.0))
    assert ph.position[0, 2] == R
    ph.advance(5.0)
    assert ph.position[0, 2] == pytest.approx(R) and ph.collision_count[0] == 0


def test_quaternion_and_rotation_agree_with_the_vehicle_frames():
    rng = np.random.default_rng(7)
    rpy = rng.uniform([-1.5, -1.5, -3.1], [1.5, 1.5, 3.1], (20, 3))
    ph = Physics(scenario([((5.0 + i % 5, 5.0 + i // 5, 5.0), 0.0) for i in range(20)]))
    for i, (r, p, y) in enumerate(rpy):
        ph.set_attitude(i, r, p, y)
    assert np.allclose(ph._r33, rotation(*rpy.T), atol=1e-12)
    assert np.allclose(ph.attitude, rpy, atol=1e-12)
    assert np.allclose(np.linalg.norm(quaternion(*rpy.T), axis=1), 1.0)


def test_attitude_follows_the_body_rates():
    """One step turns the body by exp([w dt]x) of its new rates (body frame, R' = R W)."""
    ph = Physics(scenario([((10.0, 10.0, 10.0), 0.0)]))
    ph.set_attitude(0, 0.3, -0.2, 1.0)
    ph.rates[0] = [0.4, -0.3, 0.7]
    r0 = ph._r33[0].copy()
    ph.step()
    w = ph.rates[0] * ph.dt
    k = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    a = np.linalg.norm(w)
    turn = np.eye(3) + math.sin(a) / a * k + (1 - math.cos(a)) / a**2 * k @ k
    assert np.allclose(ph._r33[0], r0 @ turn, atol=1e-9)


def test_terminal_velocity_under_full_thrust():
    sc = scenario([((3.0, 10.0, 10.0), 0.0)])
    mass, k = model(sc)
    ph = Physics(sc)
    ph.command(0, FULL, ZERO, ZERO)
    ph.step()
    # First step from rest and level: no drag yet, a = F / M.
    assert ph.accel[0] == pytest.approx([4.0 / mass, 0.0, 0.0], abs=1e-12)
    ph.advance(20.0)
    v_t = math.sqrt(2 * 4.0 / (sc.world.water_density_kg_m3 * 0.47 * math.pi * R**2))
    speed = np.linalg.norm(ph.velocity[0])
    assert speed == pytest.approx(v_t, rel=0.05)
    assert speed == pytest.approx(math.sqrt(4.0 / k), rel=1e-6)  # the model's own steady state
    assert ph.velocity[0, 0] > 0.99 * speed
    # The jets sit below the centre: their pitch-up moment balances the righting moment.
    tilt = math.asin(4.0 * JET_BELOW_M / (CG_BELOW_M * 8.0 * P.GRAVITY_M_S2))
    assert ph.attitude[0, 1] == pytest.approx(tilt, rel=1e-3)
    assert np.abs(ph.accel[0]).max() < 1e-6


def test_tilted_robot_rights_itself_as_a_damped_pendulum():
    ph = Physics(scenario([((10.0, 10.0, 10.0), 40.0)]))
    ph.set_attitude(0, 0.3, 0.0, math.radians(40.0))
    roll = []
    for _ in range(1600):
        ph.step()
        roll.append(ph.attitude[0, 0])
    up = np.nonzero(np.diff(np.sign(roll)) > 0)[0]
    period = 2 * math.pi * math.sqrt(0.05 / (CG_BELOW_M * 8.0 * P.GRAVITY_M_S2))
    assert np.diff(up).mean() * ph.dt == pytest.approx(period, rel=0.05)
    assert abs(roll[-1]) < 0.01 and abs(ph.attitude[0, 1]) < 1e-12
    assert ph.attitude[0, 2] == pytest.approx(math.radians(40.0), abs=1e-12)


def test_neutral_sphere_at_rest_stays_put_for_60_s():
    ph = Physics(scenario([((10.0, 10.0, 10.0), 30.0)]))
    start = ph.position.copy()
    ph.advance(60.0)
    assert np.linalg.norm(ph.position - start) < 0.01
    assert np.allclose(ph.attitude[0], [0.0, 0.0, math.radians(30.0)])


def test_buoyant_robot_rises_at_its_terminal_speed():
    sc = scenario([((10.0, 10.0, 15.0), 0.0)], buoyancy=2.0)
    _, k = model(sc)
    ph = Physics(sc)
    ph.advance(20.0)
    assert ph.velocity[0] == pytest.approx([0.0, 0.0, -math.sqrt(2.0 / k)], rel=1e-4, abs=1e-9)


def test_robot_drifts_with_the_current():
    current = np.array([0.2, 0.1, 0.0])
    sc = scenario([((2.0, 2.0, 10.0), 0.0), ((2.0, 50.0, 10.0), 0.0)], current=current, size=100)
    mass, k = model(sc)
    ph = Physics(sc)
    ph.velocity[1] = current  # already moving with the water: no drag at all
    ph.advance(40.0)
    assert ph.position[1] == pytest.approx([2.0, 50.0, 10.0] + 40.0 * current, abs=1e-6)
    assert ph.velocity[1] == pytest.approx(current, abs=1e-12)
    # From rest the relative velocity u decays as du/dt = -k |u| u / M: u0 / (1 + k|u0| t/M).
    u0 = -current
    u = u0 / (1 + k * np.linalg.norm(u0) * 40.0 / mass)
    assert ph.velocity[0] == pytest.approx(current + u, abs=2e-4)
    ph.advance(80.0)
    assert np.linalg.norm(ph.velocity[0] - current) < 0.05 * np.linalg.norm(current)
    assert ph.attitude[0] == pytest.approx([0.0, 0.0, 0.0], abs=1e-12)


def run_contact(ph, seconds, gap, normal_speed):
    """Step ``ph``; return the deepest penetration and every post-contact normal speed."""
    deepest, speeds = 0.0, []
    for _ in range(round(seconds * ph.rate_hz)):
        ph.step()
        g = gap(ph)
        deepest = max(deepest, -g)
        if g < 1e-9:
            speeds.append(normal_speed(ph))
    return deepest, np.array(speeds)


def test_wall_contact_stops_without_penetration_counted_once():
    ph = Physics(scenario([((18.5, 10.0, 10.0), 0.0)]))
    ph.command(0, FULL, ZERO, ZERO)
    deepest, vx = run_contact(
        ph, 10.0, lambda p: 20.0 - R - p.position[0, 0], lambda p: p.velocity[0, 0]
    )
    assert deepest < 1e-3 and len(vx) > 100
    assert (vx <= 0.0).all()  # velocity into the wall removed, or reversed
    assert vx[0] < 0.0  # the first impact bounces
    assert ph.collisions_bounds[0] == 1 and ph.collision_count[0] == 1
    assert ph.velocity[0, 0] == 0.0 and ph.position[0, 0] == 20.0 - R  # resting on the wall
    ph.command(0, FULL, [math.pi] * 4, ZERO)  # jets turned to back off: a new episode later
    ph.advance(5.0)
    assert ph.position[0, 0] < 20.0 - R - P.CONTACT_RELEASE_M
    ph.command(0, FULL, ZERO, ZERO)
    ph.advance(10.0)
    assert ph.collisions_bounds[0] == 2


def test_impact_bounces_with_the_restitution():
    ph = Physics(scenario([((19.0, 10.0, 10.0), 0.0)]))
    ph.velocity[0] = [1.0, 0.3, 0.0]
    while ph.collisions_bounds[0] == 0:
        before = ph.velocity[0].copy()
        ph.step()
    assert ph.velocity[0, 0] == pytest.approx(-P.RESTITUTION * before[0], rel=0.01)
    assert ph.velocity[0, 1] == pytest.approx(before[1], rel=0.01)  # frictionless
    assert ph.accel[0, 0] < -100.0  # the IMU feels the knock


def test_surface_contact_of_a_buoyant_robot():
    ph = Physics(scenario([((10.0, 10.0, 2.0), 0.0)], buoyancy=2.0))
    deepest, vz = run_contact(ph, 15.0, lambda p: p.position[0, 2] - R, lambda p: p.velocity[0, 2])
    assert deepest < 1e-3 and (vz >= 0.0).all()
    assert ph.collisions_bounds[0] == 1
    assert ph.position[0, 2] == R and ph.velocity[0, 2] == 0.0  # floating at the surface


def test_obstacle_contact_never_penetrates_counted_once():
    c, rad = np.array([10.0, 10.0, 10.0]), 1.5
    ph = Physics(scenario([((7.0, 10.0, 10.0), 0.0)], obstacles=[(c, rad)]))
    ph.command(0, FULL, ZERO, ZERO)

    def gap(p):
        return np.linalg.norm(p.position[0] - c) - rad - R

    def radial(p):
        d = p.position[0] - c
        return p.velocity[0] @ d / np.linalg.norm(d)

    deepest, vr = run_contact(ph, 10.0, gap, radial)
    assert deepest < 1e-3 and len(vr) > 10
    assert (vr >= -1e-12).all()
    assert ph.collisions_obstacle[0] == 1 and ph.collision_count[0] == 1


def test_fast_head_on_robots_do_not_tunnel_and_count_once():
    # 2 m/s each way: 10 mm a step closing, every contact resolved at the step's end.
    ph = Physics(scenario([((9.0, 10.0, 10.0), 0.0), ((11.0, 10.0, 10.0), 180.0)]))
    ph.velocity[0] = [2.0, 0.0, 0.0]
    ph.velocity[1] = [-2.0, 0.0, 0.0]

    def gap(p):
        return np.linalg.norm(p.position[1] - p.position[0]) - 2 * R

    def closing(p):
        return p.velocity[0, 0] - p.velocity[1, 0]

    deepest, vc = run_contact(ph, 5.0, gap, closing)
    assert deepest < 1e-3 and len(vc) >= 1
    assert (vc <= 0.0).all()  # separating after the contact
    assert ph.velocity.sum(axis=0) == pytest.approx([0.0, 0.0, 0.0], abs=1e-12)  # momentum
    assert gap(ph) > P.CONTACT_RELEASE_M  # bounced apart, episode over
    assert list(ph.collisions_robot) == [1, 1] and ph.collision_count.sum() == 2


def test_robots_pushing_into_each_other_stay_in_one_episode():
    ph = Physics(scenario([((9.0, 10.0, 10.0), 0.0), ((11.0, 10.0, 10.0), 180.0)]))
    ph.command(0, FULL, ZERO, ZERO)
    ph.command(1, FULL, ZERO, ZERO)
    worst = 0.0
    for _ in range(4000):
        ph.step()
        worst = max(worst, 2 * R - np.linalg.norm(ph.position[1] - ph.position[0]))
    assert worst < 1e-3
    assert list(ph.collisions_robot) == [1, 1]
    assert abs(ph.velocity[0, 0] - ph.velocity[1, 0]) < 1e-9


def test_too_low_a_rate_is_refused():
    sc = scenario([((10.0, 10.0, 10.0), 0.0)])
    with pytest.raises(ValueError, match="too low"):
        Physics(sc, rate_hz=20.0)
    Physics(sc, rate_hz=200.0)


def test_nozzle_servo_rate_limit():
    sc = scenario([((10.0, 10.0, 10.0), 0.0)])
    ph = Physics(sc)
    ph.command(0, ZERO, [math.pi / 2] * 4, [math.radians(120.0)] * 4)  # pitch beyond 90
    expected = 90.0 / sc.robot_model.nozzle_rate_deg_s
    steps = 0
    while not np.allclose(ph.nozzle_yaw[0], math.pi / 2, rtol=0, atol=1e-12):
        ph.step()
        steps += 1
        if steps == round(expected / 2 * ph.rate_hz):
            assert ph.nozzle_yaw[0] == pytest.approx([math.pi / 4] * 4)  # halfway at half time
    assert abs(steps * ph.dt - expected) <= ph.dt
    assert ph.nozzle_pitch[0] == pytest.approx([math.pi / 2] * 4)  # held at its limit
    ph.advance(1.0)
    assert ph.nozzle_yaw[0] == pytest.approx([math.pi / 2] * 4)


def test_thrust_is_clipped_and_commands_checked():
    ph = Physics(scenario([((10.0, 10.0, 10.0), 0.0)]))
    ph.command(0, [-1.0, 0.5, 3.0, 1.0], ZERO, ZERO)
    assert list(ph.thrust[0]) == [0.0, 0.5, 1.0, 1.0]
    with pytest.raises(ValueError, match="non-finite"):
        ph.command(0, ZERO, [0, math.inf, 0, 0], ZERO)
    with pytest.raises(ValueError):
        ph.command(0, [1.0, 1.0, 1.0], ZERO, ZERO)  # three jets
    ph.step()
    assert list(ph.thrust[0]) == [0.0, 0.5, 1.0, 1.0]  # refused commands changed nothing
    assert not ph.nozzle_yaw.any()


def test_pure_yaw_torque_spins_about_z_only():
    ph = Physics(scenario([((10.0, 10.0, 10.0), 0.0), ((5.0, 5.0, 5.0), 0.0)]))
    tangential = JET_AZIMUTH_RAD + math.pi / 2  # the last is 405 deg, taken as 45 deg
    for i in range(2):
        ph.command(i, ZERO, tangential, ZERO)
    ph.advance(1.0)  # the nozzles turn with the pumps off
    for i in range(2):
        ph.command(i, FULL, tangential, ZERO)
    ph.set_attitude(1, 0.1, -0.1, 0.0)  # tilted: the righting moment brings it level
    yaws = []
    for _ in range(40):
        ph.advance(0.25)
        yaws.append(ph.attitude[:, 2].copy())
    torque = 4 * JET_RADIUS_M * 1.0  # N m
    c1, c2 = P.ROT_DAMPING_LINEAR, P.ROT_DAMPING_QUADRATIC
    w = (-c1 + math.sqrt(c1**2 + 4 * c2 * torque)) / (2 * c2)  # c1 w + c2 w^2 = torque
    assert ph.rates[0] == pytest.approx([0.0, 0.0, w], rel=1e-6, abs=1e-12)
    assert np.abs(ph.attitude[0, :2]).max() < 1e-9
    assert np.abs(ph.attitude[1, :2]).max() < 2e-3 and ph.rates[1, 2] == pytest.approx(w, 1e-3)
    assert ph.position[0] == pytest.approx([10.0, 10.0, 10.0], abs=1e-9)  # no net force
    yaws = np.array(yaws)
    assert ((yaws > -math.pi) & (yaws <= math.pi)).all() and yaws.min() < -2.0  # wrapped


def test_same_commands_give_bit_identical_states():
    sc = load_scenario(SCENARIOS / "obstacles.toml")
    twins = [Physics(sc), Physics(sc)]
    rng = np.random.default_rng(11)
    for _ in range(100):
        cmds = rng.uniform([[0], [-3], [-1.5]], [[1], [3], [1.5]], (len(sc.robots), 3, 4))
        for ph in twins:
            for i, (t, y, p) in enumerate(cmds):
                ph.command(i, t, y, p)
            ph.advance(0.02)
    a, b = twins
    for name in (
        "position",
        "velocity",
        "attitude",
        "rates",
        "nozzle_yaw",
        "nozzle_pitch",
        "thrust",
        "accel",
        "collision_count",
    ):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert a.velocity.any() and a.t == b.t == pytest.approx(2.0)
