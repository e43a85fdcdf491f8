"""The search brain: one per robot, stepped by a host (the agent's stage loop or the study).

Stages (Eq. 2): CRUISING (A_x) walks by the cruise strategy; FOUND (A_y) is an
auctioneer waiting for bids or a member on its way to an alliance's target; SEARCHING
(A_z) runs the bee colony until the measured intensity reaches ``lock``.

Alliance agreement when frames are lost: the alliance's leader (its auctioneer) is the
only one who decides membership, and its latest AWARD is the membership. The leader
repeats AWARD ``award_repeats`` times, one bid window apart; a robot joins on the first
AWARD naming it (only if it is free), adopts a later AWARD's member list, and leaves if
a later AWARD of its leader no longer names it. A leader whose alliance is short of
``alliance_size`` (bids lost, a member gone) re-opens the auction for the free places
every ``award_wait_s``. SHARE frames from robots the leader did not name are ignored.
A bidder that hears no AWARD within ``award_wait_s`` forgets the bid. Frames are
idempotent: a duplicate (same source and sequence within DEDUP_S) is dropped, late BIDs
after a deadline are ignored, and LOCKED ends an alliance whoever sent it.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from firmware_py.search import auction
from firmware_py.search.auction import Ref
from firmware_py.search.capture import Capture
from firmware_py.search.evaluation import SignalHistory, fitness
from firmware_py.search.knowledge import Knowledge
from firmware_py.search.memory import VisitedCells
from firmware_py.search.types import (
    STAGE_OF_FLAG,
    BrainConfig,
    BrainInput,
    BrainOutput,
    Event,
    EventKind,
    RobotFlag,
    TargetFlag,
    Vec,
)
from protocol import acoustic as ac

DEDUP_S = 60.0
# The acoustic fields' ranges (protocol/README.md): values are clamped before encoding.
_POS_LO = np.array([-50.0, -50.0, -10.0])
_POS_HI = np.array([1000.0, 1000.0, 500.0])


@dataclass
class TargetInfo:
    flag: TargetFlag
    estimate: Vec
    best_fitness: float = -np.inf
    leader: int = 0
    members: tuple[int, ...] = ()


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


@dataclass
class _Goal:
    point: Vec
    deadline: float


@dataclass
class Counters:
    frames_in: int = 0
    frames_out: int = 0
    duplicates: int = 0
    rejects: Counter[str] = field(default_factory=Counter)


class Brain:
    def __init__(
        self,
        config: BrainConfig,
        cruise_factory: Callable[[Brain], Any],
        capture_factory: Callable[[Brain], Capture],
    ) -> None:
        self.cfg = config
        self.id = config.robot_id
        self.prm = config.params
        self.signal = config.signal
        self.rng = np.random.default_rng([config.seed, config.robot_id])
        self.knowledge = Knowledge(config.world_size_m, config.robot_radius_m)
        self.memory = VisitedCells(config.world_size_m, self.prm.memory_cell_m)
        self.history = SignalHistory()
        self.value = float(np.linalg.norm(config.world_size_m))  # V: every bid profits
        self.notice_radius = self.signal.radius(self.signal.notice)
        self.lock_radius = self.signal.radius(self.signal.lock)
        self._sensed_radius = self.prm.sensed_fraction * self.notice_radius
        self._last_cell: tuple[int, int, int] | None = None
        self.cruise = cruise_factory(self)
        self._capture_factory = capture_factory

        self.flag = RobotFlag.CRUISING
        self.targets: dict[Ref, TargetInfo] = {}
        self.auction: OpenAuction | None = None
        self.open_notices: dict[Ref, tuple[int, float]] = {}  # ref -> (leader, deadline)
        self.bids: dict[Ref, dict[int, float]] = {}
        self.pending_bids: dict[Ref, float] = {}  # ref -> give up waiting at
        self.alliance: Alliance | None = None
        self.capture: Capture | None = None
        self.goal: _Goal | None = None
        self.status_flags = ac.StatusFlag(0)  # the host's health bits, sent in STATUS

        self.events: list[Event] = []
        self.counters = Counters()
        self._seq = 0
        self._own_targets = 0
        self._seen: dict[tuple[int, int], float] = {}
        self._out: list[bytes] = []
        self._next_status = float(self.rng.uniform(0, self.prm.status_period_s))
        self._latest: float | None = None
        self._position = np.zeros(3)
        self._now = 0.0

    # ------------------------------------------------------------------ the step
    def step(self, inp: BrainInput) -> BrainOutput:
        t, p = inp.t, np.asarray(inp.position, dtype=np.float64)
        self._position, self._now = p, t
        self._out = []
        for raw in inp.frames:
            self._receive(raw, t)
        if inp.sonar is not None:
            self.knowledge.add_sonar(p, inp.yaw_rad, inp.sonar, inp.sonar_max_m)
        self._remember(p)
        if inp.intensity is not None:
            # Everything downstream sees the reading less what the locked targets explain:
            # a locked target is never chased again, nor does its glow mislead a search.
            s = self._residual(p, inp.intensity)
            self._latest = s
            self.history.add(p, s)
            self._on_intensity(p, s, t)
        self._advance(p, t)
        if t >= self._next_status:
            self._next_status = t + self.prm.status_period_s
            self._send(ac.Status, position=self._pos(p), stage=self.stage, flags=self.status_flags)
        assert self.goal is not None
        return BrainOutput(self.goal.point, self.cfg.speed_m_s, tuple(self._out), self.stage)

    @property
    def stage(self) -> ac.Stage:
        return STAGE_OF_FLAG[self.flag]

    # ------------------------------------------------------------------ sensing
    def _residual(self, p: Vec, s: float) -> float:
        """The part of S that the locked targets do not explain (their share overstated)."""
        explained = sum(
            self.signal.at(max(float(np.linalg.norm(p - info.estimate)) - self.lock_radius, 0.0))
            for info in self.targets.values()
            if info.flag is TargetFlag.SEARCHED
        )
        return s - explained

    def _known_nearby(self, p: Vec) -> bool:
        """Is an alliance already on a target this robot could be sensing?"""
        return any(
            info.flag is TargetFlag.NOTICED
            and np.linalg.norm(p - info.estimate) <= self.notice_radius
            for info in self.targets.values()
        )

    def _on_intensity(self, p: Vec, s: float, t: float) -> None:
        """React to a reading ``s`` (already less what locked targets explain)."""
        if s >= self.signal.lock:
            ref = self.alliance.ref if self.alliance else self._new_ref()
            self._lock(ref, p, s, t)
            return
        if self.flag is RobotFlag.CRUISING:
            if s > self.signal.notice and self.auction is None and not self._known_nearby(p):
                self._open_auction(p, s, t)
            return
        if self.capture is None or self.alliance is None:
            return  # an auctioneer starts searching when its bid window closes
        self.capture.observe(p, s)
        fit = fitness(p, t, s, self.knowledge, self.prm)
        if self.capture.own is None:
            if self.flag is RobotFlag.FOUND and (s > self.signal.notice or self._arrived(p, t)):
                self._begin_search(p, fit, t)
            return
        if self.flag is RobotFlag.SEARCHING and self._arrived(p, t):
            self._iterate(p, fit, t)

    # ------------------------------------------------------------------ stages
    def _new_ref(self) -> Ref:
        ref = (self.id, self._own_targets % 16)
        self._own_targets += 1
        return ref

    def _open_auction(self, p: Vec, s: float, t: float) -> None:
        ref = self._new_ref()
        self.auction = OpenAuction(ref, t + self.prm.bid_window_s, p.copy(), s)
        self.targets[ref] = TargetInfo(TargetFlag.NOTICED, p.copy(), s, leader=self.id)
        self.flag = RobotFlag.FOUND
        self.capture = self._capture_factory(self)
        self._set_goal(p, t)
        self._send(ac.Notice, target=_tref(ref), position=self._pos(p), intensity=_i(s))
        self._event(t, EventKind.NOTICE, ref=ref, position=p.tolist(), intensity=s)

    def _close_auction(self, p: Vec, t: float) -> None:
        """The bid window is over: allocate, award, and (if new) start searching."""
        op = self.auction
        assert op is not None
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
        self.alliance.repeats_left = self.prm.award_repeats
        self.alliance.next_repeat = t + self.prm.bid_window_s
        short = len(members) < self.prm.alliance_size
        self.alliance.next_recruit = t + self.prm.award_wait_s if short else np.inf
        info = self.targets[op.ref]
        info.members, info.leader = members, self.id
        self._send_award()
        self._event(t, EventKind.AWARD, ref=op.ref, members=list(members))
        if self.capture is not None and self.capture.own is None:
            s = self._latest if self._latest is not None else 0.0
            self._begin_search(p, fitness(p, t, s, self.knowledge, self.prm), t)

    def _send_award(self) -> None:
        a = self.alliance
        assert a is not None
        info = self.targets[a.ref]
        self._send(
            ac.Award, target=_tref(a.ref), position=self._pos(info.estimate), members=a.members
        )

    def _join(self, ref: Ref, leader: int, members: tuple[int, ...], t: float) -> None:
        # Members head for the notice position, not the alliance's best source: coming in
        # from their own directions they spread the bees, and the readings they take on
        # the way fix the target better than a cluster around one point would.
        self.alliance = Alliance(ref, leader, members, started=t)
        self.capture = self._capture_factory(self)
        self.flag = RobotFlag.FOUND
        self.pending_bids.clear()
        self._set_goal(self.targets[ref].estimate, t)
        self._event(t, EventKind.JOIN, ref=ref, leader=leader, members=list(members))

    def _begin_search(self, p: Vec, fit: float, t: float) -> None:
        assert self.capture is not None
        self.capture.start(p, fit, t)
        self.flag = RobotFlag.SEARCHING
        self._share(t)
        self._next_candidate(p, t)

    def _iterate(self, p: Vec, fit: float, t: float) -> None:
        cap, a = self.capture, self.alliance
        assert cap is not None and a is not None
        cap.measured(p, fit, t)
        self._share(t)
        _, best = cap.best(t)
        self._event(
            t, EventKind.ITERATION, ref=a.ref, iteration=cap.iteration, fitness=fit,
            best=best.fitness, role=cap.role,
        )  # fmt: skip
        if cap.iteration >= self.prm.max_iterations:
            self._event(t, EventKind.GIVE_UP, ref=a.ref, iteration=cap.iteration)
            self.targets.pop(a.ref, None)  # may be noticed afresh later
            self._dissolve(t)
            return
        self._next_candidate(p, t)

    def _next_candidate(self, p: Vec, t: float) -> None:
        cap = self.capture
        assert cap is not None
        cap.adapt_step(self.signal.radius(max(self._latest or 0.0, self.signal.notice)))
        self._set_goal(cap.next_candidate(p, t), t)

    def _share(self, t: float) -> None:
        cap, a = self.capture, self.alliance
        assert cap is not None and cap.own is not None
        if a is None:
            return  # an auctioneer still in its bid window shares once it has members
        self._send(
            ac.Share, target=_tref(a.ref), iteration=cap.iteration % 256,
            position=self._pos(cap.own.position), fitness=_fit(cap.own.fitness),
            trials=min(cap.own.trials, 15),
        )  # fmt: skip

    def _lock(self, ref: Ref, p: Vec, s: float, t: float) -> None:
        self._send(ac.Locked, target=_tref(ref), position=self._pos(p), intensity=_i(s))
        iterations = self.capture.iteration if self.capture else 0
        evaluations = self.capture.evaluations if self.capture else 0
        self._mark_locked(ref, p)
        self._event(
            t, EventKind.LOCK, ref=ref, position=p.tolist(), intensity=s,
            iterations=iterations, evaluations=evaluations,
        )  # fmt: skip
        self._dissolve(t)

    def _mark_locked(self, ref: Ref, p: Vec) -> None:
        self.targets[ref] = TargetInfo(TargetFlag.SEARCHED, np.array(p, dtype=np.float64))
        self.open_notices.pop(ref, None)
        self.pending_bids.pop(ref, None)

    def _dissolve(self, t: float) -> None:
        if self.alliance is not None:
            self._event(t, EventKind.DISSOLVE, ref=self.alliance.ref)
        self.alliance = None
        self.capture = None
        self.auction = None
        self.flag = RobotFlag.CRUISING
        self.cruise.reset()
        self.goal = None

    # ------------------------------------------------------------------ timers and motion
    def _set_goal(self, q: Vec, t: float) -> None:
        q = self.knowledge.clamp(np.asarray(q, dtype=np.float64))
        travel = float(np.linalg.norm(q - self._position)) / self.cfg.speed_m_s
        self.goal = _Goal(q, t + 1.5 * travel + 10.0)

    def _arrived(self, p: Vec, t: float) -> bool:
        g = self.goal
        return g is None or t >= g.deadline or np.linalg.norm(g.point - p) <= self.prm.arrive_m

    def _advance(self, p: Vec, t: float) -> None:
        if self.auction is not None and t >= self.auction.deadline:
            self._close_auction(p, t)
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
                    ac.Notice, target=_tref(a.ref), position=self._pos(info.estimate),
                    intensity=_i(self._latest or 0.0),
                )  # fmt: skip
        for ref, until in list(self.pending_bids.items()):
            if t >= until:
                del self.pending_bids[ref]
        if self.flag is RobotFlag.CRUISING and self._arrived(p, t):
            self._set_goal(self.cruise.next_goal(p, t, self.history), t)
        if self.goal is None:
            self._set_goal(p, t)

    # ------------------------------------------------------------------ the modem
    def _send(self, cls: type[ac.Message], **fields: object) -> None:
        msg = cls(src=self.id, seq=self._seq, **fields)
        self._seq = (self._seq + 1) % 256
        self._out.append(ac.encode(msg, self.cfg.key))
        self.counters.frames_out += 1

    def _pos(self, p: Vec) -> tuple[float, float, float]:
        x, y, z = np.clip(p, _POS_LO, _POS_HI)
        return (float(x), float(y), float(z))

    def _receive(self, raw: bytes, t: float) -> None:
        self.counters.frames_in += 1
        try:
            msg = ac.decode(raw, self.cfg.key)
        except ac.FrameError as exc:
            self.counters.rejects[str(exc.reason)] += 1
            return
        if msg.src == self.id:
            return
        key = (msg.src, msg.seq)
        if t - self._seen.get(key, -np.inf) < DEDUP_S:
            self.counters.duplicates += 1
            return
        self._seen[key] = t
        if len(self._seen) > 4096:
            self._seen = {k: v for k, v in self._seen.items() if t - v < DEDUP_S}
        handler = _HANDLERS[type(msg)]
        handler(self, msg, t)

    def _on_status(self, msg: ac.Status, t: float) -> None:
        p = np.asarray(msg.position, dtype=np.float64)
        self.knowledge.add_peer(msg.src, t, p)
        self.memory.add_sensed(p, self._sensed_radius)

    def _remember(self, p: Vec) -> None:
        cell = self.memory.cell(p)
        if cell != self._last_cell:  # the sensed sphere only changes with the cell
            self._last_cell = cell
            self.memory.add_sensed(p, self._sensed_radius)

    def _on_notice(self, msg: ac.Notice, t: float) -> None:
        ref = _ref(msg.target)
        pos = np.asarray(msg.position, dtype=np.float64)
        info = self.targets.get(ref)
        if info is not None and info.flag is TargetFlag.SEARCHED:
            return
        if self._residual(pos, msg.intensity) <= self.signal.notice and msg.intensity > 0:
            return  # a target already locked (maybe the sender missed its LOCKED)
        mine = self.auction
        if (
            mine is not None
            and mine.ref != ref
            and self.alliance is None
            and np.linalg.norm(mine.position - pos) <= self.notice_radius
        ):
            if auction.notice_wins((mine.intensity, self.id), (msg.intensity, msg.src)):
                return  # same target, mine wins: they will withdraw and bid in mine
            self.targets.pop(mine.ref, None)  # theirs wins: withdraw, and bid
            self.auction = None
            self.capture = None
            self.flag = RobotFlag.CRUISING
            self._event(t, EventKind.WITHDRAW, ref=mine.ref, to=ref)
        if info is None:
            self.targets[ref] = TargetInfo(TargetFlag.NOTICED, pos, msg.intensity, msg.src)
        self.open_notices[ref] = (msg.src, t + self.prm.bid_window_s)
        if mine is not None and self.auction is mine:
            return  # busy with my own auction, for another target
        if self.flag is RobotFlag.CRUISING and self.alliance is None:
            cost = float(np.linalg.norm(self._position - pos))
            if cost <= self.value:
                self._send(ac.Bid, target=msg.target, cost=min(cost, 3276.7))
                self.bids.setdefault(ref, {})[self.id] = cost
                self.pending_bids[ref] = t + self.prm.award_wait_s

    def _on_bid(self, msg: ac.Bid, t: float) -> None:
        ref = _ref(msg.target)
        for other, (leader, _) in list(self.open_notices.items()):
            if leader == msg.src and other != ref:  # it bids elsewhere: it withdrew its own
                del self.open_notices[other]
                if self.targets.get(other) and not self.targets[other].members:
                    del self.targets[other]
        _, deadline = self.open_notices.get(ref, (None, -np.inf))
        mine = self.auction is not None and self.auction.ref == ref
        if mine or t <= deadline:  # a bid after its deadline is late: ignored
            self.bids.setdefault(ref, {})[msg.src] = msg.cost

    def _on_award(self, msg: ac.Award, t: float) -> None:
        ref = _ref(msg.target)
        info = self.targets.get(ref)
        if info is not None and info.flag is TargetFlag.SEARCHED:
            return
        pos = np.asarray(msg.position, dtype=np.float64)
        if info is None:
            info = self.targets[ref] = TargetInfo(TargetFlag.NOTICED, pos)
        info.leader, info.members = msg.src, tuple(msg.members)
        self.open_notices.pop(ref, None)
        self.pending_bids.pop(ref, None)
        a = self.alliance
        if a is not None and a.ref == ref:
            if msg.src == a.leader:
                if self.id in msg.members:
                    a.members = tuple(msg.members)
                else:
                    self._event(t, EventKind.DROPPED, ref=ref)
                    self._dissolve(t)
            return
        if self.id in msg.members and a is None and self.auction is None:
            self._join(ref, msg.src, tuple(msg.members), t)

    def _on_share(self, msg: ac.Share, t: float) -> None:
        ref = _ref(msg.target)
        info = self.targets.get(ref)
        if info is not None and info.flag is TargetFlag.NOTICED and msg.fitness > info.best_fitness:
            info.best_fitness = msg.fitness  # everyone tracks the alliance's best estimate
            info.estimate = np.asarray(msg.position, dtype=np.float64)
        a = self.alliance
        if a is not None and a.ref == ref and self.capture is not None and msg.src in a.members:
            self.capture.on_share(msg.src, msg.position, msg.fitness, msg.trials, t)

    def _on_locked(self, msg: ac.Locked, t: float) -> None:
        ref = _ref(msg.target)
        pos = np.asarray(msg.position, dtype=np.float64)
        mine = self._mine()
        same_as_mine = mine == ref or (mine is not None and self._is_target_of(mine, pos))
        # another alliance chasing the same target (frames were lost) is over too
        for other in [r for r in self.targets if r not in (ref, mine)]:
            if self.targets[other].flag is TargetFlag.NOTICED and self._is_target_of(other, pos):
                del self.targets[other]
        self._mark_locked(ref, pos)
        self._event(t, EventKind.HEARD_LOCK, ref=ref, position=pos.tolist())
        if same_as_mine:
            if mine != ref:
                self.targets.pop(mine, None)
            self._dissolve(t)

    def _is_target_of(self, ref: Ref, pos: Vec) -> bool:
        """Could a target at ``pos`` be the one alliance ``ref`` chases? Its best reading S
        at its best position puts its target within radius(S) of there; a locked target
        farther away is another one."""
        info = self.targets[ref]
        where, s = info.estimate, info.best_fitness
        if self.capture is not None and self.capture.own is not None and ref == self._mine():
            _, best = self.capture.best(self._now)
            if best.fitness > s:
                where, s = best.position, best.fitness
        reach = self.signal.radius(max(s, self.signal.notice)) + self.lock_radius
        return bool(np.linalg.norm(where - pos) <= reach)

    def _mine(self) -> Ref | None:
        return self.alliance.ref if self.alliance else self.auction.ref if self.auction else None

    # ------------------------------------------------------------------ hosts
    def _event(self, t: float, kind: EventKind, **data: object) -> None:
        self.events.append(Event(t, kind, {"robot": self.id, **data}))


_HANDLERS = {
    ac.Status: Brain._on_status,
    ac.Notice: Brain._on_notice,
    ac.Bid: Brain._on_bid,
    ac.Award: Brain._on_award,
    ac.Share: Brain._on_share,
    ac.Locked: Brain._on_locked,
}


def _tref(ref: Ref) -> ac.TargetRef:
    return ac.TargetRef(owner=ref[0], number=ref[1])


def _ref(t: ac.TargetRef) -> Ref:
    return (t.owner, t.number)


def _i(s: float) -> float:
    return float(min(max(s, 0.0), 655.35))


def _fit(f: float) -> float:
    return float(min(max(f, -10.0), 645.35))
