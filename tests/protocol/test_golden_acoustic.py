"""Golden bits for every acoustic frame type, built by hand from the tables in
protocol/README.md ("Acoustic frames"): header (version 3, type 4, src 8, seq 8 bits),
then each field as its step count above ``min`` in table order, most significant first,
zero padding to a whole byte, CRC-16/CCITT-FALSE big-endian, and the first 4 bytes of
HMAC-SHA256(key, body). A round trip through the codec cannot catch a table that is
wrong both ways (a shifted range, a swapped field)."""

from __future__ import annotations

import hashlib
import hmac

import pytest

from protocol.acoustic import (
    SIZES,
    Award,
    Bid,
    Locked,
    Notice,
    Share,
    Stage,
    Status,
    StatusFlag,
    StatusShare,
    TargetRef,
    decode,
    encode,
)

KEY = bytes(range(32))
TARGET = TargetRef(3, 2)
TARGET_BITS = [(8, 3), (4, 2)]  # owner 1..254 as is, number 0..15 as is


def crc16_ccitt_false(data: bytes) -> int:
    """Bit by bit, as the README names it: poly 0x1021, init 0xFFFF, no reflection."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = (crc << 1 ^ 0x1021 if crc & 0x8000 else crc << 1) & 0xFFFF
    return crc


def frame(type_id: int, src: int, seq: int, fields: list[tuple[int, int]]) -> bytes:
    """The whole frame from (bits, raw value) pairs of the payload, in table order."""
    word, used = 0, 0
    for bits, raw in [(3, 1), (4, type_id), (8, src), (8, seq), *fields]:
        assert 0 <= raw < 1 << bits
        word, used = word << bits | raw, used + bits
    pad = -used % 8
    body = (word << pad).to_bytes((used + pad) // 8, "big")
    tag = hmac.new(KEY, body, hashlib.sha256).digest()[:4]
    return body + crc16_ccitt_false(body).to_bytes(2, "big") + tag


# Each raw value is (value - min) / resolution from the README's table for the type.
GOLDEN = [
    (
        Status(
            7,
            42,
            (12.3, -4.5, 67.8),
            Stage.CRUISE,
            StatusFlag.ARMED | StatusFlag.EKF_OK,
            2,
            (80.0, 20.5, 30.1),
        ),
        frame(
            1,
            7,
            42,
            [
                (14, 623),  # x: (12.3 + 50) / 0.1
                (14, 455),  # y: (-4.5 + 50) / 0.1
                (13, 778),  # z: (67.8 + 10) / 0.1
                (3, 1),  # stage CRUISE
                (5, 3),  # flags ARMED | EKF_OK
                (4, 2),  # locks
                (14, 1300),  # goal.x: (80.0 + 50) / 0.1
                (14, 705),  # goal.y: (20.5 + 50) / 0.1
                (13, 401),  # goal.z: (30.1 + 10) / 0.1
            ],
        ),
        21,  # 117 bits + 3 padding
    ),
    (
        Notice(3, 255, TARGET, (100.0, 200.5, 30.1), 4.56),
        frame(2, 3, 255, [*TARGET_BITS, (14, 1500), (14, 2505), (13, 401), (16, 456)]),
        18,  # 92 bits + 4 padding
    ),
    (
        Bid(5, 0, TARGET, 123.4),
        frame(3, 5, 0, [*TARGET_BITS, (15, 1234)]),  # cost: 123.4 / 0.1
        13,  # 50 bits + 6 padding
    ),
    (
        Award(3, 17, TARGET, (50.0, 60.0, 5.5), (1, 2, 5)),
        frame(
            4,
            3,
            17,
            [*TARGET_BITS, (14, 1000), (14, 1100), (13, 155), (4, 3)]
            + [(8, m) for m in (1, 2, 5, 0, 0, 0, 0, 0)],  # all 8 slots, unused ones 0
        ),
        24,
    ),
    (
        Share(4, 200, TARGET, 17, (51.2, 52.3, 10.0), 12.34, 5),
        frame(
            5,
            4,
            200,
            [
                *TARGET_BITS,
                (8, 17),  # iteration
                (14, 1012),
                (14, 1023),
                (13, 200),
                (16, 2234),  # fitness: (12.34 + 10) / 0.01
                (4, 5),  # trials
                (8, 0),  # source: the sender's own
            ],
        ),
        20,
    ),
    (
        Share(4, 201, TARGET, 0, (-50.0, 1000.0, 500.0), -10.0, 15),
        frame(
            5,
            4,
            201,
            [*TARGET_BITS, (8, 0), (14, 0), (14, 10500), (13, 5100), (16, 0), (4, 15), (8, 0)],
        ),
        20,  # the ends of the ranges: fitness -10 is step 0
    ),
    (
        Share(4, 202, TARGET, 255, (0.0, 0.0, 0.0), 645.35, 0, source=7),
        frame(
            5,
            4,
            202,
            [*TARGET_BITS, (8, 255), (14, 500), (14, 500), (13, 100), (16, 65535), (4, 0), (8, 7)],
        ),
        20,  # fitness 645.35 is the top step, 0xFFFF; an onlooker's share of robot 7's source
    ),
    (
        Locked(2, 9, TARGET, (42.0, 53.0, 10.0), 7.5),
        frame(6, 2, 9, [*TARGET_BITS, (14, 920), (14, 1030), (13, 200), (16, 750)]),
        18,
    ),
    (
        StatusShare(
            6,
            10,
            (12.3, -4.5, 67.8),
            Stage.CAPTURE,
            StatusFlag.ARMED,
            1,
            TARGET,
            17,
            (51.2, 52.3, 10.0),
            12.34,
            5,
            source=2,
        ),
        frame(
            7,
            6,
            10,
            [
                (14, 623),
                (14, 455),
                (13, 778),
                (3, 3),
                (5, 1),
                (4, 1),  # the STATUS part
                *TARGET_BITS,
                (8, 17),
                (14, 1012),
                (14, 1023),
                (13, 200),  # the SHARE part
                (16, 2234),
                (4, 5),
                (8, 2),
            ],
        ),
        27,  # 165 bits + 3 padding
    ),
]
IDS = [f"{type(msg).__name__}-{msg.seq}" for msg, _, _ in GOLDEN]


def test_the_crc_is_ccitt_false():
    assert crc16_ccitt_false(b"123456789") == 0x29B1  # the catalogue's check value


@pytest.mark.parametrize(("msg", "data", "size"), GOLDEN, ids=IDS)
def test_encode_gives_the_documented_bits(msg, data, size):
    assert len(data) == size == SIZES[type(msg)]
    assert encode(msg, KEY) == data


@pytest.mark.parametrize(("msg", "data", "size"), GOLDEN, ids=IDS)
def test_decode_reads_the_documented_bits(msg, data, size):
    assert decode(data, KEY) == msg
