"""A modem's transmit queue, after Goby3's acomms queue (goby/acomms/queue).

One sub-queue per message type, each with a rule: priority, time to live, maximum
length and order. The type is read from the frame's first byte (version 3 bits, then
type 4 bits; protocol/acoustic/codec.py), so nothing is decoded.

- The next frame is the head of the non-empty sub-queue with the highest priority (ties:
  the one queued first). Goby's priority grows with the time since a queue last sent;
  here it is a fixed order, LOCKED > AWARD > NOTICE > BID > SHARE = STATUS_SHARE > STATUS
  by default.
- ``newest_first``: that type sends its newest frame first (a stack), else the oldest.
- ``max_len``: when a push overflows a sub-queue, Goby's rule drops one: the oldest if
  newest_first, else the frame just pushed (Queue::push_message).
- ``ttl_s``: a frame still queued that long after it was pushed is dropped as expired
  when the modem next looks at the queue.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

from protocol import acoustic as ac

_TYPE = {s.cls: s.type_id for s in ac.SCHEMAS}  # the 4-bit numbers, from the codec's table
STATUS, NOTICE, BID, AWARD, SHARE, LOCKED, STATUS_SHARE = (
    _TYPE[c] for c in (ac.Status, ac.Notice, ac.Bid, ac.Award, ac.Share, ac.Locked, ac.StatusShare)
)


@dataclass(frozen=True, slots=True)
class QueueRule:
    priority: int  # higher goes first
    ttl_s: float = math.inf
    max_len: int = 0  # 0: unbounded
    newest_first: bool = False


# TTLs follow the brain's own horizons (firmware_py/search/types.py): an award is waited
# for 12 s, a share is kept 90 s, a status is sent every 10 s.
DEFAULT_RULES: Mapping[int, QueueRule] = MappingProxyType(
    {
        LOCKED: QueueRule(priority=6, ttl_s=600.0, max_len=8),
        AWARD: QueueRule(priority=5, ttl_s=12.0, max_len=4),
        NOTICE: QueueRule(priority=4, ttl_s=60.0, max_len=4),
        BID: QueueRule(priority=3, ttl_s=12.0, max_len=4),
        SHARE: QueueRule(priority=2, ttl_s=60.0, max_len=2, newest_first=True),
        STATUS_SHARE: QueueRule(priority=2, ttl_s=60.0, max_len=2, newest_first=True),  # a SHARE
        STATUS: QueueRule(priority=1, ttl_s=10.0, max_len=1, newest_first=True),
    }
)
FALLBACK_RULE = QueueRule(priority=0, ttl_s=60.0, max_len=4)  # unknown types


def frame_type(frame: bytes) -> int:
    """The 4-bit message type of an encoded frame (0 for an empty one)."""
    return (frame[0] >> 1) & 0x0F if frame else 0


@dataclass(slots=True)
class Queued:
    frame: bytes
    kind: int  # message type
    t_queued: float
    expires_s: float
    priority: int
    seq: int  # push order


class TxQueue:
    def __init__(
        self, rules: Mapping[int, QueueRule] = DEFAULT_RULES, fallback: QueueRule = FALLBACK_RULE
    ) -> None:
        self.rules = rules
        self.fallback = fallback
        self._subs: dict[int, deque[Queued]] = {}
        self._seq = 0
        self._len = 0

    def __len__(self) -> int:
        return self._len

    def push(
        self,
        t: float,
        frame: bytes,
        priority: int | None = None,
        ttl_s: float | None = None,
    ) -> Queued | None:
        """Queue a frame; returns the frame dropped by an overflow (maybe this one), if any.

        ``priority`` and ``ttl_s`` override the type's rule for this frame; the priority
        counts once the frame is next in its type's sub-queue.
        """
        kind = frame_type(frame)
        rule = self.rules.get(kind, self.fallback)
        self._seq += 1
        q = Queued(
            frame,
            kind,
            t,
            t + (rule.ttl_s if ttl_s is None else ttl_s),
            rule.priority if priority is None else priority,
            self._seq,
        )
        sub = self._subs.setdefault(kind, deque())
        sub.append(q)
        self._len += 1
        if rule.max_len and len(sub) > rule.max_len:
            self._len -= 1
            return sub.popleft() if rule.newest_first else sub.pop()
        return None

    def expire(self, t: float) -> list[Queued]:
        """Remove and return every frame whose time to live has passed by t."""
        out: list[Queued] = []
        for sub in self._subs.values():
            if any(q.expires_s < t for q in sub):
                keep = [q for q in sub if q.expires_s >= t]
                out.extend(q for q in sub if q.expires_s < t)
                sub.clear()
                sub.extend(keep)
        self._len -= len(out)
        return out

    def peek(self) -> Queued | None:
        """The frame that would go next, left in the queue."""
        best: Queued | None = None
        for kind, sub in self._subs.items():
            if not sub:
                continue
            q = sub[-1] if self.rules.get(kind, self.fallback).newest_first else sub[0]
            if best is None or (q.priority, -q.seq) > (best.priority, -best.seq):
                best = q
        return best

    def pop(self) -> Queued | None:
        """Remove and return the frame that goes next."""
        q = self.peek()
        if q is not None:
            sub = self._subs[q.kind]
            if sub[0] is q:
                sub.popleft()
            else:
                sub.pop()
            self._len -= 1
        return q
