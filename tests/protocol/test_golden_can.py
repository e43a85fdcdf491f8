"""Golden bytes for every CAN message of protocol/thrusters.dbc, built by hand from the
tables in protocol/README.md ("CAN thruster bus"): Intel byte order, start bit 0 is the
LSB of byte 0, raw = (value - offset) / scale, signed signals in two's complement, unused
bits 0. A round trip through the codec cannot catch a layout that is wrong both ways."""

from __future__ import annotations

import dataclasses

import can
import pytest

from protocol.thrusters import (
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

F = EscFault
# (record, id, the 8 bytes), each byte worked out from the README's signal table
GOLDEN = [
    (
        ThrusterSetpoint(2, 1.234, -12.5, 45.67, 9, True),
        0x112,
        # Thrust 1234 = 0x04D2 at bits 0..15; NozzleYaw -1250 = 0xFB1E at 16..31;
        # NozzlePitch 4567 = 0x11D7 at 32..47; Counter 9 at 48..51, Enable 1 at bit 52
        bytes([0xD2, 0x04, 0x1E, 0xFB, 0xD7, 0x11, 0x19, 0x00]),
    ),
    (
        ThrusterSetpoint(3, 10.0, 180.0, -90.0, 0, False),
        0x113,
        # 10000 = 0x2710, 18000 = 0x4650, -9000 = 0xDCD8; Counter 0, Enable 0
        bytes([0x10, 0x27, 0x50, 0x46, 0xD8, 0xDC, 0x00, 0x00]),
    ),
    # Counter and Enable alone: byte 6 is Enable << 4 | Counter, bit 52 up to 55 unused
    (ThrusterSetpoint(0, 0.0, 0.0, 0.0, 15, False), 0x110, bytes([0] * 6 + [0x0F, 0])),
    (ThrusterSetpoint(1, 0.0, 0.0, 0.0, 0, True), 0x111, bytes([0] * 6 + [0x10, 0])),
    (
        EscStatus(1, 12345, 7.89, 25.0, F.OVER_CURRENT | F.SERVO, EscState.ARMED),
        0x121,
        # Rpm 12345 = 0x3039; Current 789 = 0x0315; Temperature 25 - (-40) = 65 = 0x41;
        # Fault 0x12; State 2 at 48..51
        bytes([0x39, 0x30, 0x15, 0x03, 0x41, 0x12, 0x02, 0x00]),
    ),
    (
        EscStatus(3, 30000, 50.0, 150.0, F(0x3F), EscState.FAULT),
        0x123,
        # 30000 = 0x7530, 5000 = 0x1388, 150 + 40 = 190 = 0xBE, every fault bit, State 3
        bytes([0x30, 0x75, 0x88, 0x13, 0xBE, 0x3F, 0x03, 0x00]),
    ),
    (EscStatus(0, 0, 0.0, -40.0, F(0), EscState.INIT), 0x120, bytes(8)),
    (
        EscStatus(2, 1, 0.01, -39.0, F.COMMAND_TIMEOUT, EscState.STANDBY),
        0x122,
        bytes([0x01, 0x00, 0x01, 0x00, 0x01, 0x01, 0x01, 0x00]),  # one step of each
    ),
    (
        EscHeartbeat(200, EscState.ARMED, 24.56),
        0x130,
        # Counter 200 = 0xC8; State 2 at 8..11; BusVoltage 2456 = 0x0998 at 16..31
        bytes([0xC8, 0x02, 0x98, 0x09, 0x00, 0x00, 0x00, 0x00]),
    ),
    (FcHeartbeat(7, FcState.FAILSAFE), 0x131, bytes([0x07, 0x03, 0, 0, 0, 0, 0, 0])),
]
IDS = [f"{type(record).__name__}-{i}" for i, (record, _, _) in enumerate(GOLDEN)]


@pytest.mark.parametrize(("record", "frame_id", "data"), GOLDEN, ids=IDS)
def test_encode_gives_the_documented_bytes(record, frame_id, data):
    msg = encode(record)
    assert (msg.arbitration_id, msg.is_extended_id, msg.dlc) == (frame_id, False, 8)
    assert bytes(msg.data) == data


@pytest.mark.parametrize(("record", "frame_id", "data"), GOLDEN, ids=IDS)
def test_decode_reads_the_documented_bytes(record, frame_id, data):
    got = decode(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False))
    assert type(got) is type(record)
    as_floats = [float(v) for v in dataclasses.astuple(got)]  # enums and flags too
    assert as_floats == pytest.approx([float(v) for v in dataclasses.astuple(record)], abs=1e-9)
