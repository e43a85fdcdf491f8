"""The brain's timings from its modem: what the robot's share of the channel allows.

The ``[search]`` timings (bid window, award wait, STATUS period, peer memory) are what a
fast channel needs. On a slow one a frame waits up to one ``frame_interval_s`` (the
robot's share of the channel, ``protocol.modems.ModemPlan``) for its turn, so each timing
is stretched to cover the exchange it waits for, and never shortened:

- bid window: the NOTICE's turn, then each bidder's turn, then a slot on the water;
- award wait: the bid window, the leader's turn for the AWARD, and its slot;
- STATUS: no more often than one turn in ``STATUS_SHARE``. That is every turn: the
  outbox ranks STATUS below every other frame, so it only takes turns nothing else wants,
  and peers' positions are what the cruise's shared map is made of (one turn in three
  gave micromodem-rate0 at 30% loss a cooperation gain of 0.98, every turn 1.11, 100 runs);
- peer memory: a peer's reported position is remembered across two of its STATUS;
- share age: a shared source (and the silence after which another alliance's target is
  forgotten) lasts at least four turns, the SHAREs between which may each wait one.
"""

from __future__ import annotations

import math
from typing import Protocol

import msgspec
import numpy as np

from protocol.modems import ModemPlan
from protocol.scenario import SearchParams

STATUS_SHARE = 1


def paced(prm: SearchParams, plan: ModemPlan | None) -> SearchParams:
    """``prm`` with its timings stretched to what ``plan`` carries (unchanged with no plan,
    or a modem with no airtime to share)."""
    if plan is None or plan.frame_interval_s == 0.0:
        return prm
    turn, slot = plan.frame_interval_s, plan.slot_s
    bid = max(prm.bid_window_s, 2.0 * turn + slot)
    status = max(prm.status_period_s, STATUS_SHARE * turn)
    return msgspec.structs.replace(
        prm,
        bid_window_s=bid,
        award_wait_s=max(prm.award_wait_s, bid + turn + slot),
        status_period_s=status,
        peer_memory_s=max(prm.peer_memory_s, 2.0 * status),
        share_max_age_s=max(prm.share_max_age_s, 4.0 * turn),
    )


class Pacer(Protocol):
    """When the robot's next frame may go to its modem."""

    def open(self, t: float, nbytes: int) -> bool: ...  # may a frame of nbytes go at t?
    def sent(self, t: float) -> None: ...


class SlotPacer:
    """TDMA: a frame goes in the robot's own slot, one a slot, and only while it will have
    arrived everywhere before the slot ends, so that the modem sends it at once rather
    than holding it for a cycle (the brain steps at its own rate, so it checks)."""

    def __init__(self, plan: ModemPlan, slot: int) -> None:
        self.plan, self.slot = plan, slot
        self._last = -math.inf

    def open(self, t: float, nbytes: int) -> bool:
        p = self.plan
        begin = p.slot_begin(self.slot, t)
        end = t + p.spec.airtime_s(nbytes) + p.reach_s
        return begin <= t and end <= begin + p.slot_s and self._last < begin

    def sent(self, t: float) -> None:
        self._last = t


class IntervalPacer:
    """ALOHA or CSMA: one frame per ``frame_interval_s``; under ALOHA each interval is
    drawn from 0.5 to 1.5 times it, so that robots that once collided do not again."""

    def __init__(self, plan: ModemPlan, rng: np.random.Generator) -> None:
        self.interval, self.rng = plan.frame_interval_s, rng
        self.jitter = plan.spec.mac == "aloha"
        self._next = self.interval * float(self.rng.random())

    def open(self, t: float, nbytes: int) -> bool:
        return t >= self._next

    def sent(self, t: float) -> None:
        scale = 0.5 + float(self.rng.random()) if self.jitter else 1.0
        self._next = t + self.interval * scale


def pacer_for(plan: ModemPlan | None, slot: int, rng: np.random.Generator) -> Pacer | None:
    """The robot's pacer on ``plan`` (None where there is no airtime to share); ``slot``
    is its place in the roster."""
    if plan is None or plan.frame_interval_s == 0.0:
        return None
    return SlotPacer(plan, slot) if plan.spec.mac == "tdma" else IntervalPacer(plan, rng)
