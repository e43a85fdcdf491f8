"""The alliance protocol (III-B): notices, the auction, awards, recruiting and joining.

A robot that notices a target opens an auction (NOTICE); free robots bid their distance
(BID); when the bid window closes the auctioneer allocates (``auction.allocate``) and
becomes the alliance's leader (AWARD). Two robots noticing one target at once settle it
by ``auction.notice_wins``: the loser withdraws its auction and bids in the winner's.

Agreement when frames are lost: the alliance's leader (its auctioneer) is the only one
who decides membership, and its latest AWARD is the membership. The leader repeats
AWARD ``award_repeats`` times, one bid window apart; a robot joins on the first AWARD
naming it (only if it is free), adopts a later AWARD's member list, and leaves if a later
AWARD of its leader no longer names it. A leader whose alliance is short of
``alliance_size`` (bids lost, a member gone) re-opens the auction for the free places
every ``award_wait_s``. A bidder that hears no AWARD within ``award_wait_s`` forgets the
bid, and late BIDs after a deadline are ignored. LOCKED ends an alliance whoever sent it
(the brain decides that, from what its capture knows).

With ``alliance_size`` 1 there is nothing to auction: the NOTICE only claims the target
(the noticer captures alone at once), nobody bids and no AWARD goes.

``AllianceProtocol`` keeps this robot's table of targets (Eq. 3) and its part in at most
one auction and one alliance. A robot is free (its stage is cruising) exactly when it has
neither. The brain composes it: it passes the NOTICE, BID and AWARD frames and the clock
in, and changes its stage on the ``Change`` a frame makes; the protocol sends its frames
and reports its events through the two callables it is given.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from firmware_py.search import auction
from firmware_py.search.auction import Ref
from firmware_py.search.types import EventKind, SearchParams, TargetFlag, Vec
from protocol import acoustic as ac

Send = Callable[..., None]  # (message class, **fields): the brain's modem
Report = Callable[..., None]  # (t, EventKind, **data): the brain's events


@dataclass
class TargetInfo:
    flag: TargetFlag
    estimate: Vec
    best_fitness: float = -np.inf
    leader: int = 0
    members: tuple[int, ...] = ()
    heard: float | None = None  # when a frame last spoke of its alliance (None: no frame)


@dataclass
class OpenAuction:
    ref: Ref
    deadline: float
    position: Vec
    intensity: float


@dataclass
class Alliance:
    ref: Ref
    leader: int
    members: tuple[int, ...]
    repeats_left: int = 0
    next_repeat: float = np.inf
    next_recruit: float = np.inf
    started: float = 0.0


class Change(enum.Enum):
    """What a frame changed in this robot's part, for the brain's stage."""

    JOINED = "joined"  # an AWARD named it: it heads for the target (FOUND)
    DROPPED = "dropped"  # its leader's later AWARD no longer names it: the alliance is over
    WITHDREW = "withdrew"  # a stronger NOTICE of its target: its own auction is given up


def wire_ref(ref: Ref) -> ac.TargetRef:
    return ac.TargetRef(owner=ref[0], number=ref[1])


def ref_of(target: ac.TargetRef) -> Ref:
    return (target.owner, target.number)


class AllianceProtocol:
    def __init__(
        self,
        robot_id: int,
        params: SearchParams,
        value: float,
        same_target_m: float,
        send: Send,
        report: Report,
    ) -> None:
        self.id = robot_id
        self.prm = params
        self.value = value  # V: a bid of cost C profits V - C
        self.same_target_m = same_target_m  # two notices this close are of one target
        self._send, self._event = send, report
        self.targets: dict[Ref, TargetInfo] = {}
        self.auction: OpenAuction | None = None
        self.alliance: Alliance | None = None
        self.open_notices: dict[Ref, tuple[int, float]] = {}  # ref -> (leader, deadline)
        self.bids: dict[Ref, dict[int, float]] = {}
        self.pending_bids: dict[Ref, float] = {}  # ref -> give up waiting at
        self._own_targets = 0

    @property
    def free(self) -> bool:
        """Neither an auction of its own nor an alliance: the robot cruises, and may bid."""
        return self.alliance is None and self.auction is None

    @property
    def current(self) -> Ref | None:
        """The target this robot works on: its alliance's, else its open auction's."""
        return self.alliance.ref if self.alliance else self.auction.ref if self.auction else None

    def new_ref(self) -> Ref:
        ref = (self.id, ac.TARGET_NUMBER.wrap(self._own_targets))
        self._own_targets += 1
        return ref

    # ------------------------------------------------------------------ the auctioneer
    @property
    def recruits(self) -> bool:
        """Do alliances take members besides their auctioneer? With ``alliance_size`` 1 a
        NOTICE only claims the target: no bid window to wait out, no bids, no AWARD."""
        return self.prm.alliance_size > 1

    def open(self, p: Vec, s: float, t: float) -> None:
        """This free robot noticed a target (reading ``s`` at ``p``): open an auction."""
        ref = self.new_ref()
        window = self.prm.bid_window_s if self.recruits else 0.0
        self.auction = OpenAuction(ref, t + window, p.copy(), s)
        self.targets[ref] = TargetInfo(TargetFlag.NOTICED, p.copy(), s, leader=self.id)
        self._send(
            ac.Notice, target=wire_ref(ref), position=ac.POSITION.clamp(p),
            intensity=ac.INTENSITY.clamp(s),
        )  # fmt: skip
        self._event(t, EventKind.NOTICE, ref=ref, position=p.tolist(), intensity=s)

    def close_due(self, t: float) -> bool:
        """If the bid window is over: allocate and award. True when an auction closed."""
        op = self.auction
        if op is None or t < op.deadline:
            return False
        self.auction = None
        present = self.alliance.members if self.alliance else (self.id,)
        leaders = {
            ref: (leader,)
            for ref, (leader, deadline) in self.open_notices.items()
            if deadline >= t - self.prm.bid_window_s and leader != self.id
        }
        demand = {ref: self.prm.alliance_size - 1 for ref in leaders}
        demand[op.ref] = self.prm.alliance_size - len(present)
        won = auction.allocate({**leaders, op.ref: present}, demand, self.bids, self.value)
        members = won[op.ref]
        if self.alliance is None:
            self.alliance = Alliance(op.ref, self.id, members, started=t)
        self.alliance.members = members
        self.alliance.repeats_left = self.prm.award_repeats if self.recruits else 0
        self.alliance.next_repeat = t + self.prm.bid_window_s
        short = len(members) < self.prm.alliance_size
        self.alliance.next_recruit = t + self.prm.award_wait_s if short else np.inf
        info = self.targets[op.ref]
        info.members, info.leader = members, self.id
        if self.recruits:
            self._send_award()
        self._event(t, EventKind.AWARD, ref=op.ref, members=list(members))
        return True

    def tick(self, t: float, reading: float) -> None:
        """The leader's award repeats and recruiting, and the bidders' patience.

        ``reading`` is the latest S, sent in a recruiting NOTICE.
        """
        a = self.alliance
        if a is not None and a.leader == self.id:
            if a.repeats_left > 0 and t >= a.next_repeat:
                a.repeats_left -= 1
                a.next_repeat = t + self.prm.bid_window_s
                self._send_award()
            if t >= a.next_recruit and self.auction is None:
                a.next_recruit = np.inf
                info = self.targets[a.ref]
                self.auction = OpenAuction(a.ref, t + self.prm.bid_window_s, info.estimate, 0.0)
                self.bids.pop(a.ref, None)
                self._send(
                    ac.Notice, target=wire_ref(a.ref), position=ac.POSITION.clamp(info.estimate),
                    intensity=ac.INTENSITY.clamp(reading),
                )  # fmt: skip
        for ref, until in list(self.pending_bids.items()):
            if t >= until:
                del self.pending_bids[ref]
        self._forget_silent(t)

    def hear(self, ref: Ref, t: float) -> None:
        """A frame spoke of target ``ref``'s alliance (a NOTICE, AWARD or SHARE)."""
        info = self.targets.get(ref)
        if info is not None:
            info.heard = t

    def _forget_silent(self, t: float) -> None:
        """Forget another alliance's target that nothing has spoken of for
        ``share_max_age_s``: its alliance gave up (that is never sent) or is gone, and the
        target may be noticed afresh."""
        for ref, info in list(self.targets.items()):
            silent = info.heard is not None and t - info.heard > self.prm.share_max_age_s
            if info.flag is TargetFlag.NOTICED and ref != self.current and silent:
                del self.targets[ref]
                self.open_notices.pop(ref, None)

    def _send_award(self) -> None:
        a = self.alliance
        assert a is not None
        info = self.targets[a.ref]
        self._send(
            ac.Award, target=wire_ref(a.ref), position=ac.POSITION.clamp(info.estimate),
            members=a.members,
        )  # fmt: skip

    # ------------------------------------------------------------------ frames
    def on_notice(self, msg: ac.Notice, here: Vec, t: float) -> Change | None:
        """Another robot's NOTICE; ``here`` is this robot's position (its bid's cost)."""
        ref = ref_of(msg.target)
        pos = np.asarray(msg.position, dtype=np.float64)
        info = self.targets.get(ref)
        if info is not None and info.flag is TargetFlag.SEARCHED:
            return None
        change = None
        mine = self.auction
        if (
            mine is not None
            and mine.ref != ref
            and self.alliance is None
            and np.linalg.norm(mine.position - pos) <= self.same_target_m
        ):
            if auction.notice_wins((mine.intensity, self.id), (msg.intensity, msg.src)):
                return None  # same target, mine wins: they will withdraw and bid in mine
            self.targets.pop(mine.ref, None)  # theirs wins: withdraw, and bid
            self.auction = None
            self._event(t, EventKind.WITHDRAW, ref=mine.ref, to=ref)
            change = Change.WITHDREW
        if info is None:
            self.targets[ref] = TargetInfo(TargetFlag.NOTICED, pos, msg.intensity, msg.src)
        self.hear(ref, t)
        self.open_notices[ref] = (msg.src, t + self.prm.bid_window_s)
        if self.free and self.recruits:
            cost = float(np.linalg.norm(here - pos))
            if cost <= self.value:
                self._send(ac.Bid, target=msg.target, cost=ac.COST.clamp(cost))
                self.bids.setdefault(ref, {})[self.id] = cost
                self.pending_bids[ref] = t + self.prm.award_wait_s
        return change

    def on_bid(self, msg: ac.Bid, t: float) -> None:
        ref = ref_of(msg.target)
        for other, (leader, _) in list(self.open_notices.items()):
            if leader == msg.src and other != ref:  # it bids elsewhere: it withdrew its own
                del self.open_notices[other]
                if self.targets.get(other) and not self.targets[other].members:
                    del self.targets[other]
        _, deadline = self.open_notices.get(ref, (None, -np.inf))
        mine = self.auction is not None and self.auction.ref == ref
        if mine or t <= deadline:  # a bid after its deadline is late: ignored
            self.bids.setdefault(ref, {})[msg.src] = msg.cost

    def on_award(self, msg: ac.Award, t: float) -> Change | None:
        ref = ref_of(msg.target)
        info = self.targets.get(ref)
        if info is not None and info.flag is TargetFlag.SEARCHED:
            return None
        pos = np.asarray(msg.position, dtype=np.float64)
        if info is None:
            info = self.targets[ref] = TargetInfo(TargetFlag.NOTICED, pos)
        info.leader, info.members = msg.src, tuple(msg.members)
        self.hear(ref, t)
        self.open_notices.pop(ref, None)
        self.pending_bids.pop(ref, None)
        a = self.alliance
        if a is not None and a.ref == ref:
            if msg.src != a.leader:
                return None
            if self.id in msg.members:
                a.members = tuple(msg.members)
                return None
            self._event(t, EventKind.DROPPED, ref=ref)
            return Change.DROPPED
        if self.id in msg.members and self.free:
            self.alliance = Alliance(ref, msg.src, tuple(msg.members), started=t)
            self.pending_bids.clear()
            self._event(t, EventKind.JOIN, ref=ref, leader=msg.src, members=list(msg.members))
            return Change.JOINED
        return None

    # ------------------------------------------------------------------ the end
    def mark_locked(self, ref: Ref, p: Vec) -> None:
        """Target ``ref`` is locked at ``p`` (by this robot or another): no more bids on it."""
        self.targets[ref] = TargetInfo(TargetFlag.SEARCHED, np.array(p, dtype=np.float64))
        self.open_notices.pop(ref, None)
        self.pending_bids.pop(ref, None)

    def leave(self, t: float) -> None:
        """This robot's alliance or auction is over (locked, given up, or dropped)."""
        if self.alliance is not None:
            self._event(t, EventKind.DISSOLVE, ref=self.alliance.ref)
        self.alliance = None
        self.auction = None
