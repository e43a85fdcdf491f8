"""What a search brain is given and what it returns (DESIGN.md §3).

A brain sees only what a real robot has: its own pose estimate, the intensity measured
where it is, its sonar ranges and the frames its modem received. It never sees a
target position, the truth, or another robot's true position.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from protocol.acoustic import Stage

Vec = NDArray[np.float64]


class RobotFlag(enum.Enum):
    """g(A_i), Eq. 2 of the paper."""

    CRUISING = "A_x"
    FOUND = "A_y"  # noticed a target or awarded to an alliance, not yet searching
    SEARCHING = "A_z"  # in the cooperative (bee colony) search


class TargetFlag(enum.Enum):
    """g(T_i), Eq. 3 of the paper, as this robot knows it."""

    UNKNOWN = "T_x"
    NOTICED = "T_y"
    SEARCHED = "T_z"  # located and locked


STAGE_OF_FLAG = {
    RobotFlag.CRUISING: Stage.CRUISE,
    RobotFlag.FOUND: Stage.ALLIANCE,
    RobotFlag.SEARCHING: Stage.CAPTURE,
}


@dataclass(frozen=True)
class SignalModel:
    """Eq. 1's parameters and the thresholds: the robot's knowledge of its own sensor."""

    i_max: float
    i_min: float
    dis_min_m: float
    dis_max_m: float
    notice: float
    lock: float

    def at(self, distance_m: float) -> float:
        """S of one target at a distance (Eq. 1, clipped)."""
        if distance_m <= self.dis_min_m:
            return self.i_max
        if distance_m > self.dis_max_m:
            return self.i_min
        return self.i_max / distance_m

    def radius(self, level: float) -> float:
        """Distance within which one target gives at least ``level``."""
        return min(max(self.i_max / level, self.dis_min_m), self.dis_max_m)


@dataclass(frozen=True)
class SearchParams:
    """Tuning of the strategy; defaults are those the README's figures were made with."""

    alliance_size: int = 3  # the paper's alliances have three robots
    # cruise: improved random walk (III-A)
    step_min_m: float = 6.0
    step_max_m: float = 14.0
    memory_cell_m: float = 10.0
    # a cell counts as visited once a robot passed within this fraction of the notice
    # radius of its centre: it would have noticed a target there
    sensed_fraction: float = 0.6
    proposals: int = 24  # fresh candidates drawn before falling back to the nearest unvisited cell
    t0: float = 1.0  # temperature schedule T_k = max(t_min, t0 * decay^k), k = accepted steps
    t_decay: float = 0.97
    t_min: float = 0.05
    safety_margin_m: float = 3.0  # CrashCheck counts a hazard this close
    peer_memory_s: float = 60.0  # how long a peer's reported position counts as a hazard
    # alliance (III-B)
    bid_window_s: float = 3.0
    award_wait_s: float = 12.0  # a bidder that hears no award by then forgets the auction
    award_repeats: int = 2  # the leader sends AWARD this many extra times, against loss
    # capture (III-C)
    # Eq. 10: the box one step reaches. Its half-width adapts to the reading: a fraction
    # of the distance that S implies (Eq. 1 inverted), within these bounds.
    abc_step_m: float = 6.0
    abc_step_min_m: float = 1.0
    abc_step_fraction: float = 0.5
    abc_candidates: int = 8  # I-ABC's self-adaptive location selection; 1: plain Eq. 11
    limit: int = 4  # the Limit rule: abandon a source unimproved this many iterations
    share_max_age_s: float = 90.0
    max_iterations: int = 80  # give the target up (and cruise again) after this many cycles
    # motion
    arrive_m: float = 0.5
    status_period_s: float = 10.0


@dataclass(frozen=True)
class BrainConfig:
    """What a robot knows before the mission starts: itself, the roster, the box, its sensor."""

    robot_id: int
    roster: tuple[int, ...]
    world_size_m: tuple[float, float, float]
    signal: SignalModel
    key: bytes
    speed_m_s: float = 0.5
    robot_radius_m: float = 0.125
    params: SearchParams = field(default_factory=SearchParams)
    seed: int = 0


@dataclass(frozen=True)
class BrainInput:
    t: float  # sim seconds
    position: Vec  # own estimate, scenario frame (z = depth)
    yaw_rad: float
    intensity: float | None  # None: no fresh reading this step
    sonar: tuple[float, ...] | None  # +x, -x, +y, -y, +z (down), -z (up), body frame
    sonar_max_m: float
    frames: tuple[bytes, ...] = ()


@dataclass(frozen=True)
class BrainOutput:
    goal: Vec  # position set-point
    speed_m_s: float
    frames: tuple[bytes, ...]
    stage: Stage


@dataclass(frozen=True)
class Event:
    """Something a host may log or plot: notice, award, join, iteration, lock, dissolve."""

    t: float
    kind: str
    data: dict[str, Any]
