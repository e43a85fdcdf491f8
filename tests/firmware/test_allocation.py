"""Thruster allocation (firmware_py.control.allocation): wrench in, jets out, checked back
through protocol.vehicle.wrench, the one model of the jets shared with the physics."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_py.control.allocation import JetCommand, allocate, setpoints
from protocol.thrusters import ThrusterSetpoint, decode, encode
from protocol.vehicle import JET_RADIUS_M, N_JETS, wrench

T_MAX = 1.0
KW = {"thrust_max": T_MAX, "yaw_limit_rad": math.pi}

angles4 = st.lists(st.floats(-math.pi, math.pi), min_size=N_JETS, max_size=N_JETS)
pitches4 = st.lists(st.floats(-math.pi / 2, math.pi / 2), min_size=N_JETS, max_size=N_JETS)
vec3 = st.lists(st.floats(-20.0, 20.0), min_size=3, max_size=3)


def command(thrust, yaw, pitch) -> JetCommand:
    """A previous command as allocate() would have made it."""
    f, t = wrench(thrust, yaw, pitch)
    return JetCommand(np.asarray(thrust, float), np.asarray(yaw, float),
                      np.asarray(pitch, float), False, f, t)  # fmt: skip


@st.composite
def feasible(draw):
    """A wrench four jets make with at most half thrust each, and maybe a previous command.

    Half thrust makes it feasible for the allocation too: its minimum-norm solution has a
    sum of squared thrusts no larger than these jets' (at most 1), so no jet exceeds 1 N.
    """
    thrust = draw(st.lists(st.floats(0.0, 0.5 * T_MAX), min_size=N_JETS, max_size=N_JETS))
    force, torque = wrench(thrust, draw(angles4), draw(pitches4))
    previous = draw(st.none() | st.builds(command, st.just([0.3] * N_JETS), angles4, pitches4))
    return force, torque, previous


# Less than the CAN thrust resolution (allocation.THRUST_EPS_N): a nozzle does not swing
# round for a horizontal part this small, so the wrench may miss by this much.
DUST = 1e-3


def assert_close(cmd, force, torque):
    """Within 1 %, or the dust."""
    miss_f = np.linalg.norm(cmd.achieved_force - force)
    miss_t = np.linalg.norm(cmd.achieved_torque - torque)
    assert miss_f <= 0.01 * np.linalg.norm(force) + DUST
    assert miss_t <= 0.01 * np.linalg.norm(torque) + DUST * JET_RADIUS_M


def assert_valid(cmd, limit=math.pi):
    for a in (cmd.thrust_n, cmd.yaw_rad, cmd.pitch_rad, cmd.achieved_force, cmd.achieved_torque):
        assert np.isfinite(a).all()
    assert (cmd.thrust_n >= 0.0).all() and (cmd.thrust_n <= T_MAX).all()
    assert (np.abs(cmd.yaw_rad) <= limit + 1e-12).all()
    assert (np.abs(cmd.pitch_rad) <= math.pi / 2 + 1e-12).all()
    f, t = wrench(cmd.thrust_n, cmd.yaw_rad, cmd.pitch_rad)
    np.testing.assert_allclose(cmd.achieved_force, f, atol=1e-12)
    np.testing.assert_allclose(cmd.achieved_torque, t, atol=1e-12)


@settings(max_examples=300, deadline=None)
@given(feasible())
def test_feasible_wrench_is_reproduced_within_one_percent(case):
    force, torque, previous = case
    cmd = allocate(force, torque, previous=previous, **KW)
    assert_valid(cmd)
    assert not cmd.saturated
    assert_close(cmd, force, torque)  # all six axes: roll and pitch too


@settings(max_examples=300, deadline=None)
@given(vec3, st.lists(st.floats(-2.0, 2.0), min_size=3, max_size=3),
       st.floats(math.radians(60), math.pi), st.none() | st.just(0.3),
       angles4, pitches4)  # fmt: skip
def test_any_wrench_stays_within_every_limit(force, torque, limit, prev_thrust, yaw, pitch):
    previous = None if prev_thrust is None else command([prev_thrust] * N_JETS, yaw, pitch)
    cmd = allocate(force, torque, thrust_max=T_MAX, yaw_limit_rad=limit, previous=previous)
    assert_valid(cmd, limit)


def served(got, want):
    """The fraction k in [0, 1] of ``want`` that ``got`` is, asserting it is no other vector
    (but for the dust)."""
    size = float(np.linalg.norm(want))
    if size <= 2 * DUST:
        assert np.linalg.norm(got) <= 3 * DUST
        return 1.0
    k = float(got @ want) / size**2
    np.testing.assert_allclose(got, k * want, atol=DUST)  # same direction, scaled
    assert -DUST / size <= k <= 1 + DUST / size
    return k


@settings(max_examples=200, deadline=None)
@given(vec3, st.floats(-2.0, 2.0))
def test_saturation_serves_depth_and_yaw_first_and_keeps_directions(force, tau_z):
    """Levels (F_z, tau_z) then (F_x, F_y): each scaled as a whole, never turned."""
    cmd = allocate(force, [0.0, 0.0, tau_z], **KW)
    assert_valid(cmd)
    want1 = np.array([force[2], tau_z])
    got1 = np.array([cmd.achieved_force[2], cmd.achieved_torque[2]])
    want2, got2 = np.array(force[:2]), cmd.achieved_force[:2]
    k1, k2 = served(got1, want1), served(got2, want2)
    if k1 < 0.99:  # level 1 not fully served: nothing left for level 2
        np.testing.assert_allclose(got2, 0.0, atol=DUST)
    if k1 < 0.99 or k2 < 0.99:
        assert cmd.saturated


def test_infeasible_example_keeps_depth_and_heading():
    cmd = allocate([5.0, 2.0, 3.0], [0.0, 0.0, 0.1], **KW)
    assert cmd.saturated
    assert cmd.achieved_force[2] == pytest.approx(3.0, rel=1e-6)
    assert cmd.achieved_torque[2] == pytest.approx(0.1, rel=1e-6)
    horizontal = cmd.achieved_force[:2]
    assert horizontal[0] * 2.0 - horizontal[1] * 5.0 == pytest.approx(0.0, abs=1e-9)
    assert 0.5 < np.linalg.norm(horizontal) < np.hypot(5.0, 2.0)
    assert cmd.thrust_n.max() == pytest.approx(T_MAX)


def test_zero_wrench_gives_zero_thrust_and_keeps_the_angles():
    previous = allocate([1.0, 0.5, 0.3], [0.0, 0.0, 0.02], **KW)
    cmd = allocate(np.zeros(3), np.zeros(3), previous=previous, **KW)
    assert (cmd.thrust_n == 0.0).all() and not cmd.saturated
    np.testing.assert_array_equal(cmd.yaw_rad, previous.yaw_rad)
    np.testing.assert_array_equal(cmd.pitch_rad, previous.pitch_rad)
    first = allocate(np.zeros(3), np.zeros(3), **KW)
    assert (first.thrust_n == 0.0).all() and (first.yaw_rad == 0.0).all()


def test_a_tiny_wrench_is_still_made():
    cmd = allocate([0.01, 0.0, 0.0], np.zeros(3), **KW)
    assert_close(cmd, [0.01, 0.0, 0.0], np.zeros(3))
    assert not cmd.saturated


def test_braking_nozzles_stay_on_their_side_of_the_seam():
    """Pushing back with a yaw torque that flips sign: no nozzle swings round through 0."""
    cmd = allocate([-2.0, 0.0, 0.0], [0.0, 0.0, 0.03], **KW)
    for k in range(20):
        tau_z = 0.03 if k % 2 else -0.03
        new = allocate([-2.0, 0.05 * math.sin(k), 0.0], [0.0, 0.0, tau_z], previous=cmd, **KW)
        assert_close(new, [-2.0, 0.05 * math.sin(k), 0.0], [0.0, 0.0, tau_z])
        assert np.abs(new.yaw_rad - cmd.yaw_rad).max() < math.radians(45)
        cmd = new


def test_plumb_jets_keep_their_yaw():
    """Full thrust straight down: no horizontal part, so each nozzle keeps its yaw."""
    previous = allocate([1.0, 1.0, 0.0], np.zeros(3), **KW)
    cmd = allocate([0.0, 0.0, 4.0], np.zeros(3), previous=previous, **KW)
    assert_close(cmd, [0.0, 0.0, 4.0], np.zeros(3))
    np.testing.assert_allclose(cmd.pitch_rad, math.pi / 2)
    np.testing.assert_array_equal(cmd.yaw_rad, previous.yaw_rad)


def test_low_load_bias_keeps_the_nozzles_sideways():
    """Station keeping or diving: small horizontal forces in any direction, each nozzle
    stays near sideways (the jets push against each other), far from the seam."""
    rng = np.random.default_rng(1)
    sideways = np.array([1, 1, -1, -1]) * math.pi / 2
    cmd = None
    for k in range(600):
        direction = rng.normal(size=3)
        force = rng.uniform(0.1, 0.3) * direction / np.linalg.norm(direction)
        force[2] += 2.5 if k >= 300 else 0.0  # then diving: the same under a vertical push
        torque = np.array([0.0, 0.0, rng.uniform(-0.005, 0.005)])
        cmd = allocate(force, torque, previous=cmd, **KW)
        assert_close(cmd, force, torque)
        assert not cmd.saturated
        assert (cmd.thrust_n > 0.0).all()
        assert np.abs(cmd.yaw_rad - sideways).max() < math.radians(60)


def test_yaw_limit_is_a_hard_limit():
    limit = math.radians(90)
    cmd = allocate([-2.0, 0.0, 0.0], np.zeros(3), thrust_max=T_MAX, yaw_limit_rad=limit)
    assert_valid(cmd, limit)
    assert cmd.saturated  # no nozzle may point back
    assert cmd.achieved_force[0] > -1e-9
    ok = allocate([0.5, 1.0, 0.5], [0.0, 0.0, 0.02], thrust_max=T_MAX, yaw_limit_rad=limit)
    assert_valid(ok, limit)
    assert not ok.saturated
    assert_close(ok, [0.5, 1.0, 0.5], [0.0, 0.0, 0.02])


def test_non_finite_or_bad_input_is_refused():
    with pytest.raises(ValueError):
        allocate([math.nan, 0.0, 0.0], np.zeros(3), **KW)
    with pytest.raises(ValueError):
        allocate([0.0, 0.0], np.zeros(3), **KW)
    with pytest.raises(ValueError):
        allocate(np.zeros(3), np.zeros(3), thrust_max=0.0, yaw_limit_rad=math.pi)


@settings(max_examples=100, deadline=None)
@given(vec3, st.integers(0, 10_000), st.booleans())
def test_setpoints_are_records_the_dbc_accepts(force, counter, enable):
    cmd = allocate(force, [0.0, 0.0, 0.05], **KW)
    records = setpoints(cmd, counter, enable)
    assert [r.thruster for r in records] == list(range(N_JETS))
    for i, rec in enumerate(records):
        assert isinstance(rec, ThrusterSetpoint)
        back = decode(encode(rec))
        assert back.counter == counter % 16 and back.enable == enable
        assert back.thrust_n == pytest.approx(cmd.thrust_n[i], abs=1e-3)
        assert back.yaw_deg == pytest.approx(math.degrees(cmd.yaw_rad[i]), abs=0.01)
        assert back.pitch_deg == pytest.approx(math.degrees(cmd.pitch_rad[i]), abs=0.01)


def test_setpoints_clip_into_the_dbc_ranges():
    wild = JetCommand(np.array([12.0, 0.5, 0.0, 1.0]), np.array([math.pi + 1e-9, -4.0, 0.0, 1.0]),
                      np.array([-2.0, 0.0, math.pi / 2 + 1e-9, 0.0]), False,
                      np.zeros(3), np.zeros(3))  # fmt: skip
    records = setpoints(wild, 19, True)
    # (thrust N, yaw deg, pitch deg) per jet: each value out of range lands on the range's end
    assert [(r.thrust_n, r.yaw_deg, r.pitch_deg) for r in records] == [
        (10.0, 180.0, -90.0),  # 12 N; pi + 1e-9 rad; -2 rad = -115 deg
        (0.5, -180.0, 0.0),  # -4 rad = -229 deg
        (0.0, 0.0, 90.0),  # pi / 2 + 1e-9 rad
        (1.0, math.degrees(1.0), 0.0),  # in range: unchanged
    ]
    assert all(r.counter == 19 % 16 and r.enable for r in records)
    for rec in records[:3]:  # the ends of the DBC's ranges: encoded, and exact there
        assert decode(encode(rec)) == rec


@pytest.mark.parametrize("seed", range(5))
def test_the_written_out_wrench_is_the_vehicles(seed):
    """allocate() computes the wrench it made on floats, by hand: it must be
    protocol.vehicle.wrench's, for any thrusts and angles."""
    from firmware_py.control.allocation import _wrench

    rng = np.random.default_rng(seed)
    thrust = rng.uniform(0.0, 2.0, 4)
    yaw, pitch = rng.uniform(-math.pi, math.pi, 4), rng.uniform(-math.pi / 2, math.pi / 2, 4)
    force, torque = _wrench(thrust.tolist(), yaw.tolist(), pitch.tolist())
    want_force, want_torque = wrench(thrust, yaw, pitch)
    assert np.allclose(force, want_force, rtol=0, atol=1e-12)
    assert np.allclose(torque, want_torque, rtol=0, atol=1e-12)
