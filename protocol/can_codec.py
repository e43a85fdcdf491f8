"""A DBC message's signals as shifts and masks, compiled once from cantools' parse of the DBC.

cantools reads the DBC (the source of truth) and is the reference; this is what runs per
frame. cantools' own ``Message.encode``/``decode`` take about 11 µs a frame, most of it
checks and dictionaries the caller (``protocol.thrusters``) has already done. Here each
message gets two functions, generated at import from its signal table with every shift,
mask, scale and limit written in as a constant: ``read`` (bytes to checked, typed values)
and ``write`` (checked values to bytes), one integer each way. The tests check them frame
for frame against cantools. Only what our DBC uses is built: little-endian integer
signals without multiplexing; anything else is refused when the DBC is loaded.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from cantools.database.can import Message as DbcMessage
from cantools.database.can import Signal


class OutOfRange(ValueError):
    """Signal ``index`` (in the packer's order) holds ``value``, outside its DBC range or
    value table (NaN and infinities included)."""

    def __init__(self, index: int, value: float) -> None:
        super().__init__(index, value)
        self.index = index
        self.value = value


def _check(s: Signal, name: str, i: int) -> list[str]:
    """Source lines raising OutOfRange(i) unless ``name`` is in signal s's range and table:
    cantools' strict check, with its slack, so that whatever decodes encodes."""
    slack = abs(s.scale) * 1e-6
    lo, hi = float(s.minimum - slack), float(s.maximum + slack)
    test = f"{lo!r} <= {name} <= {hi!r}"
    if s.choices:
        test += f" and {name} in {frozenset(s.choices)!r}"
    return [f"    if not ({test}):", f"        raise OutOfRange({i}, {name})"]


def _converts(s: Signal, convert: Callable[[Any], Any]) -> bool:
    """Does ``convert`` change the decoded value (raw * scale + offset)? float does not
    once scale or offset is a float, nor int when both are ints."""
    floats = isinstance(s.scale, float) or isinstance(s.offset, float)
    return not ((convert is float and floats) or (convert is int and not floats))


class Packer:
    """Read and write one message's signals, in the order of ``names``; ``convert`` gives
    each value's type on reading (float, int, bool, an enum class; none: as cantools)."""

    def __init__(
        self,
        msg: DbcMessage,
        names: Sequence[str],
        convert: Sequence[Callable[[Any], Any]] | None = None,
    ) -> None:
        signals = [msg.get_signal_by_name(n) for n in names]
        for s in signals:
            if (
                s.byte_order != "little_endian"
                or s.is_float
                or s.is_multiplexer
                or s.multiplexer_ids
            ):
                where = f"{msg.name}.{s.name}"
                raise ValueError(f"{where}: only little-endian integer signals are built")
        convert = convert or [None] * len(signals)
        env: dict[str, Any] = {"OutOfRange": OutOfRange}
        read = ["def read(data):", "    raw = int.from_bytes(data, 'little')"]
        write = ["def write(values):", f"    {', '.join(f'v{i}' for i in range(len(signals)))},"
                 " = values", "    raw = 0"]  # fmt: skip
        out = []
        for i, (s, conv) in enumerate(zip(signals, convert, strict=True)):
            mask = (1 << s.length) - 1
            read.append(f"    r = (raw >> {s.start}) & {mask}")
            if s.is_signed:
                read.append(f"    if r & {1 << (s.length - 1)}:\n        r -= {mask + 1}")
            read.append(f"    v{i} = r * {s.scale!r} + {s.offset!r}")  # as cantools scales
            read += _check(s, f"v{i}", i)
            if conv is not None and _converts(s, conv):
                env[f"c{i}"] = conv
                out.append(f"c{i}(v{i})")
            else:
                out.append(f"v{i}")
            write += _check(s, f"v{i}", i)
            # raw = round((value - offset) / scale), as cantools rounds
            write.append(f"    raw |= (round((v{i} - {s.offset!r}) / {s.scale!r}) & {mask})"
                         f" << {s.start}")  # fmt: skip
        read.append(f"    return ({', '.join(out)},)")
        write.append(f"    return raw.to_bytes({msg.length}, 'little')")
        exec(compile("\n".join(read + write), f"<{msg.name} packer>", "exec"), env)
        self.read: Callable[[bytes], tuple[Any, ...]] = env["read"]
        """The values in a frame's data; OutOfRange for the first that is invalid."""
        self.write: Callable[[Sequence[float]], bytes] = env["write"]
        """The frame's data for these physical values; OutOfRange for the first invalid."""
