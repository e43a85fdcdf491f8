"""A DBC message's signals as shifts and masks, built once from cantools' parse of the DBC.

cantools reads the DBC (the source of truth) and is the reference; this is what runs per
frame. cantools' own ``Message.encode``/``decode`` take about 11 µs a frame, most of it
checks and dictionaries the caller (``protocol.thrusters``) has already done; a frame here
is one integer built from the raw signal values and turned into bytes. The tests check
it frame for frame against cantools. Only what our DBC uses is built: little-endian
integer signals without multiplexing; anything else is refused when the DBC is loaded.
"""

from __future__ import annotations

from collections.abc import Sequence

from cantools.database.can import Message as DbcMessage


class Packer:
    """Pack and unpack one message's signals, in the order of ``names``."""

    def __init__(self, msg: DbcMessage, names: Sequence[str]) -> None:
        self.length = msg.length
        self._sigs: list[tuple[int, int, int, float, float]] = []
        self._ranges: list[tuple[float, float, frozenset[int] | None]] = []
        for name in names:
            s = msg.get_signal_by_name(name)
            if (
                s.byte_order != "little_endian"
                or s.is_float
                or s.is_multiplexer
                or s.multiplexer_ids
            ):
                raise ValueError(f"{msg.name}.{name}: only little-endian integer signals are built")
            sign_bit = 1 << (s.length - 1) if s.is_signed else 0
            self._sigs.append((s.start, (1 << s.length) - 1, sign_bit, s.scale, s.offset))
            # cantools' strict range check, with its slack, so that whatever decodes encodes
            slack = abs(s.scale) * 1e-6
            choices = frozenset(s.choices) if s.choices else None
            self._ranges.append((s.minimum - slack, s.maximum + slack, choices))

    def invalid(self, values: Sequence[float]) -> int:
        """The index of the first value outside its signal's range or value table (NaN
        and infinities included), or -1 when all are valid."""
        for i, ((lo, hi, choices), v) in enumerate(zip(self._ranges, values, strict=True)):
            if not lo <= v <= hi or (choices is not None and v not in choices):
                return i
        return -1

    def pack(self, values: Sequence[float]) -> bytes:
        """The frame's data for these physical values (already checked against the DBC's
        ranges): raw = round((value - offset) / scale), as cantools rounds."""
        raw = 0
        for (start, mask, _, scale, offset), v in zip(self._sigs, values, strict=True):
            raw |= (round((v - offset) / scale) & mask) << start
        return raw.to_bytes(self.length, "little")

    def unpack(self, data: bytes) -> list[float]:
        """The physical values in a frame's data: raw * scale + offset, as cantools does."""
        raw = int.from_bytes(data, "little")
        out = []
        for start, mask, sign_bit, scale, offset in self._sigs:
            r = (raw >> start) & mask
            if r & sign_bit:
                r -= mask + 1
            out.append(r * scale + offset)
        return out
