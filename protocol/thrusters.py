"""Typed records for the thruster CAN bus, encoded and decoded as thrusters.dbc says.

The DBC is the single source of ids, layouts, ranges and cycle times. cantools reads it at
import; each message's frames are then packed by ``protocol.can_codec`` (checked frame for
frame against cantools in the tests). This module only maps records to DBC messages (one
table) and holds both directions to the DBC ranges.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import typing
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import can
import cantools
from cantools.database.can import Message as DbcMessage
from cantools.database.can import Signal

from protocol.can_codec import OutOfRange, Packer

DBC_PATH = Path(__file__).with_name("thrusters.dbc")
NUM_THRUSTERS = 4


class EscState(enum.IntEnum):
    """State of the ESC (heartbeat) and of each of its thruster channels (status)."""

    INIT = 0
    STANDBY = 1
    ARMED = 2
    FAULT = 3


class FcState(enum.IntEnum):
    """State of the flight controller (the onboard agent)."""

    INIT = 0
    STANDBY = 1
    ARMED = 2
    FAILSAFE = 3


class EscFault(enum.IntFlag):
    """Fault bits of one thruster channel (EscStatus signal ``Fault``)."""

    COMMAND_TIMEOUT = 1 << 0
    OVER_CURRENT = 1 << 1
    OVER_TEMPERATURE = 1 << 2
    STALL = 1 << 3
    SERVO = 1 << 4
    UNDERVOLTAGE = 1 << 5


@dataclass(frozen=True)
class ThrusterSetpoint:
    """Command for one jet (FC -> ESC, 50 Hz)."""

    thruster: int
    thrust_n: float
    yaw_deg: float
    pitch_deg: float
    counter: int
    enable: bool


@dataclass(frozen=True)
class EscStatus:
    """Measured state of one jet (ESC -> FC, 20 Hz)."""

    thruster: int
    rpm: int
    current_a: float
    temperature_c: float
    fault: EscFault
    state: EscState


@dataclass(frozen=True)
class EscHeartbeat:
    """ESC liveness (1 Hz)."""

    counter: int
    state: EscState
    bus_voltage_v: float


@dataclass(frozen=True)
class FcHeartbeat:
    """Flight-controller liveness (1 Hz)."""

    counter: int
    state: FcState


Record = ThrusterSetpoint | EscStatus | EscHeartbeat | FcHeartbeat

FrameErrorReason = Literal["unknown_id", "length", "range", "extended", "remote", "error_frame"]


class CanFrameError(ValueError):
    """A received frame that is not a valid thruster-bus message; ``reason`` says why."""

    def __init__(self, reason: FrameErrorReason, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason: FrameErrorReason = reason


# Record type -> (DBC message name, {record field: signal name}). A record with a
# ``thruster`` field maps to one message per thruster, named with the index appended.
_TABLE: dict[type, tuple[str, dict[str, str]]] = {
    ThrusterSetpoint: (
        "ThrusterSetpoint",
        {
            "thrust_n": "Thrust",
            "yaw_deg": "NozzleYaw",
            "pitch_deg": "NozzlePitch",
            "counter": "Counter",
            "enable": "Enable",
        },
    ),
    EscStatus: (
        "EscStatus",
        {
            "rpm": "Rpm",
            "current_a": "Current",
            "temperature_c": "Temperature",
            "fault": "Fault",
            "state": "State",
        },
    ),
    EscHeartbeat: (
        "EscHeartbeat",
        {"counter": "Counter", "state": "State", "bus_voltage_v": "BusVoltage"},
    ),
    FcHeartbeat: ("FcHeartbeat", {"counter": "Counter", "state": "State"}),
}

_DB = cantools.database.load_file(DBC_PATH, strict=True)


_Key = tuple[type, int | None]  # (record type, thruster index or None)


def _build() -> tuple[dict[_Key, DbcMessage], dict[int, _Key]]:
    tx: dict[_Key, DbcMessage] = {}
    for cls, (name, _) in _TABLE.items():
        if "thruster" in {f.name for f in dataclasses.fields(cls)}:
            for i in range(NUM_THRUSTERS):
                tx[cls, i] = _DB.get_message_by_name(f"{name}{i}")
        else:
            tx[cls, None] = _DB.get_message_by_name(name)
    return tx, {msg.frame_id: key for key, msg in tx.items()}


_TX, _RX = _build()


@dataclass(frozen=True)
class _Layout:
    """What one message's frames need, looked up once: its record fields in the table's
    order (the record's own order, after ``thruster``), their signals, the packer (which
    converts by the type hints: float, int, bool, or the enum/flag class itself) and how a
    record is made of the values read."""

    fields: tuple[str, ...]
    signals: tuple[Signal, ...]
    packer: Packer
    make: Callable[..., Record]


def _layout(cls: type, msg: DbcMessage, thruster: int | None) -> _Layout:
    fields, names = zip(*_TABLE[cls][1].items(), strict=True)
    own = tuple(f.name for f in dataclasses.fields(cls) if f.name != "thruster")
    if own != fields:  # records are made positionally from the values in table order
        raise TypeError(f"{cls.__name__}: table order {fields} is not the record's {own}")
    hints = typing.get_type_hints(cls)
    return _Layout(
        fields,
        tuple(msg.get_signal_by_name(n) for n in names),
        Packer(msg, names, [hints[f] for f in fields]),
        cls if thruster is None else functools.partial(cls, thruster),
    )


_LAYOUT: dict[_Key, _Layout] = {key: _layout(key[0], msg, key[1]) for key, msg in _TX.items()}

SETPOINT_IDS: tuple[int, ...] = tuple(
    _TX[ThrusterSetpoint, i].frame_id for i in range(NUM_THRUSTERS)
)
STATUS_IDS: tuple[int, ...] = tuple(_TX[EscStatus, i].frame_id for i in range(NUM_THRUSTERS))
ESC_HEARTBEAT_ID: int = _TX[EscHeartbeat, None].frame_id
FC_HEARTBEAT_ID: int = _TX[FcHeartbeat, None].frame_id
# Nominal period of each record type's message(s), from the DBC's GenMsgCycleTime.
CYCLE_S: dict[type, float] = {cls: msg.cycle_time / 1000 for (cls, _), msg in _TX.items()}
# The ESC zeroes a jet this long after its last fresh set-point (DBC GenMsgTimeoutTime).
SETPOINT_TIMEOUT_S: float = (
    _TX[ThrusterSetpoint, 0].dbc.attributes["GenMsgTimeoutTime"].value / 1000
)


def encode(record: Record) -> can.Message:
    """Encode a record as a standard-id data frame; ValueError names any out-of-range signal."""
    cls = type(record)
    if cls not in _TABLE:
        raise TypeError(f"not a thruster-bus record: {cls.__name__}")
    thruster = getattr(record, "thruster", None)
    msg = _TX.get((cls, thruster))
    if msg is None:
        raise ValueError(f"thruster must be 0..{NUM_THRUSTERS - 1}, got {thruster!r}")
    layout = _LAYOUT[cls, thruster]
    try:
        data = layout.packer.write([getattr(record, field) for field in layout.fields])
    except OutOfRange as bad:
        signal = layout.signals[bad.index]
        raise ValueError(
            f"{msg.name}.{signal.name} = {bad.value!r} is outside "
            f"[{signal.minimum}, {signal.maximum}] {signal.unit or ''}".rstrip()
        ) from None
    return can.Message(arbitration_id=msg.frame_id, data=data, is_extended_id=False)


def decode(msg: can.Message) -> Record:
    """Decode a received frame; anything invalid raises CanFrameError and nothing else."""
    if msg.is_error_frame:
        raise CanFrameError("error_frame", "error frame")
    if msg.is_remote_frame:
        raise CanFrameError("remote", f"remote frame 0x{msg.arbitration_id:X}")
    if msg.is_extended_id:
        raise CanFrameError("extended", f"extended id 0x{msg.arbitration_id:08X}")
    key = _RX.get(msg.arbitration_id)
    if key is None:
        raise CanFrameError("unknown_id", f"id 0x{msg.arbitration_id:03X}")
    dbc = _TX[key]
    if len(msg.data) != dbc.length:
        raise CanFrameError("length", f"{dbc.name} is {dbc.length} bytes, got {len(msg.data)}")
    layout = _LAYOUT[key]
    try:
        values = layout.packer.read(msg.data)
    except OutOfRange as bad:
        raise CanFrameError("range", f"{dbc.name}.{layout.signals[bad.index].name} = "
                            f"{bad.value}") from None  # fmt: skip
    return layout.make(*values)
