"""What the mission launcher sees on the mesh: truth, agents' status, link and sim stats,
and the LOCKED frames, kept as the tracks and timelines the report and the plots need.

Pure: Zenoh's callback threads hand decoded messages to the ``on_*`` methods (each only
updates this object's state); nothing here does I/O.

A target counts as locked when a robot broadcasts LOCKED while it truly is within the
lock radius (plus half a metre) of the target: the launcher, unlike the robots, may know
where the targets and the robots are.
"""

from __future__ import annotations

import math
from collections import Counter, defaultdict, deque
from dataclasses import dataclass, field

from protocol import messages as m
from protocol.acoustic import FrameError, FrameKeys, Locked
from protocol.scenario import Scenario, radius_for
from protocol.track import Track

TRACK_PERIOD_S = 0.5  # tracks start at 2 Hz: enough for the plots, small for trace.json
RECENT_S = 10.0  # full-rate truth kept this long: a lock is judged at the next status (1 Hz)
STAGE_GAP_S = 3.0  # statuses (1 Hz) further apart than this: the agent was down between
EKF_SETTLE_S = 5.0  # EKF error counts from here: the filter starts from the launch point
LOCK_MARGIN_M = 0.5  # the intensity a robot locks on is noisy


def _track() -> Track:
    return Track(TRACK_PERIOD_S)


@dataclass
class StageRun:
    """A stage a robot reported from ``t`` until ``until`` (sim s), with no gap between."""

    t: float
    until: float
    stage: int


def add_stage(runs: list[StageRun], t: float, stage: int) -> None:
    """One stage report into a robot's runs: their number grows with what the robot does
    (and with its restarts), not with time. A stage holds until the next one's report."""
    last = runs[-1] if runs else None
    if last is not None and t - last.until <= STAGE_GAP_S:
        last.until = t
        if stage == last.stage:
            return
    runs.append(StageRun(t, t, stage))


def runs_json(runs: list[StageRun]) -> dict[str, list]:
    """``{"t": [...], "until": [...], "stage": [...]}``, as trace.json stores the runs."""
    return {"t": [r.t for r in runs], "until": [r.until for r in runs],
            "stage": [r.stage for r in runs]}  # fmt: skip


@dataclass
class ErrorSum:
    """The running sum behind an RMS: memory that does not grow with the run."""

    n: int = 0
    sq: float = 0.0

    def add(self, err: float) -> None:
        self.n += 1
        self.sq += err * err

    @property
    def rms(self) -> float | None:
        return math.sqrt(self.sq / self.n) if self.n else None


@dataclass
class Watch:
    sc: Scenario
    key: bytes
    t: float = 0.0
    clock_heard: bool = False  # the sim's clock has reached us: the mesh is up
    start_unix: float = 0.0  # the sim's tick 0, on the Unix clock: the CAN logs' zero
    ended: bool = False
    truth: dict[int, m.Truth] = field(default_factory=dict)
    truth_track: dict[int, Track] = field(default_factory=lambda: defaultdict(_track))
    truth_recent: dict[int, deque[m.Truth]] = field(default_factory=lambda: defaultdict(deque))
    ekf_track: dict[int, Track] = field(default_factory=lambda: defaultdict(_track))
    stages: dict[int, list[StageRun]] = field(default_factory=lambda: defaultdict(list))
    path_m: Counter[int] = field(default_factory=Counter)
    status: dict[int, m.AgentStatus] = field(default_factory=dict)
    ekf_error: dict[int, ErrorSum] = field(default_factory=lambda: defaultdict(ErrorSum))
    acoustic: m.AcousticStats | None = None
    sim: m.SimStats | None = None
    locked_at: dict[int, tuple[float, int]] = field(default_factory=dict)  # target -> (t, by)
    _locks_judged: set[tuple[int, float]] = field(default_factory=set, init=False)

    def __post_init__(self) -> None:
        self.keys = FrameKeys(self.key)  # its epoch comes with the sim's clock

    def end(self) -> None:
        """The mission is over: sim time and the robots' truth stop here, while the
        processes stop (a paced sim runs on meanwhile); their final counters still come."""
        self.ended = True

    def on_clock(self, c: m.Clock) -> None:
        self.clock_heard = True
        self.keys.epoch = c.epoch
        self.start_unix = c.start_unix
        if not self.ended:
            self.t = max(self.t, c.t)

    def on_truth(self, tr: m.Truth) -> None:
        if self.ended:
            return
        last = self.truth.get(tr.id)
        if last is not None:
            self.path_m[tr.id] += math.dist(last.position_m, tr.position_m)
        self.truth[tr.id] = tr
        self.truth_track[tr.id].add(tr.t, tr.position_m)
        recent = self.truth_recent[tr.id]
        recent.append(tr)
        while recent[0].t < tr.t - RECENT_S:
            recent.popleft()

    def on_status(self, st: m.AgentStatus) -> None:
        self.status[st.id] = st
        # a lock no modem carried (solo) is judged as LOCKED is, once (by its robot and
        # time, which also tells a restarted agent's new locks from its old ones)
        for t, _ in st.locks:
            if (st.id, t) not in self._locks_judged:
                self._locks_judged.add((st.id, t))
                self._judge_lock(st.id, t, self._truth_at(st.id, t))
        add_stage(self.stages[st.id], st.t, st.stage)
        self.ekf_track[st.id].add(st.t, st.position_m)
        tr = self.truth.get(st.id)
        if tr is not None and st.t > EKF_SETTLE_S:
            self.ekf_error[st.id].add(math.dist(tr.position_m, st.position_m))

    def on_acoustic(self, stats: m.AcousticStats) -> None:
        self.acoustic = stats

    def on_sim(self, stats: m.SimStats) -> None:
        self.sim = stats

    def on_tx(self, tx: m.AcousticTx) -> None:
        try:
            frame = self.keys.decode(tx.frame, tx.t)
        except FrameError:
            return
        if not isinstance(frame, Locked):
            return
        where = self.truth.get(tx.src)
        self._judge_lock(frame.src, tx.t, None if where is None else where.position_m)

    def _judge_lock(self, robot: int, t: float, where: tuple[float, float, float] | None) -> None:
        """Judged where the robot truly was (what it reports is its EKF's estimate)."""
        if where is None:
            return
        reach = radius_for(self.sc.signal.lock, self.sc.signal) + LOCK_MARGIN_M
        for k, target in enumerate(self.sc.targets):
            if k not in self.locked_at and math.dist(where, target.position_m) <= reach:
                self.locked_at[k] = (t, robot)

    def _truth_at(self, robot: int, t: float) -> tuple[float, float, float] | None:
        """The robot's true position nearest to time t: at full rate if t is recent."""
        recent = self.truth_recent.get(robot)
        if recent and recent[0].t <= t:
            return min(recent, key=lambda tr: abs(tr.t - t)).position_m
        track = self.truth_track.get(robot)
        return None if track is None else track.nearest(t)

    @property
    def all_locked(self) -> bool:
        return len(self.locked_at) == len(self.sc.targets)
