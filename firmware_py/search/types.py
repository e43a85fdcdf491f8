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
from protocol.modems import ModemPlan
from protocol.scenario import SearchParams
from protocol.scenario.signal_model import intensity_at, radius_for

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
    """Eq. 1's parameters and the thresholds: the robot's knowledge of its own sensor.

    Eq. 1 itself, edges included, is the protocol's (``protocol.scenario.signal_model``):
    the brain evaluates the very function the world's sensors do.
    """

    i_max: float
    i_min: float
    dis_min_m: float
    dis_max_m: float
    notice: float
    lock: float
    noise: float = 0.0  # the sensor's additive noise, standard deviation
    fading_db: float = 0.0  # its log-normal fading, standard deviation in dB

    def at(self, distance_m: float) -> float:
        """S of one target at a distance (Eq. 1, clipped)."""
        return intensity_at(distance_m, self)

    def radius(self, level: float) -> float:
        """Distance within which one target gives at least ``level`` (``radius_for``)."""
        return radius_for(level, self)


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
    # where each robot of the roster is launched (the deployment plan), in roster order
    launch_positions_m: tuple[tuple[float, float, float], ...] = ()
    modem: ModemPlan | None = None  # None: the ideal modem, no airtime to share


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


class EventKind(enum.Enum):
    """What a brain reports to its host (the agent's STATUSTEXT, the study's figures)."""

    NOTICE = "notice"  # this robot noticed a target and opened an auction
    AWARD = "award"  # as leader, it awarded the alliance (members)
    JOIN = "join"  # it joined an alliance it was awarded to
    WITHDRAW = "withdraw"  # it gave its own auction up for a stronger notice of the target
    DROPPED = "dropped"  # its leader's later award no longer names it
    SEARCH = "search"  # it began its capture with a first measurement (position, fitness)
    ITERATION = "iteration"  # one capture iteration measured (iteration, fitness, best, role)
    GIVE_UP = "give_up"  # max_iterations without a lock: the target may be noticed afresh
    LOCK = "lock"  # it locked a target (position, intensity, iterations, evaluations)
    HEARD_LOCK = "heard_lock"  # another robot's LOCKED
    DISSOLVE = "dissolve"  # its alliance is over


@dataclass(frozen=True)
class Event:
    """Something a host may log or plot."""

    t: float
    kind: EventKind
    data: dict[str, Any]
