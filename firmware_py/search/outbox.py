"""What the brain has to say, waiting for its turn on the modem.

A message waits here, not in the modem, so that what goes when the modem's turn comes is
the most valuable fresh one, not the oldest:

- one message per (type, target) waits: a newer STATUS, SHARE or AWARD for the same
  target replaces the one still waiting (``superseded``), as only the newest counts;
- each type has a priority and a time to live (``Rule``); one past its TTL is dropped
  (``expired``), as its exchange is over by then;
- at each turn the waiting message of the highest value goes, value = priority × (time
  since its type last went) / TTL, so a type kept waiting rises until it goes (the dynamic
  priority of Goby's queues);
- a turn comes when the ``Pacer`` says (schedule.py): the start of the robot's own slot
  under TDMA, else once per its share of the channel. With no airtime to share (no
  pacer) every message goes at once, in the order it was made.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Hashable
from dataclasses import dataclass
from typing import Any

from firmware_py.search.schedule import Pacer
from protocol import acoustic as ac
from protocol.scenario import SearchParams


@dataclass(frozen=True, slots=True)
class Rule:
    priority: float
    ttl_s: float


def rules_for(prm: SearchParams) -> dict[type[ac.Message], Rule]:
    """Each type's priority and TTL, from the brain's (paced) timings: a bid or notice is
    worth nothing once the bid window is over, an award once the award wait is; a lock
    outranks everything, STATUS comes last."""
    return {
        ac.Locked: Rule(8.0, 2.0 * prm.status_period_s),
        ac.Award: Rule(6.0, prm.award_wait_s),
        ac.Notice: Rule(5.0, prm.bid_window_s),
        ac.Bid: Rule(5.0, prm.bid_window_s),
        ac.Share: Rule(3.0, prm.share_max_age_s),
        ac.Status: Rule(1.0, prm.status_period_s),
    }


@dataclass(slots=True)
class _Waiting:
    cls: type[ac.Message]
    fields: dict[str, Any]
    made: float


class Outbox:
    def __init__(self, pacer: Pacer | None, rules: dict[type[ac.Message], Rule]) -> None:
        self.pacer, self.rules = pacer, rules  # no pacer: no airtime to share
        self._waiting: dict[Hashable, _Waiting] = {}  # insertion order: the order made
        self._last_sent: dict[type[ac.Message], float] = {}
        self.counts: Counter[str] = Counter()  # superseded, expired

    def put(self, t: float, cls: type[ac.Message], fields: dict[str, Any]) -> None:
        key = (cls, fields.get("target"))
        if self._waiting.pop(key, None) is not None:
            self.counts["superseded"] += 1
        self._waiting[key] = _Waiting(cls, fields, t)

    def release(self, t: float) -> list[tuple[type[ac.Message], dict[str, Any]]]:
        """What goes to the modem at ``t``: all that waits with no airtime to share, else
        at most one message, on the robot's turn."""
        if self.pacer is None:
            out = [(w.cls, w.fields) for w in self._waiting.values()]
            self._waiting.clear()
            return out
        for key in [k for k, w in self._waiting.items() if t - w.made > self.rules[w.cls].ttl_s]:
            del self._waiting[key]
            self.counts["expired"] += 1
        # the most valuable message that may go now (under TDMA, late in the slot, a
        # shorter one may still fit where the best does not)
        for key in sorted(self._waiting, key=lambda k: -self._value(self._waiting[k], t)):
            w = self._waiting[key]
            if self.pacer.open(t, ac.SIZES[w.cls]):
                del self._waiting[key]
                self._last_sent[w.cls] = t
                self.pacer.sent(t)
                return [(w.cls, w.fields)]
        return []

    def _value(self, w: _Waiting, t: float) -> float:
        rule = self.rules[w.cls]
        since = t - self._last_sent.get(w.cls, w.made - 1.0)
        return rule.priority * since / rule.ttl_s

    def __len__(self) -> int:
        return len(self._waiting)
