"""The thruster CAN message set (protocol/thrusters.dbc) and its codec."""

import dataclasses
import random
import subprocess
import sys

import can
import cantools
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.thrusters import (
    CYCLE_S,
    DBC_PATH,
    ESC_HEARTBEAT_ID,
    FC_HEARTBEAT_ID,
    NUM_THRUSTERS,
    SETPOINT_IDS,
    SETPOINT_TIMEOUT_S,
    STATUS_IDS,
    CanFrameError,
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

DB = cantools.database.load_file(DBC_PATH)
ALL_IDS = {*SETPOINT_IDS, *STATUS_IDS, ESC_HEARTBEAT_ID, FC_HEARTBEAT_ID}


def _floats(lo, hi):
    return st.floats(lo, hi, allow_nan=False)


_THRUSTER = st.integers(0, NUM_THRUSTERS - 1)
# The ranges the brief asks for; a DBC narrower than these fails the round trip.
RECORDS = {
    ThrusterSetpoint: st.builds(
        ThrusterSetpoint,
        _THRUSTER,
        _floats(0, 10),
        _floats(-180, 180),
        _floats(-90, 90),
        st.integers(0, 15),
        st.booleans(),
    ),
    EscStatus: st.builds(
        EscStatus,
        _THRUSTER,
        st.integers(0, 30000),
        _floats(0, 50),
        _floats(-40, 150),
        st.integers(0, 63).map(EscFault),
        st.sampled_from(EscState),
    ),
    EscHeartbeat: st.builds(
        EscHeartbeat, st.integers(0, 255), st.sampled_from(EscState), _floats(0, 30)
    ),
    FcHeartbeat: st.builds(FcHeartbeat, st.integers(0, 255), st.sampled_from(FcState)),
}
RESOLUTION = {
    "thrust_n": 0.001,
    "yaw_deg": 0.01,
    "pitch_deg": 0.01,
    "current_a": 0.01,
    "temperature_c": 1,
    "bus_voltage_v": 0.01,
}


def _frame(arbitration_id, data, **flags):
    return can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False, **flags)


@pytest.mark.parametrize("cls", RECORDS, ids=lambda c: c.__name__)
@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_round_trip_within_resolution(cls, data):
    record = data.draw(RECORDS[cls])
    msg = encode(record)
    assert not msg.is_extended_id and len(msg.data) == 8
    back = decode(msg)
    assert type(back) is cls
    for field in dataclasses.fields(cls):
        want, got = getattr(record, field.name), getattr(back, field.name)
        if field.name in RESOLUTION:
            assert abs(got - want) <= RESOLUTION[field.name] / 2 + 1e-9, field.name
        else:
            assert got == want and type(got) is type(want), field.name


@pytest.mark.parametrize(
    "record",
    [
        ThrusterSetpoint(0, 0.0, -180.0, -90.0, 0, False),
        ThrusterSetpoint(3, 10.0, 180.0, 90.0, 15, True),
        EscStatus(0, 0, 0.0, -40.0, EscFault(0), EscState.INIT),
        EscStatus(3, 30000, 50.0, 150.0, EscFault(63), EscState.FAULT),
        EscHeartbeat(0, EscState.INIT, 0.0),
        EscHeartbeat(255, EscState.FAULT, 30.0),
        FcHeartbeat(255, FcState.FAILSAFE),
    ],
)
def test_range_ends_round_trip_exactly(record):
    assert decode(encode(record)) == record


def test_ids_priorities_and_cycle_times():
    assert SETPOINT_IDS == (0x110, 0x111, 0x112, 0x113)
    assert STATUS_IDS == (0x120, 0x121, 0x122, 0x123)
    assert (ESC_HEARTBEAT_ID, FC_HEARTBEAT_ID) == (0x130, 0x131)
    assert {m.frame_id for m in DB.messages} == ALL_IDS  # the codec covers every DBC message
    assert max(SETPOINT_IDS) < min(STATUS_IDS) < ESC_HEARTBEAT_ID  # set-points win arbitration
    assert dict(CYCLE_S) == {
        ThrusterSetpoint: 0.02,
        EscStatus: 0.05,
        EscHeartbeat: 1.0,
        FcHeartbeat: 1.0,
    }
    assert SETPOINT_TIMEOUT_S == 0.2
    assert DB.buses[0].baudrate == 1_000_000


def test_enums_match_dbc_value_tables():
    for frame_id, enum in [(STATUS_IDS[0], EscState), (ESC_HEARTBEAT_ID, EscState)]:
        choices = DB.get_message_by_frame_id(frame_id).get_signal_by_name("State").choices
        assert {k: str(v) for k, v in choices.items()} == {m.value: m.name for m in enum}
    choices = DB.get_message_by_frame_id(FC_HEARTBEAT_ID).get_signal_by_name("State").choices
    assert {k: str(v) for k, v in choices.items()} == {m.value: m.name for m in FcState}
    fault = DB.get_message_by_frame_id(STATUS_IDS[0]).get_signal_by_name("Fault")
    assert fault.maximum == sum(EscFault)


def test_every_message_and_signal_is_commented():
    for msg in DB.messages:
        assert msg.comment and msg.cycle_time and msg.senders, msg.name
        for sig in msg.signals:
            assert sig.comment and sig.receivers, f"{msg.name}.{sig.name}"
            assert sig.minimum is not None and sig.maximum is not None, f"{msg.name}.{sig.name}"


@pytest.mark.parametrize(
    ("record", "signal"),
    [
        (ThrusterSetpoint(0, 10.01, 0, 0, 0, True), "Thrust"),
        (ThrusterSetpoint(1, -0.01, 0, 0, 0, True), "Thrust"),
        (ThrusterSetpoint(1, 1, 180.5, 0, 0, True), "NozzleYaw"),
        (ThrusterSetpoint(2, 1, 0, -91, 0, True), "NozzlePitch"),
        (ThrusterSetpoint(3, float("nan"), 0, 0, 0, True), "Thrust"),
        (ThrusterSetpoint(3, 1, 0, 0, 16, True), "Counter"),
        (EscStatus(0, 30001, 0, 20, EscFault(0), EscState.INIT), "Rpm"),
        (EscStatus(0, 0, 0, -41, EscFault(0), EscState.INIT), "Temperature"),
        (EscStatus(0, 0, 0, 20, EscFault(64), EscState.INIT), "Fault"),
        (EscHeartbeat(256, EscState.INIT, 12), "Counter"),
        (EscHeartbeat(0, 4, 12), "State"),
        (FcHeartbeat(0, 9), "State"),
    ],
)
def test_encode_out_of_range_names_the_signal(record, signal):
    with pytest.raises(ValueError, match=signal):
        encode(record)


def test_encode_bad_thruster_index():
    # the message protocol/README.md documents
    with pytest.raises(ValueError, match=r"^thruster must be 0\.\.3, got 4$"):
        encode(ThrusterSetpoint(NUM_THRUSTERS, 1, 0, 0, 0, True))
    with pytest.raises(TypeError, match="not a thruster-bus record: int"):
        encode(3)


def test_candump_log_decodes_with_cantools_cli(tmp_path):
    records = [
        ThrusterSetpoint(1, 2.5, -45.5, 12.25, 7, True),
        ThrusterSetpoint(3, 0.0, 179.99, -90.0, 0, False),
        EscStatus(
            2, 12345, 3.21, 41, EscFault.COMMAND_TIMEOUT | EscFault.UNDERVOLTAGE, EscState.FAULT
        ),
        EscHeartbeat(9, EscState.ARMED, 16.8),
    ]
    path = tmp_path / "bus.log"
    with can.Logger(path) as log:  # a .log file is candump -l format
        assert isinstance(log, can.CanutilsLogWriter)
        for i, record in enumerate(records):
            msg = encode(record)
            msg.timestamp = 1_700_000_000 + 0.02 * i
            log(msg)
    out = subprocess.run(
        [sys.executable, "-m", "cantools", "decode", "--single-line", str(DBC_PATH)],
        input=path.read_text(),
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
    ).stdout
    for text in [
        "ThrusterSetpoint1(Thrust: 2.5 N, NozzleYaw: -45.5 deg, NozzlePitch: 12.25 deg, "
        "Counter: 7, Enable: 1)",
        "ThrusterSetpoint3(Thrust: 0.0 N, NozzleYaw: 179.99 deg, NozzlePitch: -90.0 deg, "
        "Counter: 0, Enable: 0)",
        "EscStatus2(Rpm: 12345 rpm, Current: 3.21 A, Temperature: 41 degC, Fault: 33, "
        "State: FAULT)",
        "EscHeartbeat(Counter: 9, State: ARMED, BusVoltage: 16.8 V)",
    ]:
        assert text in out


def test_cantools_dump_works():
    out = subprocess.run(
        [sys.executable, "-m", "cantools", "dump", str(DBC_PATH)],
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
    ).stdout
    for msg in DB.messages:
        assert msg.name in out


VALID = encode(ThrusterSetpoint(0, 1.0, 0.0, 0.0, 1, True)).data


@pytest.mark.parametrize(
    ("msg", "reason"),
    [
        (_frame(0x100, VALID), "unknown_id"),
        (_frame(0x7FF, b""), "unknown_id"),
        (_frame(SETPOINT_IDS[0], VALID[:7]), "length"),
        (_frame(STATUS_IDS[0], b""), "length"),
        (_frame(SETPOINT_IDS[0], bytes(VALID[:6]) + b"\x00\x00\x00"), "length"),
        (_frame(SETPOINT_IDS[0], b"\xff\xff" + bytes(VALID[2:])), "range"),  # thrust 65.535 N
        (_frame(STATUS_IDS[1], bytes([0, 0, 0, 0, 60, 64, 0, 0])), "range"),  # fault bit 6
        (_frame(STATUS_IDS[1], bytes([0, 0, 0, 0, 60, 0, 4, 0])), "range"),  # state 4
        (_frame(ESC_HEARTBEAT_ID, bytes([0, 15, 0, 0, 0, 0, 0, 0])), "range"),
        (can.Message(arbitration_id=SETPOINT_IDS[0], data=VALID, is_extended_id=True), "extended"),
        (_frame(SETPOINT_IDS[0], b"", is_remote_frame=True, dlc=8), "remote"),
        (_frame(0, b"", is_error_frame=True), "error_frame"),
    ],
)
def test_decode_rejects_with_reason(msg, reason):
    with pytest.raises(CanFrameError) as info:
        decode(msg)
    assert info.value.reason == reason
    assert isinstance(info.value, ValueError)
    reason_given, _, detail = str(info.value).partition(": ")
    assert reason_given == reason and detail not in ("", "None")  # and a detail: what was wrong


def test_random_frames_raise_only_can_frame_error():
    rng = random.Random(20240613)
    ids = sorted(ALL_IDS)
    decoded, reasons = 0, set()
    for _ in range(10_000):
        extended = rng.random() < 0.05
        msg = can.Message(
            arbitration_id=rng.choice(ids)
            if rng.random() < 0.8
            else rng.getrandbits(29 if extended else 11),
            data=rng.randbytes(8 if rng.random() < 0.8 else rng.randint(0, 8)),
            is_extended_id=extended,
            is_remote_frame=rng.random() < 0.02,
            is_error_frame=rng.random() < 0.02,
        )
        try:
            record = decode(msg)
        except CanFrameError as e:
            reasons.add(e.reason)
            continue
        decoded += 1
        assert decode(encode(record)) == record  # anything decode accepts, encode accepts
    assert decoded > 100
    assert reasons == {"unknown_id", "length", "range", "extended", "remote", "error_frame"}
