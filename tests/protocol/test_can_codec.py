"""The compiled packers against cantools, the reference, on every message of the DBC."""

from __future__ import annotations

import cantools
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.can_codec import OutOfRange, Packer
from protocol.thrusters import DBC_PATH

DB = cantools.database.load_file(DBC_PATH, strict=True)
MESSAGES = DB.messages


def _names(msg):
    return [s.name for s in msg.signals]


def _valid(msg) -> dict[str, float]:
    """Every signal at its minimum: a frame cantools encodes."""
    return {s.name: s.minimum for s in msg.signals}


def _cantools_refuses(msg, name: str, value: float) -> bool:
    """Does cantools' strict encode refuse ``value`` for signal ``name``, all else valid?"""
    try:
        msg.encode(_valid(msg) | {name: value}, strict=True)
    except (cantools.database.EncodeError, ValueError, OverflowError):  # NaN, infinities
        return True
    return False


@pytest.mark.parametrize("msg", MESSAGES, ids=lambda m: m.name)
@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_any_payload_reads_as_cantools_decodes_it_or_names_the_bad_signal(msg, data):
    payload = data.draw(st.binary(min_size=msg.length, max_size=msg.length))
    want = msg.decode(payload, decode_choices=False, scaling=True)
    names = _names(msg)
    try:
        msg.encode(want, strict=True)
    except cantools.database.EncodeError:
        with pytest.raises(OutOfRange) as bad:
            Packer(msg, names).read(payload)
        name = names[bad.value.index]
        assert bad.value.value == want[name] and _cantools_refuses(msg, name, want[name])
        assert name == next(n for n in names if _cantools_refuses(msg, n, want[n]))
    else:
        assert list(Packer(msg, names).read(payload)) == [want[n] for n in names]


@pytest.mark.parametrize("msg", MESSAGES, ids=lambda m: m.name)
@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_any_in_range_value_writes_as_cantools_encodes_it(msg, data):
    values = {}
    for s in msg.signals:
        if s.scale == 1 and s.offset == 0:
            values[s.name] = data.draw(st.integers(int(s.minimum), int(s.maximum)))
        else:
            values[s.name] = data.draw(st.floats(s.minimum, s.maximum, allow_nan=False))
    want = msg.encode(values, strict=True)
    assert Packer(msg, _names(msg)).write([values[n] for n in _names(msg)]) == want


@pytest.mark.parametrize("msg", MESSAGES, ids=lambda m: m.name)
@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -1e9, 1e9])
def test_a_value_cantools_refuses_is_refused_by_index(msg, bad):
    names = _names(msg)
    packer = Packer(msg, names)
    for i, name in enumerate(names):
        assert _cantools_refuses(msg, name, bad)
        with pytest.raises(OutOfRange) as err:
            packer.write([bad if n == name else v for n, v in _valid(msg).items()])
        assert err.value.index == i


def test_values_are_read_as_the_types_asked_for():
    msg = DB.get_message_by_name("EscStatus0")
    names = _names(msg)
    payload = msg.encode({"Rpm": 100, "Current": 1.5, "Temperature": 20, "Fault": 3,
                          "State": 2}, strict=True)  # fmt: skip
    got = Packer(msg, names, [float, float, float, int, str]).read(payload)
    assert got == (100.0, 1.5, 20.0, 3, "2")
    assert [type(v) for v in got] == [float, float, float, int, str]


def test_a_signal_it_cannot_pack_is_refused_when_built():
    dbc = DB.as_dbc_string().replace("@1+", "@0+", 1)  # one signal made big-endian
    msg = cantools.database.load_string(dbc, "dbc").messages[0]
    with pytest.raises(ValueError, match="only little-endian integer signals"):
        Packer(msg, _names(msg))
