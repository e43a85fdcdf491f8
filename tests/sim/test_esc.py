import math
from collections import Counter

import can
import numpy as np
import pytest

from protocol.scenario.schema import RobotModel
from protocol.thrusters import (
    ESC_HEARTBEAT_ID,
    SETPOINT_IDS,
    SETPOINT_TIMEOUT_S,
    EscFault,
    EscHeartbeat,
    EscState,
    EscStatus,
    FcHeartbeat,
    FcState,
    ThrusterSetpoint,
    decode,
    encode,
)
from sim_bridge.world.esc import HOMING_S, EscEmulator

MODEL = RobotModel()
T0 = 1.0  # after homing


def sp(j, thrust=0.5, counter=0, enable=True, yaw=10.0, pitch=-5.0):
    return encode(ThrusterSetpoint(j, thrust, yaw, pitch, counter, enable))


def homed_esc():
    esc = EscEmulator(MODEL, now=0.0)
    esc.step(0.0, HOMING_S)
    assert esc.state() is EscState.STANDBY
    return esc


@pytest.mark.parametrize("hz", [50.0, 400.0])
def test_zeroes_200ms_after_last_fresh_setpoint_within_one_tick(hz):
    esc = homed_esc()
    dt = 1.0 / hz
    counter = 0
    k = 0
    while k * dt < 0.5:  # fresh set-points at 50 Hz for 0.5 s, ticks at hz
        t = T0 + k * dt
        if k % round(hz / 50) == 0:
            for j in range(4):
                esc.receive(t, sp(j, counter=counter % 16))
            last_fresh = t
            counter += 1
        esc.step(t, dt)
        k += 1
    assert esc.state() is EscState.ARMED
    assert esc.thrust_n == pytest.approx(0.5, abs=0.01)
    zeroed_at = None
    while zeroed_at is None:
        t = T0 + k * dt
        esc.step(t, dt)
        if esc.fault[0] & EscFault.COMMAND_TIMEOUT:
            zeroed_at = t + dt  # the step's end
        else:
            assert esc.armed(0)
        k += 1
    deadline = last_fresh + SETPOINT_TIMEOUT_S
    assert deadline - 1e-9 <= zeroed_at < deadline + dt
    assert esc.timeouts == 4 and esc.state() is EscState.STANDBY
    assert not any(esc.armed(j) for j in range(4))
    assert np.all(esc.yaw_rad == 0) and np.all(esc.pitch_rad == 0)
    before = esc.thrust_n.copy()
    for _ in range(round(hz)):  # spins down
        t = T0 + k * dt
        esc.step(t, dt)
        k += 1
    assert np.all(esc.thrust_n < 0.01 * before)
    status = [decode(m) for m in esc.due(t) if m.arbitration_id != ESC_HEARTBEAT_ID]
    assert all(s.fault & EscFault.COMMAND_TIMEOUT for s in status)
    assert all(s.state is EscState.STANDBY for s in status)


def test_fresh_setpoint_rearms_and_clears_the_timeout():
    esc = homed_esc()
    esc.receive(T0, sp(2, counter=3))
    esc.step(T0, 0.02)
    esc.step(T0 + 0.3, 0.02)
    assert esc.fault[2] == EscFault.COMMAND_TIMEOUT and not esc.armed(2)
    esc.receive(T0 + 0.32, sp(2, counter=4, thrust=0.8))
    esc.step(T0 + 0.32, 0.02)
    assert esc.fault[2] == EscFault(0) and esc.armed(2) and esc.state() is EscState.ARMED
    assert esc.thrust_n[2] > 0
    assert esc.yaw_rad[2] == pytest.approx(math.radians(10.0))
    assert esc.pitch_rad[2] == pytest.approx(math.radians(-5.0))


def test_stale_counter_does_not_refresh_the_timeout():
    esc = homed_esc()
    esc.receive(T0, sp(0, counter=7, thrust=0.4))
    t = T0
    while t < T0 + 0.19:
        esc.step(t, 0.02)
        t += 0.02
        esc.receive(t, sp(0, counter=7, thrust=0.9))  # repeated counter: stale
    assert esc.stale == 10 and esc.fresh == 1
    esc.step(T0 + SETPOINT_TIMEOUT_S, 0.02)
    assert esc.fault[0] & EscFault.COMMAND_TIMEOUT and esc.timeouts == 1


def test_stale_setpoint_content_is_ignored():
    esc = homed_esc()
    esc.receive(T0, sp(1, counter=1, thrust=0.2))
    esc.receive(T0 + 0.02, sp(1, counter=1, thrust=0.9))
    for k in range(8):
        esc.step(T0 + k * 0.02, 0.02)
    assert esc.thrust_n[1] < 0.2 + 1e-9


@pytest.mark.parametrize("hz", [50.0, 400.0])
def test_thrust_lag_reaches_63_percent_at_one_time_constant(hz):
    esc = homed_esc()
    dt = 1.0 / hz
    tau = MODEL.motor_time_constant_s
    esc.receive(T0, sp(0, thrust=1.0, counter=1))
    n = round(tau / dt)
    for k in range(n):
        esc.step(T0 + k * dt, dt)
    assert esc.thrust_n[0] == pytest.approx(1 - math.exp(-1), abs=1e-6)


def test_enable_false_commands_zero_and_limits_apply():
    esc = homed_esc()
    esc.receive(T0, sp(0, thrust=0.8, counter=1, enable=False))
    esc.receive(T0, sp(1, thrust=9.0, counter=1, yaw=170.0))  # above thrust_max_n = 1 N
    model = RobotModel(nozzle_yaw_limit_deg=30.0)
    limited = EscEmulator(model, now=0.0)
    limited.step(0.0, HOMING_S)
    limited.receive(T0, sp(1, counter=1, yaw=170.0))
    for k in range(76):  # 0.19 s, before the timeout
        esc.step(T0 + k * 0.0025, 0.0025)
    limited.step(T0, 0.0025)
    assert esc.thrust_n[0] == 0 and esc.yaw_rad[0] == 0 and not esc.armed(0)
    tau = MODEL.motor_time_constant_s
    assert esc.thrust_n[1] == pytest.approx(MODEL.thrust_max_n * (1 - math.exp(-0.19 / tau)))
    assert esc.yaw_rad[1] == pytest.approx(math.radians(170.0))
    assert limited.yaw_rad[1] == pytest.approx(math.radians(30.0))


def test_init_holds_output_at_rest_then_standby():
    esc = EscEmulator(MODEL, now=10.0)
    assert esc.state() is EscState.INIT
    esc.receive(10.0, sp(0, counter=1))
    esc.step(10.0, 0.02)
    assert esc.state() is EscState.INIT and esc.thrust_n[0] == 0
    hb = decode(esc.due(10.0)[-1])
    assert isinstance(hb, EscHeartbeat) and hb.state is EscState.INIT
    esc.receive(10.0 + HOMING_S, sp(0, counter=2))
    esc.step(10.0 + HOMING_S, 0.02)
    assert esc.state() is EscState.ARMED and esc.thrust_n[0] > 0


def _bad_frames():
    good = sp(0, counter=1)
    return {
        "unknown_id": can.Message(arbitration_id=0x7FF, is_extended_id=False, data=bytes(8)),
        "length": can.Message(arbitration_id=SETPOINT_IDS[0], is_extended_id=False, data=b"\0"),
        "range": can.Message(
            arbitration_id=SETPOINT_IDS[0], is_extended_id=False, data=b"\xff\xff" + bytes(6)
        ),
        "extended": can.Message(arbitration_id=SETPOINT_IDS[0], data=good.data),
        "remote": can.Message(
            arbitration_id=SETPOINT_IDS[0], is_extended_id=False, is_remote_frame=True, dlc=8
        ),
        "error_frame": can.Message(is_error_frame=True, is_extended_id=False),
    }


def test_bad_frames_are_counted_by_reason_never_raised():
    esc = homed_esc()
    for reason, msg in _bad_frames().items():
        esc.receive(T0, msg)
        esc.receive(T0, msg)
        assert esc.bad[reason] == 2, reason
    assert esc.frames == 12 and esc.fresh == 0 and not esc.armed(0)
    esc.receive(T0, encode(FcHeartbeat(0, FcState.ARMED)))
    esc.receive(T0, encode(EscHeartbeat(0, EscState.STANDBY, 12.0)))  # another ESC's
    assert esc.fc_heartbeats == 1 and esc.ignored == 1
    counters = esc.counters()
    assert counters["frames"] == 14 and counters["bad_range"] == 2


@pytest.mark.parametrize("hz", [50.0, 400.0])
def test_status_20hz_and_heartbeat_1hz_without_commands(hz):
    esc = EscEmulator(MODEL, now=0.0)
    dt = 1.0 / hz
    counts = Counter()
    records = []
    for k in range(round(10 * hz)):  # 10 s, due times in [0, 10)
        t = k * dt
        for msg in esc.due(t):
            rec = decode(msg)  # everything due emits decodes
            records.append(rec)
            counts[type(rec), getattr(rec, "thruster", None)] += 1
        esc.step(t, dt)
    for j in range(4):
        assert counts[EscStatus, j] == 200
    assert counts[EscHeartbeat, None] == 10
    beats = [r for r in records if isinstance(r, EscHeartbeat)]
    assert [b.counter for b in beats] == list(range(10))
    assert beats[0].state is EscState.INIT and beats[-1].state is EscState.STANDBY
    assert all(12.0 < b.bus_voltage_v <= 12.6 for b in beats)


def test_telemetry_under_load_decodes_and_is_plausible():
    esc = homed_esc()
    t, dt = T0, 0.02
    for counter in range(round(120 / dt)):  # two minutes at full thrust on jet 3
        esc.receive(t, sp(3, thrust=1.0, counter=counter % 16))
        esc.step(t, dt)
        t += dt
        for msg in esc.due(t):
            decode(msg)
    status = {r.thruster: r for r in map(decode, esc.due(t + 0.05)) if isinstance(r, EscStatus)}
    hot, idle = status[3], status[0]
    assert hot.state is EscState.ARMED and idle.state is EscState.STANDBY
    assert hot.rpm > 10000 and idle.rpm == 0
    assert hot.current_a > 2.0 and idle.current_a < 0.2
    assert hot.temperature_c > idle.temperature_c + 20
    assert hot.fault == EscFault(0)
