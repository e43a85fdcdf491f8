"""The acoustic frame codec: round trips, sizes, and that decode rejects everything else.

Frames for the rejection tests are built here with an independent bit packer and
CRC/tag sealer, so they also pin the documented wire layout.
"""

from __future__ import annotations

import hmac
import math
import pickle
import random
import re
from binascii import crc_hqx

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from protocol.acoustic import (
    MAX_FRAME_BYTES,
    SCHEMAS,
    SIZES,
    Award,
    Bid,
    FrameError,
    Locked,
    Notice,
    Reason,
    Share,
    Stage,
    Status,
    StatusFlag,
    StatusShare,
    TargetRef,
    decode,
    encode,
    quantisation_error,
)
from protocol.acoustic.fields import Enumerated, Flags, Group, Repeated, Scaled, UInt
from protocol.acoustic.messages import (
    COST,
    FITNESS,
    HEADER_FIELDS,
    INTENSITY,
    ITERATION,
    POSITION,
    SEQ,
    TRIALS,
)
from protocol.mission_key import default_key

KEY = default_key()
OTHER_KEY = bytes(reversed(KEY))
T = TargetRef(owner=3, number=2)
P = (12.3, -4.5, 67.8)

SAMPLES = [
    Status(7, 200, P, Stage.CRUISE, StatusFlag.ARMED | StatusFlag.EKF_OK),
    Notice(1, 0, T, P, 12.34),
    Bid(2, 255, T, 55.5),
    Award(3, 9, T, P, (1, 2, 254)),
    Share(4, 17, T, 9, P, 645.35, 15),
    Locked(254, 3, T, P, 0.0),
    StatusShare(5, 4, P, Stage.CAPTURE, StatusFlag.ARMED, 3, T, 200, (1.0, 2.0, 3.0), 4.5, 2, 6),
]


# --- an independent packer and sealer ------------------------------------------------------


def pack(fields: list[tuple[int, int]]) -> bytes:
    """(value, bits) pairs, most significant first, zero-padded to a whole byte."""
    word, used = 0, 0
    for value, bits in fields:
        word = word << bits | value
        used += bits
    nbytes = -(-used // 8)
    return (word << (8 * nbytes - used)).to_bytes(nbytes, "big")


def seal(body: bytes, key: bytes = KEY) -> bytes:
    crc = crc_hqx(body, 0xFFFF).to_bytes(2, "big")
    return body + crc + hmac.digest(key, body, "sha256")[:4]


def status_body(
    version=1, type_id=1, src=7, seq=200, x=500, y=500, z=100, stage=1, flags=3, locks=0,
    goal=(500, 500, 100),
) -> bytes:  # fmt: skip
    header = [(version, 3), (type_id, 4), (src, 8), (seq, 8)]
    gx, gy, gz = goal
    return pack([
        *header, (x, 14), (y, 14), (z, 13), (stage, 3), (flags, 5), (locks, 4),
        (gx, 14), (gy, 14), (gz, 13),
    ])  # fmt: skip


def award_fields(count=2, slots=(5, 6, 0, 0, 0, 0, 0, 0)) -> list[tuple[int, int]]:
    header = [(1, 3), (4, 4), (1, 8), (0, 8), (3, 8), (2, 4), (500, 14), (500, 14), (100, 13)]
    return [*header, (count, 4), *((s, 8) for s in slots)]


def reason_of(data: bytes, key: bytes = KEY) -> Reason:
    with pytest.raises(FrameError) as exc:
        decode(data, key)
    return exc.value.reason


# --- hypothesis strategies generated from the field tables ---------------------------------


def field_strategy(field) -> st.SearchStrategy:
    match field:
        case Scaled():
            return st.floats(field.min, field.max)
        case UInt():
            return st.integers(field.min, field.top)
        case Enumerated():
            return st.sampled_from(field.type)
        case Flags():
            return st.integers(0, (1 << field.bits) - 1).map(field.type)
        case Group():
            parts = st.tuples(*(field_strategy(p) for p in field.parts))
            return parts if field.make is None else parts.map(lambda v: field.make(*v))
        case Repeated():
            items = field_strategy(field.item)
            return st.lists(items, max_size=field.capacity).map(tuple)
    raise TypeError(field)


def message_strategy(schema) -> st.SearchStrategy:
    fields = HEADER_FIELDS + schema.fields
    return st.tuples(*(field_strategy(f) for f in fields)).map(lambda v: schema.cls(*v))


def part_values(field: Group, value) -> list:
    if field.make is None:
        return list(value)
    return [getattr(value, p.name) for p in field.parts]


def assert_close(field, sent, got) -> None:
    match field:
        case Scaled():
            assert abs(got - sent) <= field.resolution / 2 * (1 + 1e-9), field.name
        case Group():
            assert type(got) is type(sent)
            for part, s, g in zip(
                field.parts, part_values(field, sent), part_values(field, got), strict=True
            ):
                assert_close(part, s, g)
        case Enumerated() | Flags():
            assert got == sent and type(got) is field.type, field.name
        case _:
            assert got == sent and type(got) is type(sent), field.name


@pytest.mark.parametrize("schema", SCHEMAS, ids=lambda s: s.cls.__name__)
def test_round_trip_over_whole_ranges(schema) -> None:
    fields = HEADER_FIELDS + schema.fields

    @settings(max_examples=300, deadline=None)
    @given(message_strategy(schema))
    def check(msg) -> None:
        frame = encode(msg, KEY)
        assert len(frame) == SIZES[schema.cls]
        got = decode(frame, KEY)
        assert type(got) is schema.cls
        for field in fields:
            assert_close(field, getattr(msg, field.name), getattr(got, field.name))
        # Decoded values sit on the steps, so they encode to the very same frame.
        assert encode(got, KEY) == frame

    check()


def test_samples_round_trip_exactly() -> None:
    # Values on the decimal grid come back as the very same floats (12.3, not 12.2999...).
    for msg in SAMPLES:
        assert decode(encode(msg, KEY), KEY) == msg


def test_numpy_values_encode() -> None:
    msg = Status(np.int64(7), np.uint8(200), tuple(np.array(P)), Stage.CRUISE, StatusFlag(3))
    assert encode(msg, KEY) == encode(SAMPLES[0], KEY)


def test_struct_fields_follow_the_tables() -> None:
    for schema in SCHEMAS:
        names = tuple(f.name for f in HEADER_FIELDS + schema.fields)
        assert schema.cls.__struct_fields__ == names


def test_wire_layout_matches_the_documented_bits() -> None:
    msg = Status(7, 200, (0.0, 0.0, 0.0), Stage.CRUISE, StatusFlag.ARMED | StatusFlag.EKF_OK)
    # x, y: (0 - -50) / 0.1 = 500; z: (0 - -10) / 0.1 = 100.
    assert encode(msg, KEY) == seal(status_body())
    assert decode(
        seal(status_body(x=10500, y=0, z=5100, stage=5, flags=31, locks=15, goal=(600, 0, 5100))),
        KEY,
    ) == Status(
        7, 200, (1000.0, -50.0, 500.0), Stage.FAILSAFE, StatusFlag(31), 15, (10.0, -50.0, 500.0)
    )


def test_a_status_without_a_goal_heads_where_it_is() -> None:
    here = (12.3, 45.6, 7.8)
    msg = Status(7, 1, here, Stage.CRUISE, StatusFlag(0))
    assert msg.goal == here
    assert decode(encode(msg, KEY), KEY) == Status(7, 1, here, Stage.CRUISE, StatusFlag(0), 0, here)
    going = Status(7, 1, here, Stage.CRUISE, StatusFlag(0), goal=(80.0, 2.0, 30.0))
    assert decode(encode(going, KEY), KEY).goal == (80.0, 2.0, 30.0)


def test_sizes() -> None:
    assert {cls.__name__: n for cls, n in SIZES.items()} == {
        "Status": 21,
        "Notice": 18,
        "Bid": 13,
        "Award": 24,
        "Share": 20,
        "Locked": 18,
        "StatusShare": 27,
    }
    assert max(SIZES.values()) <= MAX_FRAME_BYTES == 32
    for msg in SAMPLES:
        assert len(encode(msg, KEY)) == SIZES[type(msg)]


def test_quantisation_error() -> None:
    assert quantisation_error(POSITION) == pytest.approx(0.05)
    assert quantisation_error(INTENSITY) == pytest.approx(0.005)
    assert quantisation_error(HEADER_FIELDS[0]) == 0


def test_values_within_half_a_step_of_the_range_round_onto_it() -> None:
    msg = Status(1, 0, (-50.04, 1000.04, 500.04), Stage.IDLE, StatusFlag(0))
    assert decode(encode(msg, KEY), KEY).position == (-50.0, 1000.0, 500.0)


# --- a sender's clamp: every value it gives becomes one the field carries -------------------


@pytest.mark.parametrize(
    ("spec", "low", "high"),
    [(INTENSITY, 0.0, 655.35), (COST, 0.0, 3276.7), (FITNESS, -10.0, 645.35)],
)
def test_scaled_clamp_moves_out_of_range_values_to_the_ends(spec, low, high) -> None:
    assert spec.clamp(low - 1.0) == low
    assert spec.clamp(-math.inf) == low
    assert spec.clamp(high + 0.001) == high
    assert spec.clamp(1e9) == high
    for v in (low, high, (low + high) / 2, np.float64(low + 0.01)):
        assert spec.clamp(v) == v  # in range: unchanged
        assert type(spec.clamp(v)) is float


def test_uint_clamp_saturates_and_wrap_counts_round() -> None:
    assert [TRIALS.clamp(v) for v in (-3, 0, 7, 15, 16, 99)] == [0, 0, 7, 15, 15, 15]
    assert [ITERATION.clamp(v) for v in (255, 256)] == [255, 255]
    assert [SEQ.wrap(v) for v in (0, 254, 255, 256, 257, 512)] == [0, 254, 255, 0, 1, 0]
    ids = UInt("id", 8, 1, 254)
    assert [ids.clamp(v) for v in (0, 1, 254, 255)] == [1, 1, 254, 254]
    assert [ids.wrap(v) for v in (1, 254, 255, 256)] == [1, 254, 1, 2]


def test_position_clamp_is_each_axis_clamped() -> None:
    assert POSITION.clamp(np.array([-60.0, 1200.0, 600.0])) == (-50.0, 1000.0, 500.0)
    assert POSITION.clamp(np.array([0.0, 10.0, -20.0])) == (0.0, 10.0, -10.0)
    assert POSITION.clamp(P) == P


@given(st.floats(-1e6, 1e6), st.floats(-1e6, 1e6), st.integers(-(10**6), 10**6))
@example(0.05, 0.125, 0)  # both on a half step: the float error of rounding
def test_clamped_values_always_encode(x, f, n) -> None:
    pos = POSITION.clamp((x, -x, x))
    msg = Share(1, SEQ.wrap(n), T, ITERATION.wrap(n), pos, FITNESS.clamp(f), TRIALS.clamp(n))
    got = decode(encode(msg, KEY), KEY)
    # half a step, and a hair for the float error of a value that falls on a half step
    half = 0.5 + 1e-9
    assert got.position == pytest.approx(pos, abs=half * 0.1)
    assert got.fitness == pytest.approx(msg.fitness, abs=half * FITNESS.resolution)
    assert got.trials == msg.trials


# --- encode refuses what the wire cannot carry ---------------------------------------------


@pytest.mark.parametrize(
    ("msg", "name"),
    [
        (Status(7, 0, (0.0, 0.0, 500.06), Stage.IDLE, StatusFlag(0)), "position.z"),
        (Status(7, 0, (-50.06, 0.0, 0.0), Stage.IDLE, StatusFlag(0)), "position.x"),
        (Status(7, 0, (0.0, math.nan, 0.0), Stage.IDLE, StatusFlag(0)), "position.y"),
        (Status(7, 256, P, Stage.IDLE, StatusFlag(0)), "seq"),
        (Status(0, 0, P, Stage.IDLE, StatusFlag(0)), "src"),
        (Status(255, 0, P, Stage.IDLE, StatusFlag(0)), "src"),
        (Status(7, 0, P, 7, StatusFlag(0)), "stage"),
        (Status(7, 0, P, Stage.IDLE, 32), "flags"),
        (Status(7, 0, (0.0, 0.0), Stage.IDLE, StatusFlag(0)), "position"),
        (Notice(1, 0, T, P, 655.36), "intensity"),
        (Notice(1, 0, TargetRef(0, 1), P, 1.0), "target.owner"),
        (Notice(1, 0, TargetRef(1, 16), P, 1.0), "target.number"),
        (Bid(1, 0, T, math.inf), "cost"),
        (Bid(1, 0, T, -0.06), "cost"),
        (Award(1, 0, T, P, tuple(range(1, 10))), "members"),
        (Award(1, 0, T, P, (1, 0)), "members"),
        (Award(1, 0, T, P, (1, 256)), "members"),
        (Share(1, 0, T, 256, P, 0.0, 0), "iteration"),
        (Share(1, 0, T, 0, P, -10.06, 0), "fitness"),
        (Share(1, 0, T, 0, P, 0.0, 16), "trials"),
    ],
)
def test_encode_out_of_range_raises_value_error_naming_the_field(msg, name) -> None:
    with pytest.raises(ValueError, match="^" + re.escape(name) + " "):
        encode(msg, KEY)


def test_encode_misuse() -> None:
    with pytest.raises(TypeError):
        encode(TargetRef(1, 1), KEY)
    with pytest.raises(TypeError, match="seq"):
        encode(Status(7, 1.0, P, Stage.IDLE, StatusFlag(0)), KEY)
    with pytest.raises(TypeError, match="members"):
        encode(Award(1, 0, T, P, (1, 2.0)), KEY)
    with pytest.raises(ValueError, match="32 bytes"):
        encode(SAMPLES[0], KEY[:16])


# --- decode rejects, with the right reason -------------------------------------------------


def test_reasons_for_damaged_frames() -> None:
    frame = encode(SAMPLES[0], KEY)
    assert reason_of(frame, OTHER_KEY) == Reason.AUTH
    assert reason_of(bytes([frame[0] ^ 0x01]) + frame[1:]) == Reason.CRC
    assert reason_of(frame[:-4] + bytes(4)) == Reason.AUTH
    assert reason_of(b"") == Reason.SHORT
    assert reason_of(frame[:12]) == Reason.SHORT
    assert reason_of(frame + bytes(max(SIZES.values()) + 1 - len(frame))) == Reason.LONG


def test_version_and_type_are_checked_after_the_tag() -> None:
    for version in (0, 2, 7):
        assert reason_of(seal(status_body(version=version))) == Reason.VERSION
    for type_id in (0, 8, 15):
        assert reason_of(seal(status_body(type_id=type_id))) == Reason.TYPE


def test_length_must_match_the_type() -> None:
    assert reason_of(seal(status_body() + b"\x00")) == Reason.LONG
    assert reason_of(seal(pack(award_fields())[:-1])) == Reason.SHORT
    assert decode(seal(pack(award_fields())), KEY).members == (5, 6)


@pytest.mark.parametrize(
    "body",
    [
        status_body(x=10501),
        status_body(y=16383),
        status_body(z=5101),
        status_body(stage=6),
        status_body(stage=7),
        status_body(src=0),
        status_body(src=255),
        pack(award_fields(count=9)),
        pack(award_fields(count=15)),
        pack(award_fields(count=2, slots=(5, 6, 7, 0, 0, 0, 0, 0))),
        pack(award_fields(count=2, slots=(5, 0, 0, 0, 0, 0, 0, 0))),
        pack(award_fields(count=1, slots=(255, 0, 0, 0, 0, 0, 0, 0))),
        # NOTICE: header 23 + target 12 + position 41 + intensity 16 = 92 bits; 4 pad bits.
        pack([(1, 3), (2, 4), (1, 8), (0, 8), (3, 8), (2, 4), (0, 41), (0, 16), (1, 4)]),
        pack([(1, 3), (2, 4), (1, 8), (0, 8), (0, 8), (2, 4), (0, 41), (0, 16)]),
    ],
)
def test_out_of_range_fields(body) -> None:
    assert reason_of(seal(body)) == Reason.RANGE


@pytest.mark.parametrize("msg", SAMPLES, ids=lambda m: type(m).__name__)
def test_every_single_bit_flip_is_rejected(msg) -> None:
    frame = encode(msg, KEY)
    for bit in range(8 * len(frame)):
        damaged = bytearray(frame)
        damaged[bit // 8] ^= 0x80 >> (bit % 8)
        # CRC-16 sees every single-bit error in body or CRC; a flip in the tag fails it.
        expected = Reason.CRC if bit < 8 * (len(frame) - 4) else Reason.AUTH
        assert reason_of(bytes(damaged)) == expected


def test_bytes_like_input() -> None:
    frame = encode(SAMPLES[3], KEY)
    assert decode(bytearray(frame), KEY) == SAMPLES[3]
    assert decode(memoryview(b"xx" + frame)[2:], KEY) == SAMPLES[3]
    for not_bytes in ("abc", 12, None, [1, 2, 3]):
        with pytest.raises(TypeError):
            decode(not_bytes, KEY)


def test_a_frame_heard_again_decodes_the_same_and_a_bad_one_fails_every_time() -> None:
    frames = [encode(m, KEY) for m in SAMPLES]
    for _ in range(3):  # a broadcast: every receiver decodes the same bytes
        assert [decode(f, KEY) for f in frames] == SAMPLES
        assert [decode(bytearray(f), KEY) for f in frames] == SAMPLES
        assert decode(frames[0], bytearray(KEY)) == SAMPLES[0]  # any bytes-like key
        assert reason_of(frames[0], OTHER_KEY) == Reason.AUTH  # the key is part of the frame
        assert reason_of(frames[0][:-1] + bytes([frames[0][-1] ^ 1])) == Reason.AUTH
        with pytest.raises(ValueError, match="32 bytes"):
            decode(frames[0], KEY[:16])
    for i in range(3000):  # more frames than are kept: old ones decode as well as ever
        frame = encode(Bid(2, i % 256, TargetRef(1 + i // 256, 3), 1.0), KEY)
        assert decode(frame, KEY).seq == i % 256
    assert [decode(f, KEY) for f in frames] == SAMPLES


def test_frame_error_pickles() -> None:
    err = pickle.loads(pickle.dumps(FrameError(Reason.RANGE, "position.z")))
    assert (err.reason, err.detail, str(err)) == (Reason.RANGE, "position.z", "range: position.z")


# --- volume: nothing but FrameError ever escapes decode ------------------------------------


def decode_or_reason(data: bytes) -> Reason | None:
    try:
        msg = decode(data, KEY)
    except FrameError as exc:
        assert isinstance(exc.reason, Reason)
        return exc.reason
    # Whatever decode accepts is canonical: it encodes back to the same bytes.
    assert encode(msg, KEY) == data
    return None


def mutate(rng: random.Random, frame: bytes) -> bytes:
    data = bytearray(frame)
    for _ in range(rng.randint(1, 3)):
        op = rng.randrange(3)
        if op == 0 and data:
            data[rng.randrange(len(data))] = rng.randrange(256)
        elif op == 1:
            del data[rng.randrange(len(data) + 1) :]
        else:
            data += rng.randbytes(rng.randint(1, 8))
    return bytes(data)


def test_100k_random_and_mutated_inputs_raise_only_frame_error() -> None:
    rng = random.Random(20240613)
    frames = [encode(m, KEY) for m in SAMPLES]
    sizes = {s.type_id: SIZES[s.cls] for s in SCHEMAS}
    accepted = 0
    for i in range(100_000):
        kind = i % 4
        if kind == 0:  # noise of any length
            data = rng.randbytes(rng.randrange(40))
        elif kind == 1:  # valid frames, damaged
            data = mutate(rng, rng.choice(frames))
        elif kind == 2:  # a random body with a valid CRC and tag: reaches version/type/length
            data = seal(rng.randbytes(rng.randrange(5, 28)))
        else:  # a valid header and length, random payload: reaches every field decoder
            type_id = rng.choice(list(sizes))
            first = 0x20 | type_id << 1 | rng.getrandbits(1)
            data = seal(bytes([first]) + rng.randbytes(sizes[type_id] - 7))
        accepted += decode_or_reason(data) is None
    assert accepted > 100  # the random-payload frames do get through sometimes
