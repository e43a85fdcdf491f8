"""Position, depth and heading controller (firmware_py.control.controller) closed around a
point-mass plant written here: mass plus added mass, quadratic drag, yaw inertia with
linear damping, driven by the wrench the allocation actually achieves."""

import math

import msgspec
import numpy as np
import pytest

from firmware_py.control import Controller, allocate
from protocol.scenario import ControlGains, RobotModel
from protocol.vehicle import rotation

DT = 0.02  # the agent's fast loop, 50 Hz
SUBSTEPS = 4
RHO = 1025.0
YAW_DAMPING = 0.1  # N m s / rad, as small as the sphere's


class Plant:
    """Translation in the world frame, yaw only (level: a point mass that rights itself)."""

    def __init__(self, model: RobotModel, position, yaw=0.0, current=(0.0, 0.0, 0.0)):
        r = model.radius_m
        self.m = model
        self.mass = model.mass_kg + model.added_mass_coefficient * RHO * 4 / 3 * math.pi * r**3
        self.k = 0.5 * RHO * model.drag_coefficient * math.pi * r**2
        self.x = np.array(position, float)
        self.v = np.zeros(3)
        self.yaw, self.rate = yaw, 0.0
        self.current = np.array(current, float)

    def step(self, force_body, torque_body):
        f = rotation(0.0, 0.0, self.yaw) @ force_body
        f[2] -= self.m.net_buoyancy_n
        h = DT / SUBSTEPS
        for _ in range(SUBSTEPS):
            rel = self.v - self.current
            self.v = self.v + h * (f - self.k * np.linalg.norm(rel) * rel) / self.mass
            self.x = self.x + h * self.v
            self.rate += h * (torque_body[2] - YAW_DAMPING * self.rate) / self.m.inertia_kg_m2
            self.yaw = math.remainder(self.yaw + h * self.rate, 2 * math.pi)


def fly(goal, seconds, *, model=None, start=(10.0, 10.0, 10.0), yaw=0.0, speed=0.5,
        current=(0.0, 0.0, 0.0), ctrl=None):  # fmt: skip
    """Run the loop; returns the controller, the plant and per-tick logs."""
    model = model or RobotModel()
    ctrl = ctrl or Controller(model)
    plant = Plant(model, start, yaw, current)
    yaw_limit = math.radians(model.nozzle_yaw_limit_deg)
    cmd = None
    log = {"t": [], "x": [], "v": [], "yaw": [], "v_sp": [], "heading": []}
    for n in range(round(seconds / DT)):
        force, torque = ctrl.update(DT, goal, speed, plant.x, plant.v,
                                    (0.0, 0.0, plant.yaw), (0.0, 0.0, plant.rate))  # fmt: skip
        cmd = allocate(force, torque, thrust_max=model.thrust_max_n, yaw_limit_rad=yaw_limit,
                       previous=cmd)  # fmt: skip
        plant.step(cmd.achieved_force, cmd.achieved_torque)
        row = (n * DT, plant.x, plant.v, plant.yaw, ctrl.velocity_setpoint, ctrl.heading_setpoint)
        for key, value in zip(log, row, strict=True):
            log[key].append(value)
    return ctrl, plant, {k: np.array(v) for k, v in log.items()}


@pytest.mark.parametrize("goal", [(30.0, 10.0, 10.0), (10.0, -10.0, 10.0), (-4.1, 24.1, 10.0)])
def test_reaches_a_goal_20_m_away_and_stops_there(goal):
    start = np.array([10.0, 10.0, 10.0])
    _, _, log = fly(goal, 70.0, start=start)
    g = np.asarray(goal)
    dist = np.linalg.norm(log["x"] - g, axis=1)
    arrived = np.argmax(dist < 0.5)
    # 20 m at 0.5 m/s is 40 s; speeding up and braking add a few.
    assert dist[arrived] < 0.5 and log["t"][arrived] < 50.0
    assert dist[arrived:].max() < 0.5  # stops: stays within 0.5 m
    along = (log["x"] - start) @ ((g - start) / np.linalg.norm(g - start))
    assert along.max() - np.linalg.norm(g - start) < 1.0  # overshoot under 1 m
    assert np.abs(log["x"][:, 2] - 10.0).max() < 0.2  # depth held on the way


@pytest.mark.parametrize("buoyancy", [-0.5, 0.5])
def test_holds_depth_with_net_buoyancy(buoyancy):
    model = RobotModel(net_buoyancy_n=buoyancy)
    _, plant, log = fly((30.0, 10.0, 10.0), 60.0, model=model)
    assert np.abs(log["x"][:, 2] - 10.0).max() < 0.2
    assert np.linalg.norm(plant.x - (30.0, 10.0, 10.0)) < 0.2


def test_a_cross_current_is_trimmed_out():
    _, plant, log = fly((30.0, 10.0, 10.0), 90.0, current=(0.0, 0.1, 0.0))
    assert np.linalg.norm(plant.x - (30.0, 10.0, 10.0)) < 0.2
    assert np.abs(log["x"][:, 2] - 10.0).max() < 0.2


@pytest.mark.parametrize(("limit", "cap"), [(0.3, 0.3), (2.0, 0.5)])
def test_never_commands_more_than_the_speed_limit(limit, cap):
    """The set-point never exceeds the limit, nor the model's max_speed_m_s above it; the
    speed itself overshoots it by under 1 % (the PI's transient)."""
    _, _, log = fly((30.0, 20.0, 20.0), 40.0, speed=limit)
    speeds = np.linalg.norm(log["v_sp"], axis=1)
    assert speeds.max() <= cap + 1e-9
    assert speeds.max() == pytest.approx(cap)
    assert np.linalg.norm(log["v"], axis=1).max() <= cap * 1.01


def test_heading_turns_towards_the_direction_of_travel_and_holds_at_the_goal():
    goal = (10.0 + 20 * math.cos(math.radians(120)), 10.0 + 20 * math.sin(math.radians(120)), 10.0)
    _, plant, log = fly(goal, 60.0, yaw=0.0)
    travel = math.radians(120)
    after = log["t"] > 15.0
    moving = after & (np.linalg.norm(log["x"][:, :2] - goal[:2], axis=1) > 1.0)
    off = np.remainder(log["yaw"][moving] - travel + math.pi, 2 * math.pi) - math.pi
    assert np.abs(off).max() < math.radians(5)
    near = log["t"] > 50.0
    assert np.ptp(log["heading"][near]) == 0.0  # held inside 1 m
    assert abs(math.remainder(plant.yaw - travel, 2 * math.pi)) < math.radians(5)


def test_turning_round_does_not_dither_at_180_degrees():
    """Goal straight behind: the turn keeps one direction although both are as short."""
    _, _, log = fly((-10.0, 10.0, 10.0), 20.0, yaw=0.0)
    rate_sign = np.sign(np.diff(np.unwrap(log["yaw"]))[5:100])
    assert (rate_sign == rate_sign[0]).all()
    assert abs(math.remainder(log["yaw"][-1] - math.pi, 2 * math.pi)) < math.radians(5)


def test_stop_commands_zero_until_reset():
    model = RobotModel()
    ctrl = Controller(model)
    args = ((30.0, 10.0, 10.0), 0.5, (10.0, 10.0, 10.0), (0.2, 0.0, 0.0), (0.0, 0.0, 0.0),
            (0.0, 0.0, 0.1))  # fmt: skip
    assert np.linalg.norm(ctrl.update(DT, *args)[0]) > 0
    ctrl.stop()
    assert ctrl.mode == "stop"
    force, torque = ctrl.update(DT, *args)
    assert not force.any() and not torque.any()
    ctrl.reset()
    assert ctrl.mode == "track"
    assert np.linalg.norm(ctrl.update(DT, *args)[0]) > 0


def test_return_to_surface_rises_at_a_fixed_speed_holding_x_y():
    model = RobotModel()
    ctrl = Controller(model)
    ctrl.return_to_surface()
    _, plant, log = fly((50.0, 50.0, 50.0), 60.0, start=(10.0, 10.0, 10.0), ctrl=ctrl)
    assert ctrl.mode == "surface"
    rise = ControlGains().rise_speed_m_s
    deep = log["x"][:, 2] > 3.0
    np.testing.assert_allclose(log["v_sp"][deep, 2], -rise)
    assert np.abs(log["v"][deep & (log["t"] > 5.0), 2] + rise).max() < 0.02
    assert np.linalg.norm(log["x"][:, :2] - (10.0, 10.0), axis=1).max() < 0.3
    assert plant.x[2] < model.radius_m + 0.1  # touching the surface
    assert log["t"][np.argmax(log["x"][:, 2] < 1.0)] < 9.0 / rise + 10.0


def test_non_finite_input_is_refused_and_changes_nothing():
    model = RobotModel()
    ctrl = Controller(model)
    good = ((30.0, 10.0, 10.0), 0.5, (10.0, 10.0, 10.0), (0.1, 0.0, 0.0), (0.0, 0.0, 0.0),
            (0.0, 0.0, 0.0))  # fmt: skip
    first = ctrl.update(DT, *good)
    with pytest.raises(ValueError):
        ctrl.update(DT, good[0], good[1], (math.nan, 10.0, 10.0), *good[3:])
    with pytest.raises(ValueError):
        ctrl.update(0.0, *good)
    again = Controller(model)
    again.update(DT, *good)
    np.testing.assert_allclose(ctrl.update(DT, *good)[0], again.update(DT, *good)[0])
    assert np.isfinite(first[0]).all()


def test_gains_follow_the_model():
    """Heavier robot, proportionally more force for the same velocity error."""
    light = Controller(RobotModel())
    heavy = Controller(msgspec.structs.replace(RobotModel(), mass_kg=16.0))
    state = ((10.0, 10.0, 10.0), 0.5, (10.0, 10.0, 10.0), (0.05, 0.0, 0.0), (0.0, 0.0, 0.0),
             (0.0, 0.0, 0.0))  # fmt: skip
    f_light = light.update(DT, *state)[0][0]
    f_heavy = heavy.update(DT, *state)[0][0]
    assert f_heavy / f_light == pytest.approx(heavy.mass_kg / light.mass_kg, rel=1e-6)


@pytest.mark.parametrize("seed", range(5))
def test_the_written_out_body_rotation_is_the_vehicles(seed):
    """The controller turns its world force to the body frame by hand (floats, for speed):
    it must be protocol.vehicle.rotation's transpose, roll and pitch included."""
    from firmware_py.control.controller import _to_body

    rng = np.random.default_rng(seed)
    roll, pitch, yaw = rng.uniform(-math.pi, math.pi, 3) * (0.4, 0.4, 1.0)
    w = rng.normal(size=3)
    want = rotation(roll, pitch, yaw).T @ w
    assert np.allclose(_to_body(roll, pitch, yaw, list(w)), want, rtol=0, atol=1e-12)
