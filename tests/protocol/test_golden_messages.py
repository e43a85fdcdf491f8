"""Golden MessagePack bytes for the Zenoh messages, built by hand from protocol/README.md
("Zenoh key space", "Encoding"): each message an array of its fields in declaration
order, floats as float 64, ints in the smallest form, ``bytes`` as bin, ``FaultCommand``'s
fault as a map with its ``kind`` tag, and the status's blocks of counters nested arrays
of their own."""

from __future__ import annotations

import struct

import pytest

from protocol import messages as m
from protocol import topics as T
from protocol.scenario import KillAgent

TOPIC_OF = {t.type: t for t in T.TOPICS}


def f(x: float) -> bytes:
    """float 64: 0xcb, then the IEEE double big-endian."""
    return b"\xcb" + struct.pack(">d", x)


def floats(*xs: float) -> bytes:
    return b"".join(f(x) for x in xs)


# The readings a robot's Readings carries, (reading, its bytes); 0x9n is an array of n,
# 0xan a string of n, 0x8n a map of n
IMU = (
    m.Imu(1.0, (0.5, 0.25, 9.75), (0.0, -0.5, 2.0), (0.0, 0.0, 1.5)),
    b"\x94"
    + f(1.0)
    + (b"\x93" + floats(0.5, 0.25, 9.75))
    + (b"\x93" + floats(0.0, -0.5, 2.0))
    + (b"\x93" + floats(0.0, 0.0, 1.5)),
)
# one spelt out: 1.0 is 0x3ff0000000000000, 10.5 is 1.3125 * 2**3, 0x4025000000000000
DEPTH = (m.Depth(1.0, 10.5), bytes.fromhex("92 cb3ff0000000000000 cb4025000000000000"))
INTENSITY = (m.Intensity(2.0, 3.5), b"\x92" + floats(2.0, 3.5))
SONAR = (
    m.Sonar(1.0, (10.0, 3.0, 10.0, 10.0, 2.5, 10.0), 10.0),
    b"\x93" + f(1.0) + b"\x96" + floats(10.0, 3.0, 10.0, 10.0, 2.5, 10.0) + f(10.0),
)
FIX = (
    m.Fix(5.0, 4.75, (10.0, 20.0, 30.0), 0.5),
    b"\x94" + floats(5.0, 4.75) + b"\x93" + floats(10.0, 20.0, 30.0) + f(0.5),
)
CLOCK = (  # the epoch, over 2**32, as uint 64 (0xcf); the start time a float 64
    m.Clock(7, 0.14, 0.02, "lockstep", 1.0, 2**40, 1.8e9),
    b"\x97\x07"
    + floats(0.14, 0.02)
    + b"\xa8lockstep"
    + f(1.0)
    + b"\xcf"
    + (2**40).to_bytes(8, "big")
    + f(1.8e9),
)

# (message, its bytes)
GOLDEN = [
    (  # every sensor, and two fixes: [clock, imu, depth, intensity, sonar, [fix, fix]]
        m.Readings(CLOCK[0], IMU[0], DEPTH[0], INTENSITY[0], SONAR[0], (FIX[0], FIX[0])),
        b"\x96" + CLOCK[1] + IMU[1] + DEPTH[1] + INTENSITY[1] + SONAR[1] + b"\x92" + FIX[1] * 2,
    ),
    # a tick with nothing due: nil (0xc0) for each sensor, no fixes
    (m.Readings(CLOCK[0]), b"\x96" + CLOCK[1] + b"\xc0" * 4 + b"\x90"),
    (
        m.Truth(1.0, 3, (1.0, 2.0, 3.0), (0.5, 0.0, 0.0), (0.0, 0.0, 0.25), 7),
        b"\x96"
        + f(1.0)
        + b"\x03"
        + (b"\x93" + floats(1.0, 2.0, 3.0))
        + (b"\x93" + floats(0.5, 0.0, 0.0))
        + (b"\x93" + floats(0.0, 0.0, 0.25))
        + b"\x07",
    ),
    CLOCK,
    # 300 as uint 16 (0xcd), 70000 as uint 32 (0xce)
    (
        m.ClockAck(3, 300, 70000, 5, 310),
        b"\x95\x03\xcd\x01\x2c\xce\x00\x01\x11\x70\x05\xcd\x01\x36",
    ),
    (m.ClockAck(3, 7), b"\x95\x03\x07\x00\x00\x00"),  # defaults are sent too
    (
        m.AcousticTx(1.5, 3, b"\x01\x02", 2, 30.0),
        b"\x95" + f(1.5) + b"\x03" + b"\xc4\x02\x01\x02" + b"\x02" + f(30.0),  # bin 8: 0xc4
    ),
    (m.AcousticRx(1.25, 4, b"\xff", -3.5), b"\x94" + f(1.25) + b"\x04\xc4\x01\xff" + f(-3.5)),
    (
        m.AcousticStats(9.0, [m.LinkCounts(1, 2, {"delivered": 3, "collision": 1})]),
        b"\x92" + f(9.0) + b"\x91" + b"\x93\x01\x02\x82\xa9delivered\x03\xa9collision\x01",
    ),
    (
        m.CanFrames(
            (m.CanFrame(0x4000000000000005, 1, 0.5, 0x110, True, False, False, False, 8, bytes(8)),)
        ),
        # a batch of one: [[frame]]; sender as uint 64 (0xcf); true 0xc3, false 0xc2
        b"\x91\x91\x9a\xcf\x40\x00\x00\x00\x00\x00\x00\x05\x01"
        + f(0.5)
        + b"\xcd\x01\x10\xc3\xc2\xc2\xc2\x08\xc4\x08"
        + bytes(8),
    ),
    (
        m.AgentStatus(
            2.0,
            1,
            3,
            {"fast": m.LoopFigures(50.0, 100, 0.5, 1.0, 2.0, 0, 1, 0.25, 1.5)},
            m.AgentCounters(can=m.CanCounts(sent=3), modem=m.ModemCounts(rejects={"auth": 2})),
            (1.0, 2.0, 3.0),
            0.5,
            ((12.5, (4.0, 5.0, 6.0)),),
        ),
        b"\x98"
        + f(2.0)
        + b"\x01\x03"
        # loops: a map of one, "fast" -> LoopFigures, an array of 9
        + (b"\x81\xa4fast\x99" + floats(50.0) + b"\x64" + floats(0.5, 1.0, 2.0) + b"\x00\x01")
        + floats(0.25, 1.5)
        # counters: AgentCounters, an array of 9, each block an array with every field
        + b"\x99"
        + b"\x96\x03\x00\x00\x00\x00\x80"  # can: sent 3, ..., bad {}
        + b"\x94\x00\x80\x80\x00"  # mavlink: sent, received {}, commands {}, texts_held
        + b"\x97\x00\x00\x00\x00\x00\x00\x81\xa4auth\x02"  # modem: ..., rejects
        + b"\x80"  # mesh_rejected
        + b"\x92\x80\x00"  # ekf: rejected {}, late_dropped
        + b"\x96\x00\x00\x00\x00\x00\x00" * 2  # failsafe_tripped, failsafe_cleared
        + b"\x00\x00"  # control_invalid, stall_watchdog
        + (b"\x93" + floats(1.0, 2.0, 3.0))
        + f(0.5)
        + (b"\x91\x92" + f(12.5) + b"\x93" + floats(4.0, 5.0, 6.0)),  # locks: one
    ),
    (
        m.SimStats(3.0, 150, 2.5, {"1": {"can_received": 10}}, 4, [2]),
        b"\x96" + f(3.0) + b"\xcc\x96" + f(2.5) + b"\x81\xa11\x81\xaccan_received\x0a\x04\x91\x02",
    ),
    (
        m.FaultCommand(KillAgent(at_s=3.0, robot=2)),
        b"\x91\x83\xa4kind\xaakill_agent\xa4at_s" + f(3.0) + b"\xa5robot\x02",
    ),
]
IDS = [type(msg).__name__ for msg, _ in GOLDEN]


def test_every_message_type_has_golden_bytes():
    assert {type(msg) for msg, _ in GOLDEN} == set(m.MESSAGE_TYPES)
    assert {m.Imu, m.Depth, m.Intensity, m.Sonar, m.Fix} == {
        type(r) for r, _ in (IMU, DEPTH, INTENSITY, SONAR, FIX)
    }  # every reading a Readings carries


@pytest.mark.parametrize(("msg", "data"), GOLDEN, ids=IDS)
def test_encode_gives_the_documented_bytes(msg, data):
    assert TOPIC_OF[type(msg)].encode(msg) == data


@pytest.mark.parametrize(("msg", "data"), GOLDEN, ids=IDS)
def test_decode_reads_the_documented_bytes(msg, data):
    assert TOPIC_OF[type(msg)].decode(data) == msg


def test_fields_evolve_at_the_end():
    # an older writer's shorter array takes the defaults; a newer one's extra field is skipped
    assert T.CLOCK_ACK.decode(b"\x92\x03\x07") == m.ClockAck(3, 7)
    # an agent from before modem_read_tick: the emulator marks it on every tick
    assert T.CLOCK_ACK.decode(b"\x94\x03\x07\x01\x02") == m.ClockAck(3, 7, 1, 2, 0)
    old_clock = b"\x95\x07" + floats(0.14, 0.02) + b"\xa8lockstep" + f(1.0)  # before the epoch
    assert T.CLOCK.decode(old_clock) == m.Clock(7, 0.14, 0.02, "lockstep", 1.0, 0)
    newer = b"\x97" + CLOCK[1] + b"\xc0" + DEPTH[1] + b"\xc0" * 2 + b"\x90" + b"\xa3new"
    assert T.SENSORS.decode(newer) == m.Readings(CLOCK[0], depth=DEPTH[0])
