"""The per-frame packer against cantools, the reference, on every message of the DBC."""

from __future__ import annotations

import cantools
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.can_codec import Packer
from protocol.thrusters import DBC_PATH

DB = cantools.database.load_file(DBC_PATH, strict=True)
MESSAGES = DB.messages


def _names(msg):
    return [s.name for s in msg.signals]


@pytest.mark.parametrize("msg", MESSAGES, ids=lambda m: m.name)
@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_any_payload_unpacks_as_cantools_decodes_it(msg, data):
    payload = data.draw(st.binary(min_size=msg.length, max_size=msg.length))
    want = msg.decode(payload, decode_choices=False, scaling=True)
    got = Packer(msg, _names(msg)).unpack(payload)
    assert got == [want[n] for n in _names(msg)]


@pytest.mark.parametrize("msg", MESSAGES, ids=lambda m: m.name)
@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_any_in_range_value_packs_as_cantools_encodes_it(msg, data):
    values = {}
    for s in msg.signals:
        if s.scale == 1 and s.offset == 0:
            values[s.name] = data.draw(st.integers(int(s.minimum), int(s.maximum)))
        else:
            values[s.name] = data.draw(st.floats(s.minimum, s.maximum, allow_nan=False))
    want = msg.encode(values, strict=True)
    assert Packer(msg, _names(msg)).pack([values[n] for n in _names(msg)]) == want


def test_a_signal_it_cannot_pack_is_refused_when_built():
    dbc = DB.as_dbc_string().replace("@1+", "@0+", 1)  # one signal made big-endian
    msg = cantools.database.load_string(dbc, "dbc").messages[0]
    with pytest.raises(ValueError, match="only little-endian integer signals"):
        Packer(msg, _names(msg))
