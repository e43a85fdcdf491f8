"""The clock every process follows (DESIGN.md §4), driven by the sim's ticks on ``asr/clock``.

Between ticks, time runs on with the wall at the sim's speed-up, so a late task shows as
late; in lockstep it stands still at the tick, since the sim waits for the agent. Pure:
the wall time is passed in.

A tick that cannot be the sim's is refused (``ClockError``) and changes nothing: one
forged ``Clock(tick = 2**62)`` used to stop every agent's loop for as long as it lasted.
The sim stamps tick n at ``n * dt`` with a fixed ``dt`` and mode, sends every tick in
order, and repeats only the last; so a tick is refused when its time is not its number
times its step, goes back, jumps more than a sim second ahead, or changes the step, the
mode, the mission's epoch or its start time. The first tick taken cannot be judged so:
that one only the mesh's authentication can vouch for.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from protocol.errors import InputError
from protocol.messages import Clock

MODES = ("realtime", "speedup", "lockstep")
MAX_JUMP_S = 1.0  # sim seconds a tick may skip (the sim sends each; a slow reader drops none)


class ClockError(InputError):
    """A tick this clock refuses; the message says why."""


@dataclass
class TickClock:
    tick: int = -1
    t: float = 0.0
    dt: float = 0.0
    speedup: float = 1.0
    lockstep: bool = False
    mode: str = ""
    epoch: int = 0
    start_unix: float = 0.0
    _wall: float = 0.0

    def unix(self, t: float) -> float:
        """Sim time ``t`` as the CAN logs stamp it: the Unix time of tick 0, plus ``t``."""
        return self.start_unix + t

    @property
    def started(self) -> bool:
        return self.tick >= 0

    def on_tick(self, msg: Clock, wall: float) -> bool:
        """Take a tick: True for a new one, False for a repeat of the last (the sim
        re-announces while it waits); ClockError for one that cannot be the sim's."""
        self.check(msg)
        if msg.tick == self.tick:
            return False
        self.tick, self.t, self.dt, self.speedup = msg.tick, msg.t, msg.dt, msg.speedup
        self.mode, self.lockstep, self.epoch = msg.mode, msg.mode == "lockstep", msg.epoch
        self.start_unix = msg.start_unix
        self._wall = wall
        return True

    def check(self, msg: Clock) -> None:
        """Raise ClockError if ``msg`` cannot follow the ticks taken so far."""
        if msg.mode not in MODES:
            raise ClockError(f"unknown mode {msg.mode!r}")
        if not (math.isfinite(msg.dt) and msg.dt > 0) or not msg.speedup > 0:
            raise ClockError(f"step {msg.dt} s or speed-up {msg.speedup} is not positive")
        if msg.tick < 0 or not math.isclose(msg.t, msg.tick * msg.dt, rel_tol=1e-9, abs_tol=1e-9):
            raise ClockError(f"tick {msg.tick} at t = {msg.t} is not tick x {msg.dt} s")
        if not self.started:
            return
        if msg.dt != self.dt or msg.mode != self.mode:
            raise ClockError(
                f"step or mode changed ({msg.dt} s {msg.mode}, was {self.dt} s {self.mode})"
            )
        if msg.epoch != self.epoch or msg.start_unix != self.start_unix:
            raise ClockError(f"epoch or start changed ({msg.epoch}, {msg.start_unix}; was "
                             f"{self.epoch}, {self.start_unix}): another mission")  # fmt: skip
        if msg.tick < self.tick:
            raise ClockError(f"tick {msg.tick} goes back (the last was {self.tick})")
        if (msg.tick - self.tick) * self.dt > MAX_JUMP_S + 1e-9:
            raise ClockError(f"tick {msg.tick} jumps {msg.tick - self.tick} ticks ahead")

    def now(self, wall: float) -> float:
        if self.lockstep or self.speedup == float("inf"):
            return self.t
        return self.t + (wall - self._wall) * self.speedup


@dataclass
class AckCheck:
    """Judges the acknowledgements (``ClockAck``) the sim and the emulator wait on. Each
    says how many frames its agent has sent in all, and the waiter holds the tick until
    they have arrived: one forged ``can_frames = 2**40`` slowed lockstep from 50 ticks/s to
    0.2 for good. So an ack is refused when it is for a tick not yet stepped (``lead``
    ticks allowed, for a waiter that may hear an agent before the sim), goes back, or
    claims more than ``per_tick`` frames a tick since the agent's last accepted ack; and
    the count waited for is the latest accepted, not the largest ever seen."""

    per_tick: int  # the most frames an agent can send in one tick
    lead: int = 0
    last: dict[int, tuple[int, int]] = field(default_factory=dict)  # id -> (tick, frames)

    def take(self, robot_id: int, tick: int, frames: int, now_tick: int) -> bool:
        """Record the ack if it can be the agent's; False (nothing recorded) if not."""
        last_tick, last_frames = self.last.get(robot_id, (-1, 0))
        if not last_tick <= tick <= now_tick + self.lead or frames < 0:
            return False
        if frames - last_frames > self.per_tick * max(tick - last_tick, 0):
            return False
        self.last[robot_id] = (tick, frames)
        return True

    def frames(self, robot_id: int) -> int:
        return self.last.get(robot_id, (-1, 0))[1]
