"""The alliance protocol on its own, without a brain: what it sends, reports and returns
for each frame and tick (the brain's stage follows what it returns)."""

from __future__ import annotations

import msgspec
import numpy as np
import pytest

from firmware_py.search.alliance import AllianceProtocol, Change, ref_of, wire_ref
from firmware_py.search.types import EventKind, SearchParams, TargetFlag
from protocol.acoustic import Award, Bid, Notice, TargetRef

PRM = SearchParams(bid_window_s=2.0, award_wait_s=6.0, award_repeats=2, alliance_size=3)
HERE = np.array([10.0, 10.0, 10.0])


class Robot:
    """One robot's protocol with its frames and events recorded."""

    def __init__(self, robot_id: int, prm: SearchParams = PRM) -> None:
        self.sent: list[tuple[type, dict]] = []
        self.events: list[tuple[float, EventKind, dict]] = []
        self.p = AllianceProtocol(
            robot_id, prm, 200.0, 29.4,
            lambda cls, **f: self.sent.append((cls, f)),
            lambda t, kind, **d: self.events.append((t, kind, d)),
        )  # fmt: skip

    def kinds(self) -> list[EventKind]:
        return [k for _, k, _ in self.events]


def notice(src: int, number: int, pos, s: float = 4.0) -> Notice:
    return Notice(src, 0, TargetRef(src, number), tuple(pos), s)


def test_target_refs_round_trip_the_wire():
    assert ref_of(wire_ref((7, 15))) == (7, 15)


def test_an_auction_awards_the_cheapest_bidders_and_repeats_the_award():
    r = Robot(1)
    r.p.open(HERE, 4.0, 0.0)
    assert not r.p.free and r.p.current == (1, 0)
    assert r.sent[0][0] is Notice and r.sent[0][1]["position"] == (10.0, 10.0, 10.0)
    for src, cost in ((2, 5.0), (3, 9.0), (4, 7.0)):
        r.p.on_bid(Bid(src, 0, TargetRef(1, 0), cost), 1.0)
    assert not r.p.close_due(1.9)  # the bid window is still open
    assert r.p.close_due(2.0)
    assert r.p.alliance.members == (1, 2, 4)
    assert r.kinds() == [EventKind.NOTICE, EventKind.AWARD]
    for t in np.arange(2.0, 20.0, 0.5):
        r.p.tick(float(t), 4.0)
    awards = [f["members"] for cls, f in r.sent if cls is Award]
    assert awards == [(1, 2, 4)] * (1 + PRM.award_repeats)
    assert not any(cls is Notice for cls, _ in r.sent[1:])  # full: no recruiting


def test_alone_a_notice_only_claims_the_target_no_window_no_bids_no_award():
    alone = msgspec.structs.replace(PRM, alliance_size=1)
    r = Robot(1, alone)
    r.p.open(HERE, 4.0, 0.0)
    assert r.p.close_due(0.0)  # no bid window to wait out
    assert r.p.alliance.members == (1,) and [cls for cls, _ in r.sent] == [Notice]
    for t in np.arange(0.0, 30.0, 0.5):
        r.p.tick(float(t), 4.0)
    assert [cls for cls, _ in r.sent] == [Notice]  # no AWARD, no repeats, no recruiting
    other = Robot(2, alone)
    assert other.p.on_notice(notice(1, 0, (13.0, 14.0, 10.0)), HERE, 0.0) is None
    assert other.sent == [] and (1, 0) in other.p.targets  # it knows the claim, bids nothing


def test_a_short_alliance_recruits_after_award_wait():
    r = Robot(1)
    r.p.open(HERE, 4.0, 0.0)
    r.p.on_bid(Bid(2, 0, TargetRef(1, 0), 5.0), 1.0)
    r.p.close_due(2.0)
    assert r.p.alliance.members == (1, 2)
    r.p.tick(7.5, 6.0)
    assert r.p.auction is None
    r.p.tick(8.0, 6.0)  # award_wait_s after the award
    cls, fields = r.sent[-1]
    assert cls is Notice and fields["intensity"] == 6.0 and r.p.auction is not None


def test_a_free_robot_bids_then_joins_and_is_dropped_by_its_leaders_later_award():
    r = Robot(5)
    assert r.p.on_notice(notice(1, 0, (13.0, 14.0, 10.0)), HERE, 0.0) is None
    ((cls, fields),) = r.sent
    assert cls is Bid and fields["cost"] == pytest.approx(5.0)
    assert (1, 0) in r.p.pending_bids
    award = Award(1, 1, TargetRef(1, 0), (13.0, 14.0, 10.0), (1, 5, 6))
    assert r.p.on_award(award, 2.0) is Change.JOINED
    assert r.p.alliance.leader == 1 and not r.p.pending_bids
    assert r.p.on_award(award, 4.0) is None  # a repeat changes nothing
    other = Award(6, 1, TargetRef(1, 0), (13.0, 14.0, 10.0), (1, 6))
    assert r.p.on_award(other, 5.0) is None  # only the leader decides membership
    later = Award(1, 2, TargetRef(1, 0), (13.0, 14.0, 10.0), (1, 6, 7))
    assert r.p.on_award(later, 6.0) is Change.DROPPED
    assert r.kinds() == [EventKind.JOIN, EventKind.DROPPED]
    r.p.leave(6.0)
    assert r.p.free and r.kinds()[-1] is EventKind.DISSOLVE


def test_a_busy_robot_does_not_bid_and_a_weaker_notice_of_its_target_withdraws():
    r = Robot(2)
    r.p.open(HERE, 4.0, 0.0)
    far = notice(3, 0, (60.0, 60.0, 60.0))
    assert r.p.on_notice(far, HERE, 0.5) is None  # another target: mine stays open
    assert [cls for cls, _ in r.sent] == [Notice]
    assert r.p.on_notice(notice(1, 0, (12.0, 10.0, 10.0), s=3.9), HERE, 0.5) is None  # I win
    assert r.p.on_notice(notice(1, 1, (12.0, 10.0, 10.0), s=5.0), HERE, 0.5) is Change.WITHDREW
    assert r.p.free and (2, 0) not in r.p.targets
    assert r.sent[-1][0] is Bid and r.sent[-1][1]["target"] == TargetRef(1, 1)
    assert r.events[-1][1] is EventKind.WITHDRAW


def test_a_locked_target_takes_no_more_notices_bids_or_awards():
    r = Robot(4)
    r.p.on_notice(notice(1, 0, (13.0, 14.0, 10.0)), HERE, 0.0)
    r.p.mark_locked((1, 0), np.array([13.0, 14.0, 10.0]))
    assert r.p.targets[(1, 0)].flag is TargetFlag.SEARCHED
    assert not r.p.pending_bids and not r.p.open_notices
    n = len(r.sent)
    assert r.p.on_notice(notice(1, 0, (13.0, 14.0, 10.0)), HERE, 1.0) is None
    award = Award(1, 1, TargetRef(1, 0), (13.0, 14.0, 10.0), (1, 4))
    assert r.p.on_award(award, 1.0) is None
    assert len(r.sent) == n and r.p.free


def test_new_refs_count_within_the_wire_field():
    r = Robot(9)
    refs = [r.p.new_ref() for _ in range(18)]
    assert refs[:2] == [(9, 0), (9, 1)] and refs[15:] == [(9, 15), (9, 0), (9, 1)]
