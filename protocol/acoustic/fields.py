"""Declarative DCCL-style field specs, and the bit packers each spec builds for itself.

A spec knows its width in bits. Given the shift at which it sits in a frame's body (one
big-endian integer), it returns an encoder ``value -> raw << shift`` and a decoder
``body -> value`` with the shift, mask and scale baked in, so the codec's per-frame work
is a few closure calls per message field and no table lookups or per-field objects.
"""

from __future__ import annotations

import enum
import operator
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

Encoder = Callable[[Any], int]
Decoder = Callable[[int], Any]


class Reason(enum.StrEnum):
    """Why ``decode`` rejected a frame."""

    SHORT = "short"
    LONG = "long"
    CRC = "crc"
    AUTH = "auth"
    VERSION = "version"
    TYPE = "type"
    RANGE = "range"


class FrameError(Exception):
    """A received frame that is not a valid message; ``reason`` says which check failed.

    Defined here rather than in the codec because the field decoders raise the "range" case.
    """

    def __init__(self, reason: Reason, detail: str = "") -> None:
        # Both in args so the exception pickles (multiprocessing, log queues) intact.
        super().__init__(reason, detail)
        self.reason = reason
        self.detail = detail

    def __str__(self) -> str:
        return f"{self.reason}: {self.detail}" if self.detail else str(self.reason)


def _as_int(value: int, path: str) -> int:
    """``value`` as a plain int; numpy integers pass, floats do not (3.0 is likely a bug)."""
    try:
        return operator.index(value)
    except TypeError:
        raise TypeError(f"{path} = {value!r} is not an integer") from None


@dataclass(frozen=True)
class Scaled:
    """A bounded decimal quantity: ``min``..``max`` in steps of ``resolution``.

    Sent as the step count above ``min``, rounded to the nearest step. Encode accepts a
    value that rounds onto a step within the range (so up to half a step outside it).
    """

    name: str
    min: float
    max: float
    resolution: float

    def __post_init__(self) -> None:
        if abs(self.steps * self.resolution - (self.max - self.min)) > self.resolution * 1e-6:
            raise ValueError(f"{self.name}: range is not a whole number of resolution steps")

    @property
    def steps(self) -> int:
        """The largest raw value."""
        return round((self.max - self.min) / self.resolution)

    @property
    def bits(self) -> int:
        # steps.bit_length() == ceil(log2(steps + 1)), exactly, without float log.
        return self.steps.bit_length()

    @property
    def max_error(self) -> float:
        return self.resolution / 2

    def clamp(self, value: float) -> float:
        """``value`` moved into ``min``..``max``: what a sender may always encode."""
        return float(min(max(value, self.min), self.max))

    def encoder(self, shift: int, path: str) -> Encoder:
        lo, hi, steps = self.min, self.max, self.steps
        scale, offset = self._scale()

        def encode(value: float) -> int:
            try:
                raw = round(value * scale - offset)
            except (ValueError, OverflowError):  # NaN, infinity
                raw = -1
            if not 0 <= raw <= steps:
                raise ValueError(f"{path} = {value!r} is outside [{lo}, {hi}]")
            return raw << shift

        return encode

    def decoder(self, shift: int, path: str) -> Decoder:
        steps, mask = self.steps, (1 << self.bits) - 1
        scale, offset = self._scale()

        def decode(body: int) -> float:
            raw = (body >> shift) & mask
            if raw > steps:
                raise FrameError(Reason.RANGE, path)
            return (raw + offset) / scale

        return decode

    def _scale(self) -> tuple[float, float]:
        """Steps per unit, and ``min`` counted in steps.

        Decoding as (raw + offset) / scale, both integral when the resolution is 1/n and
        ``min`` a multiple of it, gives the double nearest the decimal step (12.3, where
        min + raw * resolution gives 12.299999999999997), so values print as meant.
        """
        scale = 1 / self.resolution
        return scale, self.min * scale


@dataclass(frozen=True)
class UInt:
    """An unsigned integer of ``bits`` bits, sent as is; valid values are ``min``..``max``."""

    name: str
    bits: int
    min: int = 0
    max: int | None = None  # None: every value the bits can hold

    @property
    def top(self) -> int:
        return (1 << self.bits) - 1 if self.max is None else self.max

    def clamp(self, value: int) -> int:
        """``value`` moved into ``min``..``top``: a count that saturates at the field's end."""
        return min(max(value, self.min), self.top)

    def wrap(self, value: int) -> int:
        """``value`` counted modulo the field's range: a counter that wraps (a sequence)."""
        return self.min + (value - self.min) % (self.top - self.min + 1)

    @property
    def max_error(self) -> float:
        return 0.0

    def encoder(self, shift: int, path: str) -> Encoder:
        lo, hi = self.min, self.top

        def encode(value: int) -> int:
            raw = _as_int(value, path)
            if not lo <= raw <= hi:
                raise ValueError(f"{path} = {value!r} is outside [{lo}, {hi}]")
            return raw << shift

        return encode

    def decoder(self, shift: int, path: str) -> Decoder:
        lo, hi, mask = self.min, self.top, (1 << self.bits) - 1
        if lo == 0 and hi == mask:

            def decode_any(body: int) -> int:
                return (body >> shift) & mask

            return decode_any

        def decode(body: int) -> int:
            raw = (body >> shift) & mask
            if not lo <= raw <= hi:
                raise FrameError(Reason.RANGE, path)
            return raw

        return decode


@dataclass(frozen=True)
class Enumerated:
    """An IntEnum (``type``) sent as its value in ``bits`` bits; undefined values are invalid."""

    name: str
    type: type[enum.IntEnum]
    bits: int

    def __post_init__(self) -> None:
        if max(self.type) >= 1 << self.bits or min(self.type) < 0:
            raise ValueError(f"{self.name}: {self.type.__name__} does not fit {self.bits} bits")

    @property
    def max_error(self) -> float:
        return 0.0

    def encoder(self, shift: int, path: str) -> Encoder:
        members = {int(m): m for m in self.type}

        def encode(value: enum.IntEnum) -> int:
            if value not in members:
                raise ValueError(f"{path} = {value!r} is not a {self.type.__name__}")
            return int(value) << shift

        return encode

    def decoder(self, shift: int, path: str) -> Decoder:
        mask = (1 << self.bits) - 1
        members = {int(m): m for m in self.type}
        # Indexed by raw value; None marks the values the enum does not define.
        table = tuple(members.get(v) for v in range(mask + 1))

        def decode(body: int) -> enum.IntEnum:
            member = table[(body >> shift) & mask]
            if member is None:
                raise FrameError(Reason.RANGE, path)
            return member

        return decode


@dataclass(frozen=True)
class Flags:
    """An IntFlag (``type``) sent as a ``bits``-bit field; every bit pattern is valid."""

    name: str
    type: type[enum.IntFlag]
    bits: int

    @property
    def max_error(self) -> float:
        return 0.0

    def encoder(self, shift: int, path: str) -> Encoder:
        top = (1 << self.bits) - 1

        def encode(value: enum.IntFlag) -> int:
            raw = _as_int(value, path)
            if not 0 <= raw <= top:
                raise ValueError(f"{path} = {value!r} does not fit {self.bits} bits")
            return raw << shift

        return encode

    def decoder(self, shift: int, path: str) -> Decoder:
        mask = (1 << self.bits) - 1
        table = tuple(self.type(v) for v in range(mask + 1))  # IntFlag() is slow; look up

        def decode(body: int) -> enum.IntFlag:
            return table[(body >> shift) & mask]

        return decode


Leaf = Scaled | UInt | Enumerated | Flags


@dataclass(frozen=True)
class Group:
    """Several leaf fields sent back to back and seen as one value.

    ``make`` builds the value from the parts in order; None means a plain tuple (a position).
    A value made by ``make`` is split again by reading the attributes named like the parts.
    """

    name: str
    parts: tuple[Leaf, ...]
    make: Callable[..., Any] | None = None

    @property
    def bits(self) -> int:
        return sum(p.bits for p in self.parts)

    def clamp(self, value: Iterable[float]) -> tuple:
        """Each part clamped into its range (a group of Scaled or UInt parts: a position)."""
        return tuple(p.clamp(v) for p, v in zip(self.parts, value, strict=True))

    @property
    def max_error(self) -> float:
        return max(p.max_error for p in self.parts)

    def _placed(self, shift: int, path: str) -> list[tuple[Leaf, int, str]]:
        """Each part with its own shift and dotted path; the first part is most significant."""
        placed = []
        for part in reversed(self.parts):
            placed.append((part, shift, f"{path}.{part.name}"))
            shift += part.bits
        return placed[::-1]

    def encoder(self, shift: int, path: str) -> Encoder:
        encoders = [p.encoder(s, sub) for p, s, sub in self._placed(shift, path)]
        n = len(encoders)
        if self.make is None:

            def encode_tuple(value: tuple) -> int:
                if len(value) != n:
                    raise ValueError(f"{path} = {value!r} does not have {n} values")
                word = 0
                for enc, v in zip(encoders, value, strict=True):
                    word |= enc(v)
                return word

            return encode_tuple

        names = [p.name for p in self.parts]

        def encode_attrs(value: Any) -> int:
            word = 0
            for enc, name in zip(encoders, names, strict=True):
                word |= enc(getattr(value, name))
            return word

        return encode_attrs

    def decoder(self, shift: int, path: str) -> Decoder:
        decoders = [p.decoder(s, sub) for p, s, sub in self._placed(shift, path)]
        make = self.make
        if make is None:

            def decode_tuple(body: int) -> tuple:
                return tuple([d(body) for d in decoders])

            return decode_tuple

        def decode_made(body: int) -> Any:
            return make(*[d(body) for d in decoders])

        return decode_made


@dataclass(frozen=True)
class Repeated:
    """Up to ``capacity`` values of a one-byte ``item``: a count, then ``capacity`` slots.

    Every slot is always sent, so each message type's frame size stays fixed; unused slots
    are zero. The value is a tuple. Items are whole bytes so that the slots pack and unpack
    in one ``bytes`` conversion instead of a Python loop.
    """

    name: str
    item: UInt
    capacity: int

    def __post_init__(self) -> None:
        if self.item.bits != 8:
            raise ValueError(f"{self.name}: repeated items must be 8 bits")

    @property
    def count_bits(self) -> int:
        return self.capacity.bit_length()

    @property
    def bits(self) -> int:
        return self.count_bits + self.capacity * 8

    @property
    def max_error(self) -> float:
        return 0.0

    def encoder(self, shift: int, path: str) -> Encoder:
        cap, lo, hi = self.capacity, self.item.min, self.item.top
        count_shift = shift + cap * 8

        def encode(value: tuple) -> int:
            n = len(value)
            if n > cap:
                raise ValueError(f"{path} has {n} items, at most {cap} fit")
            try:
                items = bytes(value)
            except TypeError:
                raise TypeError(f"{path} = {value!r} holds a non-integer") from None
            except ValueError:  # an item outside 0..255
                items = None
            if items is None or (n and not (lo <= min(items) and max(items) <= hi)):
                raise ValueError(f"{path} = {value!r} has items outside [{lo}, {hi}]")
            # Slot 0 is the most significant, right after the count.
            slots = int.from_bytes(items, "big") << (8 * (cap - n))
            return n << count_shift | slots << shift

        return encode

    def decoder(self, shift: int, path: str) -> Decoder:
        cap, lo, hi = self.capacity, self.item.min, self.item.top
        count_shift, count_mask = shift + cap * 8, (1 << self.count_bits) - 1
        slots_mask = (1 << (cap * 8)) - 1

        def decode(body: int) -> tuple:
            n = (body >> count_shift) & count_mask
            if n > cap:
                raise FrameError(Reason.RANGE, f"{path} count")
            slots = ((body >> shift) & slots_mask).to_bytes(cap, "big")
            # Unused slots must be zero so each value has exactly one encoding.
            if slots[n:].count(0) != cap - n:
                raise FrameError(Reason.RANGE, f"{path} unused slot")
            items = slots[:n]
            if n and not (lo <= min(items) and max(items) <= hi):
                raise FrameError(Reason.RANGE, path)
            return tuple(items)

        return decode


Field = Leaf | Group | Repeated


def quantisation_error(field: Field) -> float:
    """The largest difference between a value in ``field``'s range and its decoded value."""
    return field.max_error
