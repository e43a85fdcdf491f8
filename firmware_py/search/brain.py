"""The search brain: one per robot, stepped by a host (the agent's stage loop or the study).

Stages (Eq. 2): CRUISING (A_x) walks by the cruise strategy; FOUND (A_y) is an
auctioneer waiting for bids or a member on its way to an alliance's target; SEARCHING
(A_z) runs the bee colony until the measured intensity reaches ``lock``.

The brain is the stage machine: it senses, walks, searches and locks, and composes the
alliance protocol (``alliance.py``: notices, bids, awards, recruiting), whose changes
move it between stages. SHARE frames from robots the leader did not name are ignored.
A cruising robot leaves the spheres of targets that other alliances hold to them
(``_claim``: where the cruise shares what it hears at all), until the target is locked
or nothing has been heard of its alliance for ``share_max_age_s``.
Frames are idempotent: a duplicate (same source and sequence within DEDUP_S) is
dropped, and LOCKED ends an alliance whoever sent it. Frames are tagged with the keys of
their window of sim time (``protocol.acoustic.keys``): DEDUP_S covers the two windows a
frame is accepted in, so a replay is refused at any age.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import msgspec
import numpy as np

from firmware_py.search.alliance import (
    Alliance,
    AllianceProtocol,
    Change,
    TargetInfo,
    ref_of,
    wire_ref,
)
from firmware_py.search.auction import Ref
from firmware_py.search.capture import Capture
from firmware_py.search.evaluation import SignalHistory, fitness
from firmware_py.search.knowledge import Knowledge
from firmware_py.search.lock_test import LockTest
from firmware_py.search.memory import VisitedCells
from firmware_py.search.outbox import Outbox, rules_for
from firmware_py.search.schedule import paced, pacer_for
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
from protocol.scenario import SearchParams

DEDUP_S = 2 * ac.WINDOW_S
ANNOUNCE_PERIODS = 10  # a lock is repeated with STATUS for at most this many periods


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
        capture_factory: Callable[[Brain, Vec], Capture],  # (brain, capture box centre)
        *,
        modem: bool = True,
    ) -> None:
        self.cfg = config
        self.modem = modem  # off: nothing is sent and nothing heard (the solo ablation)
        # the host sets the mission's epoch (the agent: from the sim's clock)
        self.keys = ac.FrameKeys(config.key)
        self.id = config.robot_id
        # a slow modem stretches the timings and paces the frames (schedule.py, outbox.py);
        # with the modem off there is nothing to pace
        plan = config.modem if modem else None
        self._plan = plan
        self.prm = self._settings(config.params)
        self.signal = config.signal
        self.rng = np.random.default_rng([config.seed, config.robot_id])
        self.knowledge = Knowledge(config.world_size_m, config.robot_radius_m)
        self.memory = VisitedCells(config.world_size_m, self.prm.memory_cell_m)
        self.history = SignalHistory()
        self.notice_radius = self.signal.radius(self.signal.notice)
        self.lock_radius = self.signal.radius(self.signal.lock)
        self._last_cell: tuple[int, int, int] | None = None
        self.cruise = cruise_factory(self)
        self._capture_factory = capture_factory

        self.flag = RobotFlag.CRUISING
        value = self.prm.bid_reach_m or float(np.linalg.norm(config.world_size_m))  # V
        self.alliances = AllianceProtocol(
            self.id, self.prm, value, self.notice_radius, self._send, self._event
        )
        self.capture: Capture | None = None
        self.goal: _Goal | None = None
        self.status_flags = ac.StatusFlag(0)  # the host's health bits, sent in STATUS

        self.events: list[Event] = []
        self.counters = Counters()
        self._seq = 0
        self._seen: dict[tuple[int, int], float] = {}
        self._out: list[bytes] = []
        pacer = pacer_for(plan, config.roster.index(self.id),
                          np.random.default_rng([config.seed, config.robot_id, 1]))  # fmt: skip
        self.outbox = Outbox(pacer, rules_for(self.prm))
        self._next_status = float(self.rng.uniform(0, self.prm.status_period_s))
        self._peer_locks: dict[int, int] = {}  # each peer's count of known locks (STATUS)
        self._locked: list[Vec] = []  # where the targets known to be locked are, each once
        # our locks still announced: the LOCKED fields, the count we knew, until when
        self._announcing: dict[Ref, tuple[dict[str, Any], int, float]] = {}
        self._latest: float | None = None
        self._position = np.zeros(3)
        self._now = 0.0
        self.lock_test = LockTest(self.signal.lock, self.signal.fading_db,
                                  self._lock_confirm(), 2 * self.prm.arrive_m)  # fmt: skip
        self._derive()

    def retune(self, params: SearchParams) -> None:
        """New ``[search]`` settings, live (a parameter set from the ground station): every
        part reads them at its next use; a value derived once (the capture's step, the
        cruise's temperature) changes at its next start. The visited-cell grid keeps its
        cell: ``memory_cell_m`` takes effect when the brain is next made."""
        self.prm = self._settings(
            msgspec.structs.replace(params, memory_cell_m=self.prm.memory_cell_m)
        )
        self.alliances.prm = self.prm
        self.cruise.params = self.prm
        if self.capture is not None:
            self.capture.params = self.prm
        self.outbox.rules = rules_for(self.prm)
        self._derive()

    def _settings(self, params: SearchParams) -> SearchParams:
        """``[search]`` as this robot runs it: timings paced to its modem; with the modem
        off, alliances of one, since nobody can hear a NOTICE or send a bid (a noticer would
        wait out a bid window and re-open auctions for recruits that cannot come)."""
        prm = paced(params, self._plan)
        return prm if self.modem else msgspec.structs.replace(prm, alliance_size=1)

    def _derive(self) -> None:
        self._sensed_radius = self.prm.sensed_fraction * self.notice_radius
        self.lock_test.configure(self._lock_confirm(), 2 * self.prm.arrive_m)

    def _lock_confirm(self) -> int:
        """Readings the lock's first look takes: ``lock_confirm``, or ⌈fading²⌉."""
        return self.prm.lock_confirm or max(1, math.ceil(self.signal.fading_db**2))

    # ------------------------------------------------------------------ the step
    def step(self, inp: BrainInput) -> BrainOutput:
        t, p = inp.t, np.asarray(inp.position, dtype=np.float64)
        self._position, self._now = p, t
        self._out = []
        for raw in inp.frames if self.modem else ():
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
        goal = self.goal
        assert goal is not None  # _advance leaves one
        self._claim()
        if t >= self._next_status:
            self._next_status = t + self.prm.status_period_s
            self._send(
                ac.Status, position=ac.POSITION.clamp(p), stage=self.stage,
                flags=self.status_flags, locks=ac.LOCKS.clamp(self._known_locks()),
                goal=ac.POSITION.clamp(goal.point),
            )  # fmt: skip
            self._announce_locks(t)
        for cls, fields in self.outbox.release(t):
            msg = cls(src=self.id, seq=self._seq, **fields)
            self._seq = ac.SEQ.wrap(self._seq + 1)
            self._out.append(self.keys.encode(msg, t))
            self.counters.frames_out += 1
        return BrainOutput(goal.point, self.cfg.speed_m_s, tuple(self._out), self.stage)

    @property
    def stage(self) -> ac.Stage:
        return STAGE_OF_FLAG[self.flag]

    @property
    def targets(self) -> dict[Ref, TargetInfo]:
        """What this robot knows of the targets (Eq. 3), the alliance protocol's table."""
        return self.alliances.targets

    @property
    def alliance(self) -> Alliance | None:
        return self.alliances.alliance

    def fitness_here(self) -> float | None:
        """Eq. 8 where the robot last was, from its last reading; None before one (the
        NAMED_VALUE ``fitness``)."""
        if self._latest is None:
            return None
        return fitness(self._position, self._now, self._latest, self.knowledge, self.prm)

    # ------------------------------------------------------------------ sensing
    def _residual(self, p: Vec, s: float) -> float:
        """The part of S that the locked targets do not explain (their share overstated)."""
        explained = sum(
            self.signal.at(max(math.dist(p, q) - self.lock_radius, 0.0)) for q in self._locked
        )
        return s - explained

    def _known_locks(self) -> int:
        return len(self._locked)

    def _note_lock(self, ref: Ref, p: Vec) -> None:
        """Target ``ref`` is locked at p. Two locks within two lock radii are one target
        locked twice (a LOCKED lost on the way): it is explained and counted once."""
        self.alliances.mark_locked(ref, p)
        if all(math.dist(p, q) > 2 * self.lock_radius for q in self._locked):
            self._locked.append(np.array(p, dtype=np.float64))

    def _announce_locks(self, t: float) -> None:
        """Each lock of ours goes out again with our STATUS until every peer's STATUS
        counts as many locks as we knew of when we made it (or ANNOUNCE_PERIODS have
        passed: a peer that never answers is gone or out of range)."""
        peers = [i for i in self.cfg.roster if i != self.id]
        for ref, (fields, known, until) in list(self._announcing.items()):
            if t > until or all(self._peer_locks.get(i, 0) >= known for i in peers):
                del self._announcing[ref]
            else:
                self._send(ac.Locked, **fields)

    def _claim(self) -> None:
        """The spheres of the targets other alliances hold, kept out of the cruise."""
        if not self.cruise.shares_memory:
            return  # the paper's walk knows nothing of what it hears
        mine = self.alliances.current
        self.knowledge.set_claims([
            (info.estimate, self.notice_radius)
            for ref, info in self.targets.items()
            if info.flag is TargetFlag.NOTICED and ref != mine and info.leader != self.id
        ])  # fmt: skip

    def _known_nearby(self, p: Vec) -> bool:
        """Is an alliance already on a target this robot could be sensing?"""
        return any(
            info.flag is TargetFlag.NOTICED and math.dist(p, info.estimate) <= self.notice_radius
            for info in self.targets.values()
        )

    def _on_intensity(self, p: Vec, s: float, t: float) -> None:
        """React to a reading ``s`` (already less what locked targets explain)."""
        self.lock_test.add(p, s)
        if s >= self.signal.lock and self.lock_test.confirms(p, self.alliances.current):
            ref = self.alliance.ref if self.alliance else self.alliances.new_ref()
            self._lock(ref, p, s, t)
            return
        if self.flag is RobotFlag.CRUISING:  # free: neither auctioneer nor member
            if s > self.signal.notice and not self._known_nearby(p):
                self.alliances.open(p, s, t)
                self.flag = RobotFlag.FOUND
                self.capture = self._capture_factory(self, p)
                self._set_goal(p, t)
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
    def _follow(self, change: Change | None, t: float) -> None:
        """The stage a frame's change to this robot's alliance puts it in."""
        if change is Change.JOINED:
            assert self.alliance is not None
            # Members head for the notice position, not the alliance's best source: coming
            # in from their own directions they spread the bees, and the readings they take
            # on the way fix the target better than a cluster around one point would.
            estimate = self.targets[self.alliance.ref].estimate
            self.capture = self._capture_factory(self, estimate)
            self.flag = RobotFlag.FOUND
            self._set_goal(estimate, t)
        elif change is Change.WITHDREW:
            self.capture = None
            self.flag = RobotFlag.CRUISING
        elif change is Change.DROPPED:
            self._dissolve(t)

    def _begin_search(self, p: Vec, fit: float, t: float) -> None:
        assert self.capture is not None
        self.capture.start(p, fit, t)
        self.flag = RobotFlag.SEARCHING
        ref = self.alliances.current
        self._event(t, EventKind.SEARCH, ref=ref, position=p.tolist(), fitness=fit)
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
        self._sync_members()
        cap.adapt_step(self.signal.radius(max(self._latest or 0.0, self.signal.notice)))
        self._set_goal(cap.next_candidate(p, t), t)

    def _share(self, t: float) -> None:
        cap, a = self.capture, self.alliance
        assert cap is not None and cap.own is not None
        if a is None:
            return  # an auctioneer still in its bid window shares once it has members
        src, whose = cap.shared()
        self._send(
            ac.Share, target=wire_ref(a.ref), iteration=ac.ITERATION.wrap(cap.iteration),
            position=ac.POSITION.clamp(src.position), fitness=ac.FITNESS.clamp(src.fitness),
            trials=ac.TRIALS.clamp(src.trials), source=whose,
        )  # fmt: skip

    def _lock(self, ref: Ref, p: Vec, s: float, t: float) -> None:
        fields = {"target": wire_ref(ref), "position": ac.POSITION.clamp(p),
                  "intensity": ac.INTENSITY.clamp(s)}  # fmt: skip
        self._send(ac.Locked, **fields)
        iterations = self.capture.iteration if self.capture else 0
        evaluations = self.capture.evaluations if self.capture else 0
        self._note_lock(ref, p)
        self.lock_test.locked()
        until = t + ANNOUNCE_PERIODS * self.prm.status_period_s
        self._announcing[ref] = (fields, self._known_locks(), until)
        self._event(
            t, EventKind.LOCK, ref=ref, position=p.tolist(), intensity=s,
            iterations=iterations, evaluations=evaluations,
        )  # fmt: skip
        self._dissolve(t)

    def _dissolve(self, t: float) -> None:
        self.alliances.leave(t)
        self.capture = None
        self.flag = RobotFlag.CRUISING
        self.cruise.reset()
        self.goal = None

    # ------------------------------------------------------------------ timers and motion
    def _set_goal(self, q: Vec, t: float) -> None:
        q = self.knowledge.clamp(np.asarray(q, dtype=np.float64))
        travel = math.dist(q, self._position) / self.cfg.speed_m_s
        self.goal = _Goal(q, t + 1.5 * travel + 10.0)

    def _arrived(self, p: Vec, t: float) -> bool:
        g = self.goal
        return g is None or t >= g.deadline or math.dist(g.point, p) <= self.prm.arrive_m

    def _advance(self, p: Vec, t: float) -> None:
        if self.alliances.close_due(t) and self.capture is not None and self.capture.own is None:
            s = self._latest if self._latest is not None else 0.0
            self._begin_search(p, fitness(p, t, s, self.knowledge, self.prm), t)
        self.alliances.tick(t, self._latest or 0.0)
        if self.flag is RobotFlag.CRUISING and self._arrived(p, t):
            self._set_goal(self.cruise.next_goal(p, t, self.history), t)
        if self.goal is None:
            self._set_goal(p, t)

    # ------------------------------------------------------------------ the modem
    def _send(self, cls: type[ac.Message], **fields: object) -> None:
        if not self.modem:
            return
        self.outbox.put(self._now, cls, fields)

    def _receive(self, raw: bytes, t: float) -> None:
        self.counters.frames_in += 1
        try:
            msg = self.keys.decode(raw, t)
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
        self._peer_locks[msg.src] = msg.locks
        p = np.asarray(msg.position, dtype=np.float64)
        # only a cruising peer's goal is ground about to be searched: a capturing one's
        # lies in the sphere its alliance claims
        self.knowledge.add_peer(msg.src, t, p, msg.goal if msg.stage is ac.Stage.CRUISE else None)
        if self.cruise.shares_memory:  # the paper's walk remembers only its own cells
            self.memory.add_sensed(p, self._sensed_radius)

    def _on_status_share(self, msg: ac.StatusShare, t: float) -> None:
        self._on_status(msg.status(), t)
        self._on_share(msg.share(), t)

    def _remember(self, p: Vec) -> None:
        cell = self.memory.cell(p)
        if cell != self._last_cell:  # the sensed sphere only changes with the cell
            self._last_cell = cell
            self.memory.add_sensed(p, self._sensed_radius)

    def _on_notice(self, msg: ac.Notice, t: float) -> None:
        pos = np.asarray(msg.position, dtype=np.float64)
        if self._residual(pos, msg.intensity) <= self.signal.notice and msg.intensity > 0:
            return  # a target already locked (maybe the sender missed its LOCKED)
        self._follow(self.alliances.on_notice(msg, self._position, t), t)

    def _on_bid(self, msg: ac.Bid, t: float) -> None:
        self.alliances.on_bid(msg, t)

    def _on_award(self, msg: ac.Award, t: float) -> None:
        self._follow(self.alliances.on_award(msg, t), t)

    def _on_share(self, msg: ac.Share, t: float) -> None:
        ref = ref_of(msg.target)
        self.alliances.hear(ref, t)
        info = self.targets.get(ref)
        if info is not None and info.flag is TargetFlag.NOTICED and msg.fitness > info.best_fitness:
            info.best_fitness = msg.fitness  # everyone tracks the alliance's best estimate
            info.estimate = np.asarray(msg.position, dtype=np.float64)
        a = self.alliance
        if a is not None and a.ref == ref and self.capture is not None and msg.src in a.members:
            self._sync_members()
            self.capture.on_share(msg.src, msg.position, msg.fitness, msg.trials, t, msg.source)

    def _sync_members(self) -> None:
        """The capture's view of the alliance: its leader's latest AWARD."""
        if self.capture is not None and self.alliance is not None:
            self.capture.members = self.alliance.members

    def _on_locked(self, msg: ac.Locked, t: float) -> None:
        ref = ref_of(msg.target)
        known = self.targets.get(ref)
        if known is not None and known.flag is TargetFlag.SEARCHED:
            return  # an announcement repeated for a peer that had not heard it
        pos = np.asarray(msg.position, dtype=np.float64)
        mine = self.alliances.current
        same_as_mine = mine == ref or (mine is not None and self._is_target_of(mine, pos))
        # another alliance chasing the same target (frames were lost) is over too
        for other in [r for r in self.targets if r not in (ref, mine)]:
            if self.targets[other].flag is TargetFlag.NOTICED and self._is_target_of(other, pos):
                del self.targets[other]
        self._note_lock(ref, pos)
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
        cap = self.capture
        if cap is not None and cap.own is not None and ref == self.alliances.current:
            _, best = cap.best(self._now)
            if best.fitness > s:
                where, s = best.position, best.fitness
        reach = self.signal.radius(max(s, self.signal.notice)) + self.lock_radius
        return bool(np.linalg.norm(where - pos) <= reach)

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
    ac.StatusShare: Brain._on_status_share,
}
