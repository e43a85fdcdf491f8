"""The typed local messages that travel on the Zenoh mesh (see ``topics.py`` for where).

msgspec Structs encoded as MessagePack arrays (``array_like``): compact and fast, and a
field added at the end with a default stays readable by older readers. Units are SI;
positions are in the scenario frame (x, y horizontal, z depth positive down). Times
``t`` are sim seconds on the clock of DESIGN.md §4.
"""

from __future__ import annotations

import msgspec

from protocol.scenario.schema import Fault

Vec3 = tuple[float, float, float]


class _Msg(msgspec.Struct, frozen=True, array_like=True, forbid_unknown_fields=False):
    pass


# Sensors: what a robot's instruments measure, with noise, published by the sim bridge.
class Imu(_Msg):
    t: float
    accel_m_s2: Vec3  # specific force, body frame (x forward, y right, z down)
    gyro_rad_s: Vec3  # angular rate, body frame
    attitude_rad: Vec3  # roll, pitch, yaw from the IMU's own filter


class Depth(_Msg):
    t: float
    depth_m: float  # from pressure, positive down


class Intensity(_Msg):
    t: float
    value: float  # S of Eq. 1 summed over targets, measured where the robot is


class Sonar(_Msg):
    """Ranges in six body-fixed directions: +x, -x, +y, -y, +z (down), -z (up)."""

    t: float
    ranges_m: tuple[float, float, float, float, float, float]
    max_range_m: float  # a range equal to this means nothing was seen


class Fix(_Msg):
    """An acoustic (USBL-like) position fix: measured at ``t_measured``, delivered later."""

    t: float  # delivery time
    t_measured: float
    position_m: Vec3
    sd_m: float


# Truth: the world as it is. Never read by an agent (DESIGN.md §2).
class Truth(_Msg):
    t: float
    id: int
    position_m: Vec3
    velocity_m_s: Vec3
    attitude_rad: Vec3  # roll, pitch, yaw
    collisions: int  # running count of contacts with bounds, obstacles or robots


# Clock (DESIGN.md §4): the sim announces each tick; in lockstep every agent acks it.
class Clock(_Msg):
    tick: int
    t: float
    dt: float
    mode: str  # "realtime", "speedup" or "lockstep"
    speedup: float


class ClockAck(_Msg):
    """An agent finished ``tick``; it has sent ``can_frames`` CAN frames and
    ``modem_frames`` acoustic frames in all, so the sim and the acoustic emulator can wait
    for those to arrive too (they travel on other links) before going on."""

    id: int
    tick: int
    can_frames: int = 0
    modem_frames: int = 0


# The acoustic link: what a modem is handed and what it hands back.
class AcousticTx(_Msg):
    t: float
    src: int
    frame: bytes  # an encoded protocol.acoustic frame
    priority: int = 0  # higher goes first in the transmit queue
    ttl_s: float = 0.0  # 0: never expires


class AcousticRx(_Msg):
    t: float
    dst: int
    frame: bytes
    snr_db: float = 0.0


class LinkCounts(_Msg):
    src: int
    dst: int
    outcomes: dict[str, int]  # outcome name -> frames


class AcousticStats(_Msg):
    t: float
    links: list[LinkCounts]


# The CAN fallback transport carries whole frames, so any python-can Bus can ride it.
class CanFrame(_Msg):
    sender: int  # random per Bus instance: a bus never hears its own frames
    seq: int  # per sender, for loss and order checks
    timestamp: float
    arbitration_id: int
    is_extended_id: bool
    is_remote_frame: bool
    is_error_frame: bool
    is_fd: bool
    dlc: int
    data: bytes


# Agent health for the launcher and the report.
class LoopFigures(_Msg):
    rate_hz: float
    runs: int
    lateness_median_ms: float
    lateness_p99_ms: float
    lateness_max_ms: float
    overruns: int
    slips: int
    run_mean_ms: float = 0.0  # wall time a run took: what the task costs the CPU
    run_max_ms: float = 0.0


# The agent's failsafe rules by name (firmware_py.failsafe), as its status and STATUSTEXT
# name them: the report lists every one, 0 trips included.
FAILSAFE_RULES = ("gcs_lost", "ekf", "esc", "sensor", "stall")


class AgentStatus(_Msg):
    t: float
    id: int
    stage: int
    loops: dict[str, LoopFigures]
    counters: dict[str, int]
    position_m: Vec3 = (0.0, 0.0, 0.0)  # the EKF's estimate, for the report's EKF error
    position_sd_m: float = 0.0


# Sim health for the launcher and the report: what happened on each robot's bus.
class SimStats(_Msg):
    t: float
    tick: int
    real_time_factor: float
    robots: dict[str, dict[str, int]]  # robot id -> counters (CAN, ESC, collisions)
    mesh_rejected: int  # frames off the mesh that did not decode
    lockstep_dropped: list[int]  # agents dropped from the lockstep for silence, in order


# Faults injected at run time: the same tables as the scenario's [[faults]].
class FaultCommand(_Msg):
    fault: Fault


MESSAGE_TYPES: tuple[type[_Msg], ...] = (
    Imu,
    Depth,
    Intensity,
    Sonar,
    Fix,
    Truth,
    Clock,
    ClockAck,
    AcousticTx,
    AcousticRx,
    AcousticStats,
    CanFrame,
    AgentStatus,
    SimStats,
    FaultCommand,
)
