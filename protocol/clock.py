"""The clock every process follows (DESIGN.md §4), driven by the sim's ticks on ``asr/clock``.

Between ticks, time runs on with the wall at the sim's speed-up, so a late task shows as
late; in lockstep it stands still at the tick, since the sim waits for the agent. Pure:
the wall time is passed in.
"""

from __future__ import annotations

from dataclasses import dataclass

from protocol.messages import Clock


@dataclass
class TickClock:
    tick: int = -1
    t: float = 0.0
    speedup: float = 1.0
    lockstep: bool = False
    _wall: float = 0.0

    @property
    def started(self) -> bool:
        return self.tick >= 0

    def on_tick(self, msg: Clock, wall: float) -> bool:
        """Take a tick; False for a repeat or an old one (the sim re-announces while it waits)."""
        if msg.tick <= self.tick:
            return False
        self.tick, self.t, self.speedup = msg.tick, msg.t, msg.speedup
        self.lockstep = msg.mode == "lockstep"
        self._wall = wall
        return True

    def now(self, wall: float) -> float:
        if self.lockstep or self.speedup == float("inf"):
            return self.t
        return self.t + (wall - self._wall) * self.speedup
