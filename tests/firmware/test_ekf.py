"""The navigation EKF against a small truth simulator written here.

The robot follows a smooth 3D path (sums of sines: a circle at 0.4 m/s with wobbles, yaw
turning, roll and pitch rocking by a few degrees). Its IMU (100 Hz), depth (10 Hz) and
fixes (0.2 Hz, delivered ``delay`` seconds after they were measured) are made from the
truth with the scenario's default noise (``protocol.scenario.schema.Sensors``).
``bench/bench_ekf.py`` runs the same simulator.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterable

import msgspec
import numpy as np
import pytest

from firmware_py.estimation import EkfHealth, NavEkf
from protocol.messages import Depth, Fix, Imu
from protocol.vehicle import rotation

G = np.array([0.0, 0.0, 9.80665])
IMU_HZ, DEPTH_HZ, FIX_HZ = 100.0, 10.0, 0.2
ACCEL_SD, GYRO_SD, ATT_SD, DEPTH_SD, FIX_SD = 0.02, 0.002, math.radians(0.5), 0.02, 0.5

# each axis: offset, rate (per s), then (amplitude, angular frequency, phase) terms
PATH = {
    "x": (50.0, 0.0, [(20.0, 0.02, 0.0), (0.5, 0.2, 0.3)]),  # a circle at 0.4 m/s, wobbling
    "y": (50.0, 0.0, [(20.0, 0.02, math.pi / 2), (0.5, 0.17, 2.0)]),
    "z": (20.0, 0.0, [(4.0, 0.015, 0.0), (0.5, 0.1, 1.0)]),
    "roll": (0.0, 0.0, [(0.05, 0.3, 0.0)]),
    "pitch": (0.0, 0.0, [(0.04, 0.23, 0.5)]),
    "yaw": (1.0, 0.03, [(0.8, 0.07, 0.0)]),
}


def _axis(name: str, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Value and first two derivatives of one PATH axis at times t."""
    c, rate, terms = PATH[name]
    v, d1, d2 = c + rate * t, np.full_like(t, rate), np.zeros_like(t)
    for a, w, ph in terms:
        s, co = np.sin(w * t + ph), np.cos(w * t + ph)
        v, d1, d2 = v + a * s, d1 + a * w * co, d2 - a * w * w * s
    return v, d1, d2


def truth_position(t: Iterable[float] | float) -> np.ndarray:
    t = np.atleast_1d(np.asarray(t, dtype=np.float64))
    return np.stack([_axis(a, t)[0] for a in "xyz"], -1)


def simulate(
    duration: float,
    *,
    seed: int = 1,
    delay: float = 0.1,
    accel_bias: float = 0.0,
    no_fixes: tuple[float, float] = (math.inf, math.inf),
) -> list:
    """Every message of a run, in delivery order. Fixes are not measured in ``no_fixes``."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration, 1.0 / IMU_HZ)
    pos = np.stack([_axis(a, t) for a in "xyz"], -1)  # (3 derivatives, n, 3)
    (roll, droll, _), (pitch, dpitch, _), (yaw, dyaw, _) = (
        _axis(a, t) for a in ("roll", "pitch", "yaw")
    )
    rot = rotation(roll, pitch, yaw)
    f = np.einsum("nji,nj->ni", rot, pos[2] - G)  # specific force, R^T (a - g)
    cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    rates = np.stack(
        [droll - sp * dyaw, cr * dpitch + sr * cp * dyaw, -sr * dpitch + cr * cp * dyaw], -1
    )
    n = (len(t), 3)
    accel = f + accel_bias + rng.normal(0.0, ACCEL_SD, n)
    gyro = rates + rng.normal(0.0, GYRO_SD, n)
    att = np.stack([roll, pitch, yaw], -1) + rng.normal(0.0, ATT_SD, n)
    msgs: list = [
        (ti, Imu(ti, tuple(a), tuple(g), tuple(r)))
        for ti, a, g, r in zip(t.tolist(), accel.tolist(), gyro.tolist(), att.tolist(), strict=True)
    ]
    td = np.arange(0.005, duration, 1.0 / DEPTH_HZ)
    zd = truth_position(td)[:, 2] + rng.normal(0.0, DEPTH_SD, td.size)
    msgs += [(ti, Depth(ti, z)) for ti, z in zip(td.tolist(), zd.tolist(), strict=True)]
    tf = np.arange(2.5, duration, 1.0 / FIX_HZ)
    tf = tf[(tf < no_fixes[0]) | (tf >= no_fixes[1])]
    pf = truth_position(tf) + rng.normal(0.0, FIX_SD, (tf.size, 3))
    msgs += [
        (ti + delay, Fix(ti + delay, ti, tuple(p), FIX_SD))
        for ti, p in zip(tf.tolist(), pf.tolist(), strict=True)
    ]
    msgs.sort(key=lambda m: m[0])  # stable: at equal times the IMU comes first
    return [m for _, m in msgs]


def feed(ekf: NavEkf, msg: object) -> None:
    if isinstance(msg, Imu):
        ekf.predict(msg)
    elif isinstance(msg, Depth):
        ekf.update_depth(msg)
    else:
        ekf.update_fix(msg)


def run(ekf: NavEkf, msgs: list, health: EkfHealth | None = None) -> np.ndarray:
    """Feed every message; rows (t, position error, healthy) once a second of the estimate."""
    rows, next_t = [], 0.0
    for msg in msgs:
        feed(ekf, msg)
        if ekf.t is not None and ekf.t >= next_t:
            err = float(np.linalg.norm(ekf.position - truth_position(ekf.t)[0]))
            ok = health.update(ekf.t, ekf) if health else True
            rows.append((ekf.t, err, ok))
            next_t += 1.0
    return np.array(rows)


def rms(rows: np.ndarray, since: float) -> float:
    return float(np.sqrt(np.mean(rows[rows[:, 0] >= since, 1] ** 2)))


def start(**kw) -> NavEkf:
    """A filter started 10 m (6, -8, 0) off the truth with yaw 0.3 rad off."""
    return NavEkf(truth_position(0.0)[0] + [6.0, -8.0, 0.0], PATH["yaw"][0] + 0.3, **kw)


def as_if_current(msgs: list) -> list:
    """The same run for a filter that takes every fix as measured when it arrives."""
    return [msgspec.structs.replace(m, t_measured=m.t) if isinstance(m, Fix) else m for m in msgs]


@pytest.fixture(scope="module")
def warm() -> tuple[NavEkf, list]:
    """A filter after 60 s of a run, and the run's remaining messages."""
    msgs = simulate(90.0)
    ekf, k = start(), 0
    while ekf.t is None or ekf.t < 60.0:
        feed(ekf, msgs[k])
        k += 1
    return ekf, msgs[k:]


def yaw_error(ekf: NavEkf) -> float:
    e = ekf.yaw - _axis("yaw", np.array([ekf.t]))[0][0]
    return abs((e + math.pi) % (2.0 * math.pi) - math.pi)


def test_converges_from_10_m_and_tracks():
    ekf = start()
    rows = run(ekf, simulate(200.0))
    assert rows[0, 1] == pytest.approx(10.0)
    assert np.all(rows[(rows[:, 0] >= 50.0) & (rows[:, 0] <= 60.0), 1] < 1.5)
    assert rms(rows, 100.0) < 0.8  # 0.65 m; the fixes' own error is 0.87 m (0.5 m per axis)
    assert yaw_error(ekf) < math.radians(1.0)  # from 0.3 rad off


def test_covariance_is_honest():
    ekf, err2, var = start(), [], []
    for msg in simulate(200.0):
        feed(ekf, msg)
        if isinstance(msg, Fix) and msg.t > 100.0:  # sample 10 s after each fix too
            err2.append(np.sum((ekf.position - truth_position(ekf.t)[0]) ** 2))
            var.append(np.sum(ekf.position_sd**2))
    assert 0.5 < math.sqrt(np.mean(err2) / np.mean(var)) < 1.5


def test_history_replay_equals_an_undelayed_filter():
    """Once a 2 s late fix is in, the estimate is the one of a filter that had it at once."""
    late, prompt = start(), start()
    msgs_late, msgs_prompt = simulate(60.0, delay=2.0), simulate(60.0, delay=0.0)
    at = {}
    for ekf, msgs in ((late, msgs_late), (prompt, msgs_prompt)):
        for msg in msgs:
            feed(ekf, msg)
            if isinstance(msg, Imu) and round(msg.t, 2) in (20.0, 45.0):
                at.setdefault(round(msg.t, 2), []).append(ekf.position)
    for a, b in at.values():  # 20 and 45 s: fixes measured at 17.5 and 42.5 are in by then
        np.testing.assert_allclose(a, b, atol=1e-9)
    assert late.accepted["fix"] == prompt.accepted["fix"] == 12


def test_handling_the_delay_beats_taking_fixes_as_current():
    msgs = simulate(300.0, delay=2.0)
    with_history = rms(run(start(), msgs), 60.0)
    naive = rms(run(start(), as_if_current(msgs)), 60.0)
    # 0.64 m against 1.12 m: a 2 s delay at 0.4 m/s puts the naive fixes 0.8 m behind
    assert with_history < 0.8 * naive
    assert with_history < 0.9


def test_accelerometer_bias_is_estimated():
    msgs = simulate(150.0, accel_bias=0.05)
    ekf = start()
    rows = run(ekf, msgs)
    assert rms(rows, 75.0) < 0.8
    assert ekf.rejected["fix"] == 0
    frozen = start(sigma_accel_bias_m_s2=1e-6, accel_bias_walk_m_s2=0.0)
    assert rms(run(frozen, msgs), 75.0) > 5.0  # without the states the filter is lost


def test_gate_rejects_an_outlier_fix_and_counts_it(warm):
    ekf, rest = copy.deepcopy(warm[0]), warm[1]
    t, before = ekf.t, ekf.position
    off = tuple(truth_position(t)[0] + [50.0, 0.0, 0.0])
    ekf.update_fix(Fix(t + 0.1, t, off, 0.5))
    assert ekf.rejected["fix"] == 1 and ekf.rejected_in_a_row["fix"] == 1
    np.testing.assert_array_equal(ekf.position, before)
    accepted = ekf.accepted["fix"]
    for msg in rest:
        feed(ekf, msg)
    assert ekf.accepted["fix"] > accepted and ekf.rejected_in_a_row["fix"] == 0


def test_gate_rejects_a_yaw_jump(warm):
    ekf = copy.deepcopy(warm[0])
    rest = [
        msgspec.structs.replace(m, attitude_rad=(*m.attitude_rad[:2], m.attitude_rad[2] + 1.0))
        if isinstance(m, Imu) and 62.0 <= m.t < 62.5
        else m
        for m in warm[1]
    ]
    run(ekf, rest)
    assert ekf.rejected["yaw"] == 5  # 0.5 s of yaw updates at 10 Hz
    assert yaw_error(ekf) < math.radians(1.0)


def test_fix_older_than_the_history_is_dropped(warm):
    ekf = copy.deepcopy(warm[0])
    t, before = ekf.t, ekf.position
    p = tuple(truth_position(t - 11.0)[0])
    ekf.update_fix(Fix(t, t - 11.0, p, 0.5))  # the history holds 10 s
    assert ekf.late_dropped == 1
    np.testing.assert_array_equal(ekf.position, before)
    accepted = ekf.accepted["fix"]
    ekf.update_fix(Fix(t, t - 9.0, tuple(truth_position(t - 9.0)[0]), 0.5))
    assert ekf.accepted["fix"] == accepted + 1 and ekf.late_dropped == 1


def test_bad_messages_are_counted_and_ignored(warm):
    ekf = copy.deepcopy(warm[0])
    t, nan = ekf.t, math.nan
    before, cov = ekf.position, ekf.covariance
    ekf.predict(Imu(t + 0.01, (nan, 0.0, -9.8), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
    ekf.predict(Imu(t + 0.01, (0.0, 0.0, -9.8), (0.0, 0.0), (0.0, 0.0, 0.0)))  # short
    ekf.predict(Imu(t - 0.5, (0.0, 0.0, -9.8), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))  # old
    ekf.update_depth(Depth(t, nan))
    ekf.update_depth(Depth(nan, 20.0))
    ekf.update_fix(Fix(t, t, (nan, 50.0, 20.0), 0.5))
    ekf.update_fix(Fix(t, t, (50.0, 50.0, 20.0), 0.0))  # no sd
    ekf.update_fix(Fix(t + 5.0, t + 5.0, (50.0, 50.0, 20.0), 0.5))  # from the future
    assert ekf.invalid == {"imu": 3, "depth": 2, "fix": 3}
    np.testing.assert_array_equal(ekf.position, before)
    np.testing.assert_array_equal(ekf.covariance, cov)
    rows = run(ekf, warm[1])  # and it carries on
    assert np.all(rows[:, 1] < 1.5)


def test_imu_outage_restarts_the_time_base(warm):
    ekf = copy.deepcopy(warm[0])
    sd = ekf.position_sd
    rest = [m for m in warm[1] if not (isinstance(m, Imu) and 65.0 < m.t < 68.0)]
    rows = run(ekf, rest)
    assert ekf.restarts == 1 and ekf.invalid["imu"] == 0
    # the robot turned 4.6 degrees unseen: the compass was refused to the end of the run
    # (220 in a row) until it was reset to; the position pays 0.7 % of rms for that reset
    assert ekf.rejected_in_a_row["yaw"] == 0 and yaw_error(ekf) < math.radians(0.5)
    assert np.all(rows[:, 1] < 2.5) and rms(rows, 75.0) < 1.05
    assert np.all(np.isfinite(ekf.covariance)) and np.all(ekf.position_sd < 2.0 * sd + 0.1)


def test_health_goes_bad_without_fixes_and_recovers():
    health = EkfHealth()
    rows = run(start(), simulate(400.0, no_fixes=(100.0, 250.0)), health)
    t, ok = rows[:, 0], rows[:, 2].astype(bool)
    assert not ok[0]  # 10 m at the start: no fix yet
    assert ok[(t > 10.0) & (t < 100.0)].all()
    bad = t[~ok & (t > 100.0)]
    assert 100.0 < bad.min() < 245.0 and bad.max() < 255.0  # the first fix back is at 252.5
    assert ok[t > 255.0].all()
    assert health.reason is None and health.unhealthy_for_s(400.0) == 0.0


def test_health_reports_time_unhealthy_and_rejections_in_a_row(warm):
    ekf, health = copy.deepcopy(warm[0]), EkfHealth(max_rejected_in_a_row=3)
    t = ekf.t
    assert health.update(t, ekf) and health.last_healthy_t == t
    off = tuple(truth_position(t)[0] + [0.0, 40.0, 0.0])
    for k in range(3):
        ekf.update_fix(Fix(t, t, off, 0.5))
        health.update(t + k, ekf)
    assert health.reason == "fix rejected 3 in a row"
    assert health.last_healthy_t == t + 1 and health.unhealthy_for_s(t + 4.5) == 2.5


def test_a_filter_walked_off_resets_to_the_fixes_instead_of_refusing_them_for_ever():
    from firmware_py.estimation.ekf import RESET_AFTER, NavEkf
    from protocol.messages import Fix, Imu

    # overconfident and 30 m wrong: what a knock or a long outage can leave behind
    ekf = NavEkf((30.0, 0.0, 10.0), 0.0, sigma_position_m=0.5)
    t = 0.0
    for k in range(int(30 / 0.01)):
        t = k * 0.01
        ekf.predict(Imu(t, (0.0, 0.0, -9.80665), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
        if k % 500 == 250:  # a fix every 5 s, at the truth (0, 0, 10)
            ekf.update_fix(Fix(t, t, (0.0, 0.0, 10.0), 0.5))
    assert ekf.rejected["fix"] >= RESET_AFTER["fix"]
    assert ekf.resets["fix"] >= 1
    assert np.linalg.norm(ekf.position - (0.0, 0.0, 10.0)) < 1.5


@pytest.mark.parametrize("outage_s", [0.0, 3.0])
def test_a_compass_refused_in_a_row_is_reset_to_after_a_turn_the_filter_did_not_see(outage_s):
    """Found by tests/system/test_failsafe_rules.py: a robot that turned while its IMU was
    silent had its compass refused for ever, and the EKF failsafe never cleared."""
    from firmware_py.estimation.ekf import RESET_AFTER

    ekf = NavEkf((50.0, 50.0, 20.0), 0.0)
    g = (0.0, 0.0, -9.80665)
    t = 0.0
    for k in range(2000):  # 20 s at rest, pointing at 0
        t = k * 0.01
        ekf.predict(Imu(t, g, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
    t0 = t + outage_s
    for k in range(1, 401):  # 4 s after it, pointing at 90 degrees, never seen turning
        ekf.predict(Imu(t0 + k * 0.01, g, (0.0, 0.0, 0.0), (0.0, 0.0, math.pi / 2)))
    assert ekf.resets["yaw"] == 1 and ekf.rejected["yaw"] == RESET_AFTER["yaw"]
    assert ekf.rejected_in_a_row["yaw"] == 0  # taken since, as a normal reading
    assert abs(ekf.yaw - math.pi / 2) < math.radians(2.0)
