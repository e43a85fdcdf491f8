"""Time-windowed impairments the acoustic channel applies on top of the physics.

An ``Impairment`` is active for at_s <= t < at_s + duration_s, judged at the time the frame
went into the water. ``robot`` limits it to the links from or to that robot (None: every
link). Kinds:

- ``loss``: each frame is lost with probability ``rate`` (outcome ``injected_loss``).
- ``burst``: Gilbert-Elliott loss, a two-state Markov chain per directed link, stepped
  once per frame that reaches the loss check (good -> bad with ``p_gb``, bad -> good with
  ``p_bg``), then the frame is lost with ``loss_good`` or ``loss_bad`` of the new state.
  With loss_good 0 and loss_bad 1: mean burst length 1 / p_bg frames, loss rate
  p_gb / (p_gb + p_bg) (E. N. Gilbert, Bell Syst. Tech. J. 39, 1960; E. O. Elliott, 1963).
- ``partition``: no robot hears one in another of ``groups`` (outcome ``partition``; the
  frame does not interfere there either). Robots in no group form one more group.
- ``delay``: delivery later by ``delay_s`` plus uniform(0, ``jitter_s``).
- ``reorder``: with probability ``rate`` a frame is held back by uniform(0, ``delay_s``),
  so later frames can overtake it.
- ``duplicate``: with probability ``rate`` the frame is delivered twice.
- ``corrupt``: with probability ``rate``, ``bits`` distinct random bits are flipped: the
  frame is delivered, and the receiver's decoder will reject it (CRC, tag).

The scenario's ``acoustic_loss`` and ``acoustic_partition`` faults map onto ``loss`` and
``partition`` (``from_fault``); runtime injection goes through ``Impairment`` too.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Literal

import msgspec
import numpy as np

from protocol.scenario.schema import (
    ACOUSTIC_FAULTS,
    AcousticBurst,
    AcousticCorrupt,
    AcousticDelay,
    AcousticDuplicate,
    AcousticLoss,
    AcousticPartition,
    AcousticReorder,
    Fault,
)

Kind = Literal["loss", "burst", "partition", "delay", "reorder", "duplicate", "corrupt"]
KINDS: tuple[str, ...] = ("loss", "burst", "partition", "delay", "reorder", "duplicate", "corrupt")
_REST = -1  # the group of robots no group names


@dataclass(frozen=True, slots=True)
class Impairment:
    kind: Kind
    at_s: float = 0.0
    duration_s: float = math.inf
    robot: int | None = None
    rate: float = 0.0  # loss: P(lost); reorder, duplicate, corrupt: P(applied)
    p_gb: float = 0.0  # burst
    p_bg: float = 1.0
    loss_good: float = 0.0
    loss_bad: float = 1.0
    groups: tuple[tuple[int, ...], ...] = ()  # partition
    delay_s: float = 0.0  # delay: fixed extra; reorder: longest hold
    jitter_s: float = 0.0  # delay
    bits: int = 1  # corrupt

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"unknown impairment {self.kind!r}; one of {', '.join(KINDS)}")
        for name in ("rate", "p_gb", "p_bg", "loss_good", "loss_bad"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{self.kind}: {name} must be within 0..1")
        if self.duration_s < 0 or self.delay_s < 0 or self.jitter_s < 0:
            raise ValueError(f"{self.kind}: durations and delays must not be negative")
        if self.kind == "partition" and len(self.groups) < 2:
            raise ValueError("partition: needs at least two groups")
        if self.kind == "corrupt" and self.bits < 1:
            raise ValueError("corrupt: bits must be at least 1")

    def active(self, t: float) -> bool:
        return self.at_s <= t < self.at_s + self.duration_s

    def touches(self, src: int, dst: int) -> bool:
        return self.robot is None or self.robot == src or self.robot == dst


_KIND_OF: dict[type, Kind] = {
    AcousticLoss: "loss",
    AcousticPartition: "partition",
    AcousticBurst: "burst",
    AcousticDelay: "delay",
    AcousticReorder: "reorder",
    AcousticDuplicate: "duplicate",
    AcousticCorrupt: "corrupt",
}


def from_fault(fault: Fault) -> Impairment:
    """The impairment for a scenario (or FaultCommand) acoustic fault; ValueError for a
    fault that is not the acoustic channel's."""
    kind = _KIND_OF.get(type(fault))
    if kind is None:
        raise ValueError(f"{type(fault).__name__} is not an acoustic fault")
    fields = msgspec.structs.asdict(fault)
    if "groups" in fields:
        fields["groups"] = tuple(tuple(g) for g in fields["groups"])
    return Impairment(kind, **fields)


def impairments_from(faults: Iterable[Fault]) -> list[Impairment]:
    """The acoustic faults of a scenario's [[faults]], as impairments; others are skipped."""
    return [from_fault(f) for f in faults if isinstance(f, ACOUSTIC_FAULTS)]


def flip_bits(frame: bytes, k: int, rng: np.random.Generator) -> bytes:
    """The frame with k distinct random bits flipped (all of them if it has fewer)."""
    n = 8 * len(frame)
    out = bytearray(frame)
    for p in rng.choice(n, size=min(k, n), replace=False):
        out[p >> 3] ^= 0x80 >> (p & 7)
    return bytes(out)


class Faults:
    """The impairments in force, and the Gilbert-Elliott states of their links."""

    def __init__(self, impairments: Iterable[Impairment] = ()) -> None:
        self._imps: list[Impairment] = []
        self._bad: dict[tuple[int, int, int], bool] = {}  # (impairment, src, dst) -> bad
        for imp in impairments:
            self.add(imp)

    def __len__(self) -> int:
        return len(self._imps)

    def add(self, imp: Impairment) -> None:
        self._imps.append(imp)

    def partitioned(self, t: float, a: int, b: int) -> bool:
        for imp in self._imps:
            if imp.kind == "partition" and imp.active(t) and _group(imp, a) != _group(imp, b):
                return True
        return False

    def lost(self, t: float, src: int, dst: int, rng: np.random.Generator) -> bool:
        """Whether loss or burst impairments drop this frame (every chain is stepped)."""
        lost = False
        for i, imp in enumerate(self._imps):
            if not (imp.active(t) and imp.touches(src, dst)):
                continue
            if imp.kind == "loss":
                lost |= bool(rng.random() < imp.rate)
            elif imp.kind == "burst":
                key = (i, src, dst)
                bad = self._bad.get(key, False)
                bad = bool(rng.random() >= imp.p_bg) if bad else bool(rng.random() < imp.p_gb)
                self._bad[key] = bad
                lost |= bool(rng.random() < (imp.loss_bad if bad else imp.loss_good))
        return lost

    def shape(
        self, t: float, src: int, dst: int, frame: bytes, rng: np.random.Generator
    ) -> list[tuple[float, bytes]]:
        """The copies to deliver, each with its extra delay (s): one normally, two if duplicated."""
        extra, copies = 0.0, 1
        for imp in self._imps:
            if not (imp.active(t) and imp.touches(src, dst)):
                continue
            if imp.kind == "delay":
                extra += imp.delay_s + (imp.jitter_s * rng.random() if imp.jitter_s else 0.0)
            elif imp.kind == "reorder":
                if rng.random() < imp.rate:
                    extra += imp.delay_s * rng.random()
            elif imp.kind == "corrupt":
                if rng.random() < imp.rate:
                    frame = flip_bits(frame, imp.bits, rng)
            elif imp.kind == "duplicate" and rng.random() < imp.rate:
                copies += 1
        return [(extra, frame)] * copies


def _group(imp: Impairment, robot: int) -> int:
    for i, g in enumerate(imp.groups):
        if robot in g:
            return i
    return _REST
