"""The MAVLink mapping: which common-dialect message carries what, robot to ground station.

Data plus tiny helpers; ``protocol.transport.mavlink_link`` opens the signed connections. One system
per robot (sysid = robot id, component MAV_COMP_ID_AUTOPILOT1); the ground station is
sysid 255.

Frames: the scenario frame is used unchanged as MAVLink's local NED frame: x = North,
y = East, z = Down = depth (positive down, 0 at the surface), origin at the scenario's
surface corner, so LOCAL_POSITION_NED carries scenario coordinates as they are. Yaw is 0
along +x and grows towards +y.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from enum import StrEnum
from typing import Any, NamedTuple

from pymavlink.dialects.v20 import common as mav

from protocol.acoustic import Stage

# --- Who is who, and where -------------------------------------------------------------

GCS_SYSID = 255
GCS_COMPID = mav.MAV_COMP_ID_MISSIONPLANNER
ROBOT_COMPID = mav.MAV_COMP_ID_AUTOPILOT1
ROBOT_SYSIDS = range(1, 255)
MAV_TYPE = mav.MAV_TYPE_SUBMARINE
AUTOPILOT = mav.MAV_AUTOPILOT_GENERIC

GCS_URL = "udpin:127.0.0.1:14550"
AGENT_URL = "udpout:127.0.0.1:14550"

# Default rates of the periodic telemetry each agent sends, in agent (sim) time; every one
# but HEARTBEAT may be changed with SET_MESSAGE_INTERVAL, up to TELEMETRY_FASTEST_HZ (the
# agent's telemetry task). STATUSTEXT goes on events, GPS_RAW_INT on each USBL fix.
TELEMETRY_RATES_HZ: dict[str, float] = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 1.0,
    "BATTERY_STATUS": 1.0,
    "SYSTEM_TIME": 1.0,
    "ATTITUDE": 5.0,
    "LOCAL_POSITION_NED": 5.0,
    "GLOBAL_POSITION_INT": 5.0,
    "VFR_HUD": 5.0,
    "HOME_POSITION": 0.1,
    "GPS_GLOBAL_ORIGIN": 0.1,
    "NAMED_VALUE_FLOAT": 1.0,  # each name
    "NAMED_VALUE_INT": 1.0,  # each name
}
TELEMETRY_FASTEST_HZ = 10.0
# What REQUEST_MESSAGE may ask for: the telemetry, and the robot's capabilities.
REQUESTABLE = frozenset(TELEMETRY_RATES_HZ) | {"AUTOPILOT_VERSION"}

# AUTOPILOT_VERSION.capabilities: parameters are C-cast floats (protocol/params.py); the
# mission is MISSION_INT, read only.
CAPABILITIES = (
    mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
)


def message_id(name: str) -> int:
    """The common dialect's id of message ``name``."""
    return int(getattr(mav, f"MAVLINK_MSG_ID_{name}"))


def message_name(msg_id: int) -> str | None:
    """The name of common message ``msg_id``, or None if there is none."""
    cls = mav.mavlink_map.get(int(msg_id))
    return None if cls is None else str(cls.msgname)


# --- HEARTBEAT -------------------------------------------------------------------------


# HEARTBEAT.custom_mode carries the robot's stage, the same enum its acoustic STATUS frames
# carry: IDLE 0, CRUISE 1, ALLIANCE 2, CAPTURE 3, RETURN 4, FAILSAFE 5.
CustomMode = Stage


def base_mode(armed: bool) -> int:
    """HEARTBEAT ``base_mode``: custom mode always enabled, SAFETY_ARMED while armed."""
    flags = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    return flags | mav.MAV_MODE_FLAG_SAFETY_ARMED if armed else flags


def system_status(stage: Stage, armed: bool) -> int:
    """HEARTBEAT ``system_status``: CRITICAL in failsafe, ACTIVE while armed and searching."""
    if stage == Stage.FAILSAFE:
        return mav.MAV_STATE_CRITICAL
    if armed and stage != Stage.IDLE:
        return mav.MAV_STATE_ACTIVE
    return mav.MAV_STATE_STANDBY


def heartbeat_fields(stage: Stage, armed: bool) -> dict[str, int]:
    """Keyword arguments for ``mav.heartbeat_send(**heartbeat_fields(stage, armed))``."""
    return {
        "type": MAV_TYPE,
        "autopilot": AUTOPILOT,
        "base_mode": base_mode(armed),
        "custom_mode": int(stage),
        "system_status": system_status(stage, armed),
    }


def stage_of(heartbeat: mav.MAVLink_heartbeat_message) -> Stage | None:
    """The stage a robot's HEARTBEAT reports, or None if it is not one of ours."""
    if not heartbeat.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return None
    try:
        return Stage(heartbeat.custom_mode)
    except ValueError:
        return None


def is_armed(heartbeat: mav.MAVLink_heartbeat_message) -> bool:
    """Whether a HEARTBEAT says the thrusters are armed."""
    return bool(heartbeat.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)


# --- SYS_STATUS ------------------------------------------------------------------------
# onboard_control_sensors_present and _enabled carry SENSORS_ALL; _health is HEALTH_ALL
# with the bits of a failed unit cleared.

SENSOR_IMU = mav.MAV_SYS_STATUS_SENSOR_3D_GYRO | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
SENSOR_DEPTH = mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
# The USBL fix: common has no acoustic-positioning bit, and GCSs show this one as "the fix".
SENSOR_POSITION_FIX = mav.MAV_SYS_STATUS_SENSOR_GPS
# The acoustic modem: SATCOM is common's only bit for a long-range data link.
SENSOR_MODEM = mav.MAV_SYS_STATUS_SENSOR_SATCOM
SENSOR_THRUSTERS = mav.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
SENSOR_EKF = mav.MAV_SYS_STATUS_AHRS

SENSOR_NAMES: dict[int, str] = {
    SENSOR_IMU: "imu",
    SENSOR_DEPTH: "depth",
    SENSOR_POSITION_FIX: "fix",
    SENSOR_MODEM: "modem",
    SENSOR_THRUSTERS: "thrusters",
    SENSOR_EKF: "ekf",
}
SENSORS_ALL = (
    SENSOR_IMU | SENSOR_DEPTH | SENSOR_POSITION_FIX | SENSOR_MODEM | SENSOR_THRUSTERS | SENSOR_EKF
)
HEALTH_ALL = 0xFFFFFFFF  # _health of a robot with nothing failed: absent units too


# The battery fields SYS_STATUS and BATTERY_STATUS share: a voltage in mV, UINT16_MAX
# unknown; a current in cA, -1 unknown.
UNKNOWN_U16 = 0xFFFF


def millivolts(volts: float | None) -> int:
    return UNKNOWN_U16 if volts is None else min(round(volts * 1000), UNKNOWN_U16 - 1)


def centiamps(amps: float | None) -> int:
    return -1 if amps is None else min(round(amps * 100), 0x7FFF)


def failed_sensors(sys_status: mav.MAVLink_sys_status_message) -> list[str]:
    """Names of the units a SYS_STATUS reports present and enabled but not healthy."""
    used = sys_status.onboard_control_sensors_present & sys_status.onboard_control_sensors_enabled
    health = sys_status.onboard_control_sensors_health
    return [name for bits, name in SENSOR_NAMES.items() if used & bits and health & bits != bits]


# --- NAMED_VALUE_FLOAT / NAMED_VALUE_INT -----------------------------------------------
# Names are at most 10 characters (the field is char[10]); send them as ``name.encode()``.


class NamedFloat(StrEnum):
    """NAMED_VALUE_FLOAT names."""

    FITNESS = "fitness"
    INTENSITY = "intensity"
    EKF_PSTD = "ekf_pstd"
    SPEED_SP = "speed_sp"


class NamedInt(StrEnum):
    """NAMED_VALUE_INT names."""

    ALLIANCE = "alliance"
    TARGET_N = "target_n"
    ITER = "iter"


class NamedValue(NamedTuple):
    unit: str
    meaning: str


NAMED_VALUES: dict[NamedFloat | NamedInt, NamedValue] = {
    NamedFloat.FITNESS: NamedValue(
        "signal", "Eq. 8 fitness where the robot is: measured intensity minus crash cost"
    ),
    NamedFloat.INTENSITY: NamedValue(
        "signal", "target signal intensity measured where the robot is (scenario i_min..i_max)"
    ),
    NamedFloat.EKF_PSTD: NamedValue(
        "m", "EKF position standard deviation, sqrt of the position covariance's trace"
    ),
    NamedFloat.SPEED_SP: NamedValue("m/s", "cruise speed set-point (MAV_CMD_DO_CHANGE_SPEED)"),
    NamedInt.ALLIANCE: NamedValue(
        "sysid", "robot that called the alliance this robot belongs to; 0: in none"
    ),
    NamedInt.TARGET_N: NamedValue("count", "targets this robot knows to be locked"),
    NamedInt.ITER: NamedValue("count", "ABC iterations of this robot's alliance so far"),
}

# --- Commands: COMMAND_LONG in, COMMAND_ACK out ----------------------------------------


class CommandSpec(NamedTuple):
    name: str
    params: str  # the params read; all others are sent as 0


COMMANDS: dict[int, CommandSpec] = {
    mav.MAV_CMD_COMPONENT_ARM_DISARM: CommandSpec(
        "arm/disarm the thrusters", "param1: 1 arm, 0 disarm; param2: 21196 forces it"
    ),
    mav.MAV_CMD_MISSION_START: CommandSpec("start the search", "none"),
    mav.MAV_CMD_NAV_RETURN_TO_LAUNCH: CommandSpec(
        "abort: stop searching, return to the surface", "none"
    ),
    mav.MAV_CMD_DO_CHANGE_SPEED: CommandSpec(
        "set the cruise speed",
        "param1: speed type, ignored; param2: m/s, -1 no change, -2 default; param3: ignored",
    ),
    mav.MAV_CMD_DO_SET_MODE: CommandSpec(
        "choose a stage: IDLE (stop searching, hold), CRUISE (search), RETURN (surface)",
        "param1: base mode, with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED; param2: the stage",
    ),
    mav.MAV_CMD_REQUEST_MESSAGE: CommandSpec(
        "send one message now (REQUESTABLE)", "param1: message id"
    ),
    mav.MAV_CMD_SET_MESSAGE_INTERVAL: CommandSpec(
        "change a telemetry rate",
        "param1: message id; param2: µs, -1 off, 0 default, at least 1e6 / TELEMETRY_FASTEST_HZ",
    ),
    mav.MAV_CMD_GET_MESSAGE_INTERVAL: CommandSpec(
        "answer MESSAGE_INTERVAL for a message", "param1: message id"
    ),
    mav.MAV_CMD_GET_HOME_POSITION: CommandSpec("send HOME_POSITION now", "none"),
    mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: CommandSpec(
        "send AUTOPILOT_VERSION now", "param1: 1"
    ),
}

# The stages DO_SET_MODE and SET_MODE may choose; the others follow from the search.
CHOOSABLE_STAGES = frozenset({Stage.IDLE, Stage.CRUISE, Stage.RETURN})

# Messages a robot answers with COMMAND_ACK even when their signature is missing or bad,
# so the sender learns it was refused instead of retrying into silence.
COMMAND_MESSAGES = frozenset({"COMMAND_LONG", "COMMAND_INT"})

RESULT_ACCEPTED = mav.MAV_RESULT_ACCEPTED


class Refusal(StrEnum):
    """Why a robot refused a command: the STATUSTEXT reason; REFUSAL_RESULT gives the ACK."""

    UNSIGNED = "unsigned"
    BAD_SIGNATURE = "bad signature"  # wrong key, tampered, replayed or stale timestamp
    UNSUPPORTED = "unsupported"  # not in COMMANDS (or sent as COMMAND_INT)
    BAD_PARAM = "bad param"
    NOT_NOW = "not now"  # valid, but not in this stage or state (e.g. start while disarmed)
    NOT_GCS = "not the ground station"  # signed, but by another system (a robot holds the key)
    UNKNOWN = "unknown"  # a parameter that does not exist


class Refused(NamedTuple):
    """A refusal with the limit the value broke, for the text (``0 < m/s <= 0.5``)."""

    refusal: Refusal
    limit: str = ""


REFUSAL_RESULT: dict[Refusal, int] = {
    Refusal.UNSIGNED: mav.MAV_RESULT_DENIED,
    Refusal.BAD_SIGNATURE: mav.MAV_RESULT_DENIED,
    Refusal.UNSUPPORTED: mav.MAV_RESULT_UNSUPPORTED,
    Refusal.BAD_PARAM: mav.MAV_RESULT_DENIED,
    Refusal.NOT_NOW: mav.MAV_RESULT_TEMPORARILY_REJECTED,
    Refusal.NOT_GCS: mav.MAV_RESULT_DENIED,
    Refusal.UNKNOWN: mav.MAV_RESULT_DENIED,
}

# --- STATUSTEXT events -----------------------------------------------------------------

STATUSTEXT_LEN = 50  # the text field is char[50]


class Event(StrEnum):
    """The kinds of STATUSTEXT a robot sends."""

    STAGE = "stage"
    NOTICED = "noticed"
    ALLIANCE = "alliance"
    LOCKED = "locked"
    FAILSAFE = "failsafe"
    FAILSAFE_CLEARED = "failsafe_cleared"
    REFUSED = "refused"
    PARAM_REFUSED = "param_refused"
    PARAM_SET = "param_set"


EVENT_SEVERITY: dict[Event, int] = {
    Event.STAGE: mav.MAV_SEVERITY_INFO,
    Event.NOTICED: mav.MAV_SEVERITY_NOTICE,
    Event.ALLIANCE: mav.MAV_SEVERITY_INFO,
    Event.LOCKED: mav.MAV_SEVERITY_NOTICE,
    Event.FAILSAFE: mav.MAV_SEVERITY_CRITICAL,
    Event.FAILSAFE_CLEARED: mav.MAV_SEVERITY_NOTICE,
    Event.REFUSED: mav.MAV_SEVERITY_WARNING,
    Event.PARAM_REFUSED: mav.MAV_SEVERITY_WARNING,
    Event.PARAM_SET: mav.MAV_SEVERITY_INFO,
}

_NUM = r"-?\d+\.\d"
_PATTERNS: dict[Event, re.Pattern[str]] = {
    Event.STAGE: re.compile(r"stage (?P<stage>[A-Z]+)"),
    Event.NOTICED: re.compile(rf"target noticed I=(?P<intensity>{_NUM})"),
    Event.ALLIANCE: re.compile(r"alliance (?P<members>\d+(?:,\d+)*)"),
    Event.LOCKED: re.compile(rf"target locked at (?P<x>{_NUM}),(?P<y>{_NUM}),(?P<z>{_NUM})"),
    Event.FAILSAFE: re.compile(r"failsafe (?P<name>\S+)"),
    Event.FAILSAFE_CLEARED: re.compile(r"failsafe (?P<name>\S+) cleared"),
    Event.REFUSED: re.compile(
        r"cmd (?P<command>\d+) refused: (?P<reason>[a-z ]+?)(?: \((?P<limit>[^()]*)\))?"
    ),
    Event.PARAM_REFUSED: re.compile(r"param (?P<name>[A-Z0-9_]+) refused: (?P<reason>.+)"),
    Event.PARAM_SET: re.compile(r"param (?P<name>\w+) = (?P<value>\S+)(?P<later> at start)?"),
}


class StatusText(NamedTuple):
    """Arguments for ``mav.statustext_send(st.severity, st.text.encode())``."""

    severity: int
    text: str


def _status(event: Event, text: str) -> StatusText:
    # Parsing back is the check: the ground station must be able to read every text we send.
    parsed = parse_status_text(text)
    if len(text) > STATUSTEXT_LEN or not text.isascii() or parsed is None or parsed[0] != event:
        raise ValueError(f"cannot send {event} as a STATUSTEXT: {text!r}")
    return StatusText(EVENT_SEVERITY[event], text)


def stage_text(stage: Stage) -> StatusText:
    """``stage CRUISE``: the robot entered a stage."""
    return _status(Event.STAGE, f"stage {stage.name}")


def noticed_text(intensity: float) -> StatusText:
    """``target noticed I=3.6``: the measured intensity rose above the notice level."""
    return _status(Event.NOTICED, f"target noticed I={intensity:z.1f}")


def alliance_text(members: Iterable[int]) -> StatusText:
    """``alliance 1,2,5``: the sysids of the alliance this robot joined or formed."""
    return _status(Event.ALLIANCE, "alliance " + ",".join(map(str, sorted(set(members)))))


def locked_text(position: Sequence[float]) -> StatusText:
    """``target locked at 42.0,53.0,10.0``: the robot's estimated x, y, z (m) at the lock."""
    x, y, z = position
    return _status(Event.LOCKED, f"target locked at {x:z.1f},{y:z.1f},{z:z.1f}")


def failsafe_text(name: str) -> StatusText:
    """``failsafe ekf_diverged``: the named failsafe rule fired (a name without spaces)."""
    return _status(Event.FAILSAFE, f"failsafe {name}")


def failsafe_cleared_text(name: str) -> StatusText:
    """``failsafe ekf_diverged cleared``: the named failsafe condition is over."""
    return _status(Event.FAILSAFE_CLEARED, f"failsafe {name} cleared")


def refused_text(command: int, reason: Refusal, limit: str = "") -> StatusText:
    """``cmd 300 refused: not now``, ``cmd 178 refused: bad param (0 < m/s <= 0.5)``: a
    command was refused, why, and the limit broken (cut to what the text has room for)."""
    text = f"cmd {command} refused: {reason}"
    if limit:
        text += f" ({limit[: STATUSTEXT_LEN - len(text) - 3]})"
    return _status(Event.REFUSED, text)


def param_refused_text(name: str, reason: str) -> StatusText:
    """``param SRCH_STEP_MAX refused: must be >= 6``: a PARAM_SET was refused, and why
    (a name as a GCS sent it, any byte not a word character shown as ``_``; the reason cut
    to what the text has room for)."""
    shown = "".join(c if c.isascii() and (c.isalnum() or c == "_") else "_" for c in name)
    head = f"param {shown or '_'} refused: "
    return _status(Event.PARAM_REFUSED, head + reason[: STATUSTEXT_LEN - len(head)])


def param_set_text(name: str, value: float, live: bool = True) -> StatusText:
    """``param CTL_POS_BW = 0.5``: a parameter was set (`` at start``: it takes effect when
    the agent next starts)."""
    return _status(Event.PARAM_SET, f"param {name} = {value:.6g}" + ("" if live else " at start"))


def parse_status_text(text: str) -> tuple[Event, dict[str, Any]] | None:
    """Turn a robot's STATUSTEXT back into (event, fields); None for any other text.

    Fields: STAGE ``stage`` (Stage); NOTICED ``intensity``; ALLIANCE ``members`` (tuple of
    sysids); LOCKED ``position`` (x, y, z); FAILSAFE and FAILSAFE_CLEARED ``name``;
    REFUSED ``command`` (MAV_CMD id), ``reason`` (Refusal) and ``limit``; PARAM_REFUSED ``name`` and
    ``reason`` (text); PARAM_SET ``name``, ``value`` and ``live``.
    """
    for event, pattern in _PATTERNS.items():
        m = pattern.fullmatch(text)
        if m is None:
            continue
        g = m.groupdict()
        try:
            match event:
                case Event.STAGE:
                    return event, {"stage": Stage[g["stage"]]}
                case Event.NOTICED:
                    return event, {"intensity": float(g["intensity"])}
                case Event.ALLIANCE:
                    return event, {"members": tuple(map(int, g["members"].split(",")))}
                case Event.LOCKED:
                    return event, {"position": (float(g["x"]), float(g["y"]), float(g["z"]))}
                case Event.REFUSED:
                    return event, {"command": int(g["command"]), "reason": Refusal(g["reason"]),
                                   "limit": g["limit"] or ""}  # fmt: skip
                case Event.PARAM_REFUSED:
                    return event, {"name": g["name"], "reason": g["reason"]}
                case Event.PARAM_SET:
                    live = g["later"] is None
                    return event, {"name": g["name"], "value": float(g["value"]), "live": live}
                case _:
                    return event, {"name": g["name"]}
        except (KeyError, ValueError):
            return None
    return None
