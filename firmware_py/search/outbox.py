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
  pacer) every message goes at once, in the order it was made;
- a STATUS and a SHARE that both wait go together as one STATUS_SHARE where it fits the
  turn: one turn, one preamble and one header for both facts.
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
        self.counts: Counter[str] = Counter()  # superseded, expired, bundled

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
        ranked = sorted(self._waiting, key=lambda k: -self._value(self._waiting[k], t))
        for key in ranked:
            w = self._waiting[key]
            partner = _partner(w.cls, ranked, self._waiting)
            if partner is not None and self.pacer.open(t, ac.SIZES[ac.StatusShare]):
                return [self._go(t, key, partner)]
            if self.pacer.open(t, ac.SIZES[w.cls]):
                return [self._go(t, key)]
        return []

    def _go(self, t: float, *keys: Hashable) -> tuple[type[ac.Message], dict[str, Any]]:
        """Send the messages waiting under ``keys``: one, or a STATUS and a SHARE bundled."""
        sent = {w.cls: w.fields for w in (self._waiting.pop(k) for k in keys)}
        for cls in sent:
            self._last_sent[cls] = t
        self.pacer.sent(t)  # type: ignore[union-attr]
        if len(sent) == 1:
            return next(iter(sent.items()))
        self.counts["bundled"] += 1
        share, status = sent[ac.Share], dict(sent[ac.Status])
        status.pop("goal", None)  # a capturing robot's goal lies in its claimed sphere
        return ac.StatusShare, {**share, **status, "share_position": share["position"]}

    def _value(self, w: _Waiting, t: float) -> float:
        rule = self.rules[w.cls]
        since = t - self._last_sent.get(w.cls, w.made - 1.0)
        return rule.priority * since / rule.ttl_s

    def __len__(self) -> int:
        return len(self._waiting)


_PARTNER = {ac.Status: ac.Share, ac.Share: ac.Status}  # the types a STATUS_SHARE carries


def _partner(cls: type[ac.Message], ranked: list[Hashable], waiting: dict) -> Hashable | None:
    """The key of the most valuable waiting message that may go with one of ``cls``."""
    other = _PARTNER.get(cls)
    return next((k for k in ranked if waiting[k].cls is other), None)
