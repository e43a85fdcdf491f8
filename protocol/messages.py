"""The typed local messages that travel on the Zenoh mesh (see ``topics.py`` for where).

msgspec Structs encoded as MessagePack arrays (``array_like``): compact and fast, and a
field added at the end with a default stays readable by older readers. Units are SI;
positions are in the scenario frame (x, y horizontal, z depth positive down). Times
``t`` are sim seconds on the clock of DESIGN.md §4.
"""

from __future__ import annotations

from typing import TypeVar

import msgspec

from protocol.scenario.schema import Fault

Vec3 = tuple[float, float, float]
_C = TypeVar("_C", bound="_Counts")


class _Msg(msgspec.Struct, frozen=True, array_like=True, forbid_unknown_fields=False):
    pass


# Sensors: what a robot's instruments measure, with noise; the sim bridge sends them in a
# robot's Readings (below).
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
    epoch: int = 0  # the mission's, drawn by the sim at its start: binds the acoustic frames
    # Unix time (s) of the sim's tick 0: sim time t is Unix time start_unix + t in the CAN
    # logs (0: a sim before this field, and the logs then carry sim time alone)
    start_unix: float = 0.0


class Readings(_Msg):
    """One robot's tick: the clock and every reading of its instruments due at it, in one
    message (as PX4's lockstep runs on the timestamps of HIL_SENSOR). The agent runs its
    loops on the clock it carries; a sensor with nothing due at the tick is None. Fixes
    arrive late by their travel time, so more than one may land on a tick."""

    clock: Clock
    imu: Imu | None = None
    depth: Depth | None = None
    intensity: Intensity | None = None
    sonar: Sonar | None = None
    fixes: tuple[Fix, ...] = ()


class ClockAck(_Msg):
    """An agent finished ``tick``; it has sent ``can_frames`` CAN frames and
    ``modem_frames`` acoustic frames in all, so the sim and the acoustic emulator can wait
    for those to arrive too (they travel on other links) before going on.
    ``modem_read_tick`` is the next tick at which it reads its modem: the emulator marks
    "delivered through here" for it only from then (0: on every tick)."""

    id: int
    tick: int
    can_frames: int = 0
    modem_frames: int = 0
    modem_read_tick: int = 0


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


class CanFrames(_Msg):
    """What one sample on a CAN key carries: the frames a sender put at once, in order
    (a round of four set-points is one Zenoh put, not four; a single frame is a batch of
    one). Their ``seq`` run on from one batch to the next."""

    frames: tuple[CanFrame, ...]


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


class _Counts(msgspec.Struct, array_like=True, forbid_unknown_fields=False):
    """A block of counters: mutable, so the agent counts in it directly; every field has a
    default, so a reader takes a status with fewer fields (an older writer) as zeros."""


class CanCounts(_Counts):
    """The agent's end of its CAN thruster bus."""

    sent: int = 0  # frames handed to the bus
    send_errors: int = 0  # frames the bus refused (python-can CanError)
    esc_status: int = 0  # ESC status frames taken
    esc_heartbeat: int = 0  # ESC heartbeat frames taken
    esc_fault_reports: int = 0  # ESC status frames with a fault bit set
    bad: dict[str, int] = {}  # frames that did not decode, by reason (CanFrameError)


class MavlinkCounts(_Counts):
    """The agent's end of its MAVLink link."""

    sent: int = 0  # messages sent, every type
    received: dict[str, int] = {}  # frames received, by signature (signed, unsigned, bad, ...)
    commands: dict[str, int] = {}  # commands by outcome: accepted, "refused: <reason>"
    texts_held: int = 0  # refusal STATUSTEXTs not sent: the same one had just gone


class ModemCounts(_Counts):
    """Acoustic frames: what the modem carried, and what the search brain made of them."""

    sent: int = 0  # frames handed to the modem (the acoustic emulator)
    received: int = 0  # frames the modem handed over
    dropped_idle: int = 0  # received while the brain was not running: never looked at
    frames_in: int = 0  # frames the brain was given
    frames_out: int = 0  # frames the brain made
    duplicates: int = 0  # frames the brain had seen already
    rejects: dict[str, int] = {}  # frames the brain refused, by reason (auth, crc, ...)


class EkfCounts(_Counts):
    rejected: dict[str, int] = {}  # measurements refused by the innovation gate, by sensor
    late_dropped: int = 0  # measured before the oldest state the filter keeps


class FailsafeCounts(_Counts):
    """One count per failsafe rule (firmware_py.failsafe): the field names are the rule
    names, as the agent's status and STATUSTEXT name them."""

    gcs_lost: int = 0
    ekf: int = 0
    esc: int = 0
    sensor: int = 0
    stall: int = 0
    sim_lost: int = 0


class AgentCounters(_Counts):
    can: CanCounts = msgspec.field(default_factory=CanCounts)
    mavlink: MavlinkCounts = msgspec.field(default_factory=MavlinkCounts)
    modem: ModemCounts = msgspec.field(default_factory=ModemCounts)
    mesh_rejected: dict[str, int] = {}  # mesh messages that did not decode, by topic name
    ekf: EkfCounts = msgspec.field(default_factory=EkfCounts)
    failsafe_tripped: FailsafeCounts = msgspec.field(default_factory=FailsafeCounts)
    failsafe_cleared: FailsafeCounts = msgspec.field(default_factory=FailsafeCounts)
    control_invalid: int = 0  # controller runs refused (a non-finite input): zero wrench
    stall_watchdog: int = 0  # rounds of disable frames the stall watchdog sent itself


def summed(a: _C, b: _C) -> _C:
    """Two blocks of counters added field by field (dicts key by key): what two processes
    of one robot counted in all."""
    out: dict[str, object] = {}
    for name in a.__struct_fields__:
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, _Counts):
            out[name] = summed(x, y)
        elif isinstance(x, dict):
            out[name] = {k: x.get(k, 0) + y.get(k, 0) for k in sorted(x.keys() | y.keys())}
        else:
            out[name] = x + y
    return type(a)(**out)


class AgentStatus(_Msg):
    t: float
    id: int
    stage: int
    loops: dict[str, LoopFigures]
    counters: AgentCounters
    position_m: Vec3 = (0.0, 0.0, 0.0)  # the EKF's estimate, for the report's EKF error
    position_sd_m: float = 0.0
    # every lock this robot has made, (sim time, its estimated position): how the launcher
    # learns of a lock that went out on no modem (a solo robot's)
    locks: tuple[tuple[float, Vec3], ...] = ()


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
    Readings,
    Truth,
    Clock,
    ClockAck,
    AcousticTx,
    AcousticRx,
    AcousticStats,
    CanFrames,
    AgentStatus,
    SimStats,
    FaultCommand,
)
