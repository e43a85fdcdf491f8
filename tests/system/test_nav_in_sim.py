"""The agent's estimation and control against the sim bridge's own physics and sensors,
in-process: the EKF converges from a 10 m error and tracks the truth, and the
controller with the allocation drives the real dynamics to a goal."""

from __future__ import annotations

import math

import numpy as np
from helpers import small_scenario

from firmware_py.control.allocation import allocate
from firmware_py.control.controller import Controller
from firmware_py.estimation.ekf import NavEkf
from protocol import messages as m
from protocol.scenario import parse_scenario
from sim_bridge.world.physics import Physics
from sim_bridge.world.sensors import SensorSuite

ONE = small_scenario("[[robots]]\nid = 1\nposition_m = [30.0, 30.0, 20.0]\n")
GOALS = [(50.0, 35.0, 30.0), (45.0, 55.0, 15.0), (30.0, 40.0, 25.0)]


def fly(initial_error_m: float, seconds: float = 300.0):
    sc = parse_scenario(ONE)
    ph = Physics(sc, 400.0)
    sensors = SensorSuite(sc, seed=5)
    start = np.array(sc.robots[0].position_m)
    offset = np.array([initial_error_m, 0.0, 0.0])
    ekf = NavEkf(start + offset, 0.0, sigma_position_m=max(initial_error_m, 1.0))
    ctl = Controller(sc.robot_model)
    jets = None
    imu = None
    errors = []
    dt = 0.02
    for k in range(int(seconds / dt)):
        t = k * dt
        goal = GOALS[min(int(t // 100), len(GOALS) - 1)]
        for _, msg in sensors.due(t, ph.position, ph.velocity, ph.attitude, ph.rates, ph.accel):
            if isinstance(msg, m.Imu):
                imu = msg
                ekf.predict(msg)
            elif isinstance(msg, m.Depth):
                ekf.update_depth(msg)
            elif isinstance(msg, m.Fix):
                ekf.update_fix(msg)
        roll, pitch = (imu.attitude_rad[0], imu.attitude_rad[1]) if imu else (0.0, 0.0)
        gyro = imu.gyro_rad_s if imu else (0.0, 0.0, 0.0)
        attitude = (roll, pitch, ekf.yaw)
        force, torque = ctl.update(dt, goal, 0.5, ekf.position, ekf.velocity, attitude, gyro)
        jets = allocate(force, torque, thrust_max=1.0, yaw_limit_rad=math.pi, previous=jets)
        ph.command(0, jets.thrust_n, jets.yaw_rad, jets.pitch_rad)
        ph.advance(dt)
        errors.append((t, float(np.linalg.norm(ekf.position - ph.position[0]))))
    return np.array(errors), ph


def test_ekf_converges_from_10_m_and_tracks_the_noisy_sim():
    err, ph = fly(10.0)
    assert err[0, 1] > 9.0
    late = err[err[:, 0] >= 60.0, 1]
    assert late.max() < 2.0
    rms = float(np.sqrt(np.mean(err[err[:, 0] >= 100.0, 1] ** 2)))
    assert rms < 0.8, rms  # the stated figure: position RMS under 0.8 m after 100 s
    # and the robot, steered on the estimate, reached its last goal
    assert np.linalg.norm(ph.position[0] - GOALS[-1]) < 2.0
