"""Encode and decode rates of the acoustic frame codec, per message type, on one core.

Run as ``python -m bench.bench_acoustic``. Messages are random over each type's whole
field ranges, generated from the same field tables the codec packs.
"""

from __future__ import annotations

import random
import time
from collections.abc import Callable

from protocol.acoustic import SCHEMAS, SIZES, Message, decode, encode
from protocol.acoustic.fields import Enumerated, Field, Flags, Group, Repeated, Scaled, UInt
from protocol.acoustic.messages import HEADER_FIELDS, Schema
from protocol.mission_key import default_key

MESSAGES_PER_TYPE = 1000
RUNS = 3
RUN_SECONDS = 0.15


def random_value(field: Field, rng: random.Random) -> object:
    match field:
        case Scaled():
            return rng.uniform(field.min, field.max)
        case UInt():
            return rng.randint(field.min, field.top)
        case Enumerated():
            return rng.choice(list(field.type))
        case Flags():
            return field.type(rng.getrandbits(field.bits))
        case Group():
            parts = [random_value(p, rng) for p in field.parts]
            return tuple(parts) if field.make is None else field.make(*parts)
        case Repeated():
            n = rng.randint(0, field.capacity)
            return tuple(random_value(field.item, rng) for _ in range(n))
    raise TypeError(field)


def random_messages(schema: Schema, rng: random.Random) -> list[Message]:
    fields = HEADER_FIELDS + schema.fields
    return [schema.cls(*(random_value(f, rng) for f in fields)) for _ in range(MESSAGES_PER_TYPE)]


def rate(op: Callable[[object, bytes], object], items: list, key: bytes) -> float:
    """Items per second: the best of RUNS runs, each repeating the list for RUN_SECONDS.

    The best run is the one least disturbed by whatever else shares the machine.
    """
    best = 0.0
    for _ in range(RUNS):
        done, start = 0, time.perf_counter()
        while (elapsed := time.perf_counter() - start) < RUN_SECONDS:
            for item in items:
                op(item, key)
            done += len(items)
        best = max(best, done / elapsed)
    return best


def main() -> None:
    rng = random.Random(1)
    key = default_key()
    runs = [(s.cls.__name__, str(SIZES[s.cls]), random_messages(s, rng)) for s in SCHEMAS]
    mixed = [m for _, _, msgs in runs for m in msgs]
    rng.shuffle(mixed)
    runs.append(("all", "", mixed))
    print(f"{'type':8} {'bytes':>5} {'encode/s':>10} {'decode/s':>10}")
    for name, size, msgs in runs:
        frames = [encode(m, key) for m in msgs]
        enc, dec = rate(encode, msgs, key), rate(decode, frames, key)
        print(f"{name:8} {size:>5} {enc:>10,.0f} {dec:>10,.0f}")


if __name__ == "__main__":
    main()
