"""The sim's clock (DESIGN.md §4): pacing against the wall, and the lockstep barrier.

Pacing: sim time runs ``speedup`` times faster than the wall (1 is real time; ``inf``
is as fast as the work allows). Lockstep adds a barrier in the manner of ArduPilot and
PX4 SITL: tick n+1 is stepped only once every registered agent has acknowledged tick n.
An agent registers by acknowledging any tick; one that stays silent past the timeout
(wall seconds, so a stalled agent cannot freeze the sim) is dropped from the barrier and
reported, and joins again when it next acknowledges. An agent expected at the start has
the longer ``join_timeout_s`` for its first acknowledgement: a loaded machine can take
more than a tick's timeout to start six Python processes. Pure logic: callers pass the wall
time in, so both classes are tested without sleeping.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from protocol.clock import AckCheck


@dataclass
class Pacer:
    speedup: float  # sim seconds per wall second; math.inf: unpaced
    wall0: float = 0.0
    sim0: float = 0.0

    def start(self, wall: float, sim: float = 0.0) -> None:
        self.wall0, self.sim0 = wall, sim

    def wall_deadline(self, sim: float) -> float:
        """When, on the wall clock, sim time ``sim`` is due."""
        if math.isinf(self.speedup):
            return -math.inf
        return self.wall0 + (sim - self.sim0) / self.speedup

    def real_time_factor(self, wall: float, sim: float) -> float:
        elapsed = wall - self.wall0
        return (sim - self.sim0) / elapsed if elapsed > 0 else 0.0


JOIN_TIMEOUT_S = 60.0
# An agent sends a round of four set-points per fast-loop run (50 Hz), and its stall
# watchdog a round more: sixteen rounds a tick is more than any --tick-hz allows.
MAX_CAN_FRAMES_PER_TICK = 64


@dataclass
class Barrier:
    timeout_s: float  # wall seconds an agent may take over one tick
    expected: set[int] = field(default_factory=set)  # agents awaited before they first ack
    join_timeout_s: float = JOIN_TIMEOUT_S  # wall seconds an expected agent may take to start
    members: dict[int, int] = field(default_factory=dict)  # id -> last tick acked
    # what each agent says it has sent on its CAN bus, judged before it is waited for
    acks: AckCheck = field(default_factory=lambda: AckCheck(MAX_CAN_FRAMES_PER_TICK))
    dropped: list[tuple[int, int]] = field(default_factory=list)  # (id, tick) reports
    _waiting_since: float | None = None

    def ack(self, robot_id: int, tick: int, can_frames: int, now_tick: int) -> bool:
        """Take an agent's ack of ``tick`` (``now_tick`` is the tick announced);
        False for one that cannot be an agent's (``AckCheck``), which changes nothing."""
        if not self.acks.take(robot_id, tick, can_frames, now_tick):
            return False
        self.members[robot_id] = max(tick, self.members.get(robot_id, -1))
        if robot_id in self.expected:
            self.expected.discard(robot_id)
            self._waiting_since = None  # a join is progress: the wait starts again from it
        return True

    def missing(self, tick: int, can_received: Mapping[int, int]) -> set[int]:
        """Agents (registered or expected) that have not acknowledged ``tick``, or whose
        CAN frames sent before the acknowledgement have not all arrived."""
        late = {
            i
            for i, last in self.members.items()
            if last < tick or can_received.get(i, 0) < self.acks.frames(i)
        }
        return late | self.expected

    def ready(self, tick: int, wall: float, can_received: Mapping[int, int]) -> bool:
        """May the tick after ``tick`` be announced? Drops whoever has kept it waiting past
        the timeout."""
        missing = self.missing(tick, can_received)
        if not missing:
            self._waiting_since = None
            return True
        if self._waiting_since is None:
            self._waiting_since = wall
        waited = wall - self._waiting_since
        drop = {
            i
            for i in missing
            if waited >= (self.join_timeout_s if i in self.expected else self.timeout_s)
        }
        for i in sorted(drop):
            self.members.pop(i, None)
            self.expected.discard(i)
            self.dropped.append((i, tick))
        if drop != missing:
            return False  # still waiting for an agent to start
        self._waiting_since = None
        return True
