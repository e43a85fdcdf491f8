"""Encode and decode acoustic frames.

A frame is a body (version 3 bits, type 4 bits, then the message's fields, zero-padded to a
whole byte), its CRC-16/CCITT-FALSE (2 bytes, big-endian) and the first 4 bytes of
HMAC-SHA256(mission key, body). The body is handled as one big-endian integer.
"""

from __future__ import annotations

import functools
import hmac
from binascii import crc_hqx
from dataclasses import dataclass
from types import MappingProxyType

from msgspec.structs import astuple

from protocol.acoustic.fields import Decoder, Encoder, FrameError, Reason
from protocol.acoustic.messages import HEADER_FIELDS, SCHEMAS, Message, Schema
from protocol.mission_key import KEY_BYTES

VERSION = 1
MAX_FRAME_BYTES = 32

_VERSION_BITS = 3
_TYPE_BITS = 4
_CRC_BYTES = 2
_TAG_BYTES = 4
_TRAILER_BYTES = _CRC_BYTES + _TAG_BYTES
_CRC_INIT = 0xFFFF  # CRC-16/CCITT-FALSE; a zero init would not see leading zero bytes
_DECODE_CACHE = 1024  # decoded frames kept (see _decode_cached)


@dataclass(frozen=True, slots=True)
class _Layout:
    """What encode and decode need for one message type, computed once."""

    cls: type[Message]
    size: int  # whole frame, bytes
    body_bytes: int
    prefix: int  # version and type bits, already shifted into place
    pad_mask: int  # the padding bits, which must be zero
    encoders: tuple[Encoder, ...]  # one per struct field, in struct order
    decoders: tuple[Decoder, ...]


def _layout(schema: Schema) -> _Layout:
    fields = HEADER_FIELDS + schema.fields
    names = tuple(f.name for f in fields)
    if schema.cls.__struct_fields__ != names:
        raise TypeError(f"{schema.cls.__name__} fields {schema.cls.__struct_fields__} != {names}")
    used = _VERSION_BITS + _TYPE_BITS + sum(f.bits for f in fields)
    body_bytes = -(-used // 8)
    shift = 8 * body_bytes - _VERSION_BITS - _TYPE_BITS
    prefix = (VERSION << _TYPE_BITS | schema.type_id) << shift
    encoders, decoders = [], []
    for f in fields:
        shift -= f.bits
        encoders.append(f.encoder(shift, f.name))
        decoders.append(f.decoder(shift, f.name))
    size = body_bytes + _TRAILER_BYTES
    if size > MAX_FRAME_BYTES:
        raise ValueError(f"{schema.cls.__name__} frames would be {size} bytes")
    return _Layout(
        schema.cls, size, body_bytes, prefix, (1 << shift) - 1, tuple(encoders), tuple(decoders)
    )


_LAYOUTS = [_layout(s) for s in SCHEMAS]
_BY_CLASS = {lay.cls: lay for lay in _LAYOUTS}
# Indexed by the 4-bit type number; None for numbers no message uses.
_by_id = {s.type_id: lay for s, lay in zip(SCHEMAS, _LAYOUTS, strict=True)}
_BY_TYPE: tuple[_Layout | None, ...] = tuple(_by_id.get(t) for t in range(1 << _TYPE_BITS))
_MIN_SIZE = min(lay.size for lay in _LAYOUTS)
_MAX_SIZE = max(lay.size for lay in _LAYOUTS)

SIZES: MappingProxyType[type[Message], int] = MappingProxyType(
    {lay.cls: lay.size for lay in _LAYOUTS}
)
"""The fixed frame size in bytes of each message type, header, CRC and tag included."""


def _check_key(key: bytes) -> None:
    if len(key) != KEY_BYTES:
        raise ValueError(f"a mission key is {KEY_BYTES} bytes, got {len(key)}")


def encode(msg: Message, key: bytes) -> bytes:
    """The frame carrying ``msg``, authenticated with the mission ``key``.

    Raises ValueError naming the field when a value is outside its field's range (callers
    clamp; the codec never does, so a bad value is loud), TypeError for a non-message.
    """
    layout = _BY_CLASS.get(type(msg))
    if layout is None:
        raise TypeError(f"{type(msg).__name__} is not an acoustic message")
    _check_key(key)
    word = layout.prefix
    for enc, value in zip(layout.encoders, astuple(msg), strict=True):
        word |= enc(value)
    body = word.to_bytes(layout.body_bytes, "big")
    tag = hmac.digest(key, body, "sha256")[:_TAG_BYTES]
    return body + crc_hqx(body, _CRC_INIT).to_bytes(_CRC_BYTES, "big") + tag


def decode(data: bytes | bytearray | memoryview, key: bytes) -> Message:
    """The message in frame ``data``, or FrameError saying which check failed.

    Checks, in order: length within the smallest..largest frame (short/long), CRC (crc),
    tag (auth), version, type, exact length for the type (short/long), then each field's
    range, padding and unused slots (range). Any bytes-like ``data`` gives a message or
    FrameError; data that is not bytes-like, or a key that is not 32 bytes, is a caller's
    bug and raises TypeError or ValueError.
    """
    _check_key(key)
    if type(data) is not bytes:
        data = memoryview(data).tobytes()
    if type(key) is bytes:
        return _decode_cached(data, key)
    return _decode(data, key)


def _decode(data: bytes, key: bytes) -> Message:
    n = len(data)
    if n < _MIN_SIZE:
        raise FrameError(Reason.SHORT, f"{n} bytes")
    if n > _MAX_SIZE:
        raise FrameError(Reason.LONG, f"{n} bytes")
    body = data[:-_TRAILER_BYTES]
    if crc_hqx(body, _CRC_INIT) != int.from_bytes(data[-_TRAILER_BYTES:-_TAG_BYTES], "big"):
        raise FrameError(Reason.CRC)
    tag = hmac.digest(key, body, "sha256")[:_TAG_BYTES]
    if not hmac.compare_digest(tag, data[-_TAG_BYTES:]):
        raise FrameError(Reason.AUTH)
    first = data[0]
    if first >> (8 - _VERSION_BITS) != VERSION:
        raise FrameError(Reason.VERSION, str(first >> (8 - _VERSION_BITS)))
    type_id = (first >> (8 - _VERSION_BITS - _TYPE_BITS)) & ((1 << _TYPE_BITS) - 1)
    layout = _BY_TYPE[type_id]
    if layout is None:
        raise FrameError(Reason.TYPE, str(type_id))
    if n != layout.size:
        reason = Reason.SHORT if n < layout.size else Reason.LONG
        raise FrameError(reason, f"{n} bytes for a {layout.size}-byte {layout.cls.__name__}")
    word = int.from_bytes(body, "big")
    if word & layout.pad_mask:
        raise FrameError(Reason.RANGE, "padding")
    return layout.cls(*[dec(word) for dec in layout.decoders])


# A broadcast frame reaches every other robot as the same bytes: decode it once. Messages
# are frozen, so the receivers may share one; rejected frames are not kept (they raise).
_decode_cached = functools.lru_cache(maxsize=_DECODE_CACHE)(_decode)
