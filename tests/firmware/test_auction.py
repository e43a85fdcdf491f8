"""Capture alliances by auction (III-B): the transportation solution and the protocol
under lost, late, duplicated and simultaneous frames."""

from __future__ import annotations

import itertools
import math

import pytest
from brains import Net

from firmware_py.search import EventKind, RobotFlag, TargetFlag
from firmware_py.search.auction import allocate, notice_wins
from protocol.acoustic import Award, Bid, Notice

PAPER_ROBOTS = {
    1: (10.0, 80.0, 10.0),
    2: (15.0, 70.0, 80.0),
    3: (80.0, 10.0, 80.0),
    4: (90.0, 10.0, 10.0),
    5: (30.0, 30.0, 30.0),
    6: (77.0, 28.0, 10.0),
}
T1, T2 = (42.0, 53.0, 10.0), (73.0, 37.0, 50.0)


def test_a_free_robot_bids_its_distance_in_every_open_auction():
    # A1 and A3 notice T1 and T2 at once, where they are; A6 bids in both, about 1.8 m
    # less for T2 (the paper's A6, between the two targets).
    net = Net({1: T1, 3: T2, 6: PAPER_ROBOTS[6]})
    net.step({1: 4.0, 3: 4.0})
    net.run(1.0)
    bids = {(m.target.owner, m.target.number): m.cost for _, src, m in net.of_type(Bid)}
    assert {src for _, src, _ in net.of_type(Bid)} == {6}  # the auctioneers do not bid
    assert bids == {
        (1, 0): pytest.approx(math.dist(PAPER_ROBOTS[6], T1), abs=0.05),
        (3, 0): pytest.approx(math.dist(PAPER_ROBOTS[6], T2), abs=0.05),
    }
    assert 1.5 < bids[(1, 0)] - bids[(3, 0)] < 2.0


def test_a6_goes_where_the_whole_swarm_pays_least():
    # A1 noticed T1 and A3 noticed T2 at once; the others bid their distances to both.
    # A6 is 1.8 m nearer T2, but sending it to T1 leaves A2 and A4 for T2, and that
    # costs the swarm less in all: a transportation problem, not nearest-first.
    bids = {
        ref: {r: math.dist(PAPER_ROBOTS[r], t) for r in (2, 4, 5, 6)}
        for ref, t in (((1, 0), T1), ((3, 0), T2))
    }
    won = allocate({(1, 0): (1,), (3, 0): (3,)}, {(1, 0): 2, (3, 0): 2}, bids, value=200.0)
    assert won == {(1, 0): (1, 5, 6), (3, 0): (2, 3, 4)}
    best = min(
        sum(bids[(1, 0)][r] for r in a) + sum(bids[(3, 0)][r] for r in b)
        for a in itertools.combinations((2, 4, 5, 6), 2)
        for b in [tuple(r for r in (2, 4, 5, 6) if r not in a)]
    )
    got = sum(bids[(1, 0)][r] for r in (5, 6)) + sum(bids[(3, 0)][r] for r in (2, 4))
    assert got == pytest.approx(best)


def test_allocation_never_uses_a_robot_twice_and_skips_unprofitable_bids():
    bids = {(1, 0): {2: 10.0, 3: 500.0}, (4, 0): {2: 5.0, 3: 20.0}}
    won = allocate({(1, 0): (1,), (4, 0): (4,)}, {(1, 0): 2, (4, 0): 2}, bids, value=100.0)
    members = [r for m in won.values() for r in m]
    assert len(members) == len(set(members))
    assert 3 not in won[(1, 0)]  # its bid there costs more than the target is worth


def test_notice_conflict_rule():
    assert notice_wins((5.0, 2), (4.0, 1))  # higher intensity wins
    assert notice_wins((5.0, 1), (5.0, 2))  # tie: lower id
    assert not notice_wins((5.0, 2), (5.0, 1))


NEAR = {1: (40.0, 50.0, 10.0), 2: (45.0, 45.0, 12.0), 3: (60.0, 60.0, 30.0), 4: (90.0, 90.0, 90.0)}


def awards(net):
    return [(t, src, m) for t, src, m in net.of_type(Award)]


def test_single_notice_forms_an_alliance_of_three():
    net = Net(NEAR)
    net.step({1: 4.0})
    net.run(5.0)
    (_, leader, award), *repeats = awards(net)
    assert leader == 1
    assert award.members == (1, 2, 3)  # the two cheapest bidders; 4 is farthest
    assert all(m.members == award.members for _, _, m in repeats)
    assert net.brains[2].alliance.ref == net.brains[3].alliance.ref == (1, 0)
    assert net.brains[4].alliance is None
    assert net.brains[4].flag is RobotFlag.CRUISING


def test_robots_beyond_the_bid_reach_do_not_bid_and_cruise_out_of_the_claimed_sphere():
    net = Net(PAPER_ROBOTS, bid_reach_m=60.0)  # V = 60 m: a robot farther would lose
    net.step({1: 4.0})
    net.run(5.0)
    assert {src for _, src, _ in net.of_type(Bid)} == {5}  # 57 m away; the next is 71 m
    (_, _, award), *_ = awards(net)
    assert award.members == (1, 5)
    radius = net.brains[4].notice_radius
    assert radius == pytest.approx(29.4, abs=0.1)
    x, y, z = PAPER_ROBOTS[1]
    for i in set(PAPER_ROBOTS) - set(award.members):  # cruising on, out of the claimed sphere
        knows = net.brains[i].knowledge
        assert knows.claimed((x + 0.8 * radius, y, z)) and not knows.claimed(
            (x + 1.2 * radius, y, z)
        )


def test_a_claim_nothing_speaks_of_is_forgotten_and_a_lock_ends_it():
    net = Net({1: T1, 4: PAPER_ROBOTS[4]}, alliance_size=1)
    net.step({1: 4.0})
    net.run(1.0)
    four = net.brains[4]
    assert four.knowledge.claimed(T1) and (1, 0) in four.targets
    net.run(80.0, drop=lambda src, dst, msg: True)  # robot 1's SHAREs are lost: silence
    assert four.knowledge.claimed(T1)
    net.run(15.0, drop=lambda src, dst, msg: True)  # past share_max_age_s (90 s)
    assert not four.knowledge.claimed(T1) and (1, 0) not in four.targets  # noticeable afresh
    net = Net({1: T1, 4: PAPER_ROBOTS[4]}, alliance_size=1)
    net.step({1: 4.0})
    net.run(1.0)
    net.step({1: 60.0})  # robot 1 locks it
    net.run(1.0)
    four = net.brains[4]
    assert four.targets[(1, 0)].flag is TargetFlag.SEARCHED and not four.knowledge.claimed(T1)


def test_the_papers_walk_keeps_no_claimed_sphere():
    net = Net({1: T1, 4: PAPER_ROBOTS[4]}, method="iabc-paper")
    net.step({1: 4.0})
    net.run(1.0)
    assert T1 not in net.brains[4].memory  # its L holds only its own positions (III-A)
    assert not net.brains[4].knowledge.claimed(T1)


def test_two_robots_noticing_one_target_at_once_make_one_alliance():
    net = Net(NEAR)
    net.step({1: 4.0, 2: 6.0})  # both notice in the same step; 2 reads more
    net.run(6.0)
    leaders = {src for _, src, _ in awards(net)}
    assert leaders == {2}
    assert net.brains[1].alliance.ref == (2, 0)
    assert any(e.kind is EventKind.WITHDRAW for e in net.brains[1].events)
    assert set(awards(net)[0][2].members) == {1, 2, 3}


def test_lost_bid_is_recovered_by_the_leaders_recruiting():
    net = Net(NEAR, award_wait_s=6.0)

    def lose_first_bid_of_3(src, dst, msg):
        if isinstance(msg, Bid) and src == 3 and not lose_first_bid_of_3.done:
            lose_first_bid_of_3.done = dst == 1
            return dst == 1
        return False

    lose_first_bid_of_3.done = False
    net.step({1: 4.0})
    net.run(4.0, drop=lose_first_bid_of_3)
    first = awards(net)[0][2]
    assert first.members == (1, 2, 4)  # 3's bid never reached the leader: 4 takes its place
    net.run(20.0)
    # the alliance is full, so nobody recruits, and 3 (which heard the award) cruises on
    assert net.brains[3].alliance is None
    assert net.brains[3].flag is RobotFlag.CRUISING
    assert all(m.members == (1, 2, 4) for *_, m in awards(net))


def test_short_alliance_recruits_when_bids_were_lost():
    net = Net({1: NEAR[1], 2: NEAR[2], 3: NEAR[3]}, award_wait_s=6.0)
    lost = {"n": 0}

    def lose_bids_of_3(src, dst, msg):
        if isinstance(msg, Bid) and src == 3 and lost["n"] == 0:
            lost["n"] += 1
            return True
        return False

    net.step({1: 4.0})
    net.run(4.0, drop=lose_bids_of_3)
    assert awards(net)[0][2].members == (1, 2)
    net.run(12.0)
    assert awards(net)[-1][2].members == (1, 2, 3)
    assert net.brains[3].alliance.ref == (1, 0)
    notices = [m for _, src, m in net.of_type(Notice) if src == 1]
    assert len(notices) == 2  # the original and the recruiting notice


def test_lost_award_is_repeated_until_the_member_joins():
    net = Net(NEAR)
    seen = {"n": 0}

    def lose_first_award_to_3(src, dst, msg):
        if isinstance(msg, Award) and dst == 3 and seen["n"] == 0:
            seen["n"] = 1
            return True
        return False

    net.step({1: 4.0})
    net.run(4.0, drop=lose_first_award_to_3)
    assert net.brains[3].alliance is None
    net.run(4.0, drop=lose_first_award_to_3)
    assert net.brains[3].alliance is not None and net.brains[3].alliance.members == (1, 2, 3)


def test_duplicated_frames_change_nothing():
    once, twice = Net(NEAR), Net(NEAR)
    once.step({1: 4.0})
    twice.step({1: 4.0})
    once.run(8.0)
    twice.run(8.0, duplicate=True)
    assert [m.members for *_, m in awards(once)] == [m.members for *_, m in awards(twice)]
    assert sum(b.counters.duplicates for b in twice.brains.values()) > 0
    assert sum(b.counters.duplicates for b in once.brains.values()) == 0


def test_late_bid_is_ignored():
    net = Net(NEAR)
    held: list[tuple[int, object]] = []

    def hold_bids_of_2(src, dst, msg):
        if isinstance(msg, Bid) and src == 2 and dst == 1:
            held.append(msg)
            return True
        return False

    net.step({1: 4.0})
    net.run(4.0, drop=hold_bids_of_2)
    assert awards(net)[0][2].members == (1, 3, 4)
    assert held
    leader = net.brains[1]
    before = dict(leader.alliances.bids.get((1, 0), {}))
    # the held bid arrives now, after the deadline
    from brains import KEYS

    leader._receive(KEYS.encode(held[0], net.t), net.t)
    assert leader.alliances.bids.get((1, 0), {}) == before


THREE = {1: NEAR[1], 2: NEAR[2], 3: NEAR[3]}


def _auction_frames() -> list[tuple[float, int, type]]:
    """The auction's frames of a lossless run of THREE, in the order sent."""
    net = Net(THREE, award_wait_s=6.0)
    net.step({1: 4.0})
    net.run(12.0)
    return [(t, src, type(m)) for t, src, m in net.sent if isinstance(m, (Notice, Bid, Award))]


@pytest.mark.parametrize("to_all", [True, False], ids=["lost-to-all", "lost-to-one"])
@pytest.mark.parametrize("k", range(len(_auction_frames())))
def test_the_alliance_forms_whichever_single_frame_is_lost(k, to_all):
    lost = _auction_frames()[k]
    net = Net(THREE, award_wait_s=6.0)

    def drop(src, dst, msg):
        return (net.t, src, type(msg)) == lost and (to_all or dst == min(set(THREE) - {src}))

    net.step({1: 4.0}, drop=drop)
    net.run(40.0, drop=drop)
    assert net.brains[1].alliance.members == (1, 2, 3), lost
    assert all(net.brains[i].alliance.ref == (1, 0) for i in (2, 3)), lost
