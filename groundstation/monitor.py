"""What the ground station knows about each robot, from the MAVLink frames it receives.

Pure: ``Monitor.feed(t, msg, signature)`` takes one received frame at wall time ``t`` (s)
and ``Monitor.tick(t)`` judges the links; both update the per-robot state and return the
events they logged. No I/O, no clock: the shells (``groundstation.station``) supply both.

Only frames signed with the mission key make the picture. The others are counted by
sender and signature (``untrusted``) and noted once each, but change nothing: unsigned
HEARTBEAT and STATUSTEXT frames used to put a phantom robot 99 and a fake lock in it.

Its memory does not grow with the run: a track keeps a bounded number of points
(``protocol.track``), the event log its last ``LOG_KEEP`` events (with a count of every
kind), the heartbeats their count and longest gap. The whole record is the tlog.
"""

from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mav

from protocol import mavlink as mp
from protocol.acoustic import Stage
from protocol.track import Track
from protocol.transport.mavlink_link import Signature

LINK_LOST_S = 5.0  # a robot is lost after this long without a HEARTBEAT
ACK_TIMEOUT_S = 3.0  # a command no ACK answered within this is reported (robots ACK at once)
TRACK_PERIOD_S = 0.5  # telemetry positions start kept at 2 Hz (wall time)
LOG_KEEP = 2000  # events kept for the views; the headless stream and the tlog have them all


def _enum_name(enum: str, value: int) -> str:
    entry = mav.enums[enum].get(value)
    return entry.name.removeprefix(enum + "_") if entry else str(value)


@dataclass
class LogEvent:
    """One line of the event log. ``sysid`` 0: the ground station itself."""

    t: float
    sysid: int
    kind: str  # appeared, lost, back, stage, health, signature, ack, command, or an Event
    text: str
    fields: dict[str, Any] = field(default_factory=dict)

    def as_json(self) -> dict[str, Any]:
        return {"t": round(self.t, 3), "type": "event", "id": self.sysid, "event": self.kind,
                "text": self.text, **self.fields}  # fmt: skip


@dataclass
class Target:
    """A target a robot reported: NOTICED (with intensity) or LOCKED (with position)."""

    t: float
    sysid: int
    locked: bool
    position: tuple[float, float, float] | None  # robot's estimate at the event
    intensity: float | None = None


@dataclass
class Robot:
    """Everything known about one robot (one MAVLink system)."""

    sysid: int
    first_seen: float
    last_frame: float
    last_heartbeat: float | None = None
    lost: bool = False
    stage: Stage | None = None
    armed: bool = False
    position: tuple[float, float, float] | None = None
    yaw: float | None = None
    failed: list[str] = field(default_factory=list)
    failsafes: set[str] = field(default_factory=set)
    named: dict[str, float] = field(default_factory=dict)
    signature: Signature | None = None  # of the last frame
    signatures: Counter[Signature] = field(default_factory=Counter)
    last_seq: int | None = None
    received: int = 0
    missed: int = 0  # frames the sequence numbers say never arrived
    heartbeats: int = 0
    max_heartbeat_gap: float | None = None
    # histories for the report: the stages change with what the robot does, not with time
    track: Track = field(default_factory=lambda: Track(TRACK_PERIOD_S))
    stages: list[tuple[float, Stage]] = field(default_factory=list)
    last_ack: str | None = None
    battery_v: float | None = None  # the thruster bus (SYS_STATUS), once the ESCs report it

    @property
    def depth(self) -> float | None:
        return None if self.position is None else self.position[2]

    @property
    def loss_pct(self) -> float:
        total = self.received + self.missed
        return 100.0 * self.missed / total if total else 0.0

    def heartbeat_age(self, t: float) -> float | None:
        return None if self.last_heartbeat is None else t - self.last_heartbeat

    def link_state(self) -> str:
        if self.lost:
            return "lost"
        return "up" if self.last_heartbeat is not None else "no heartbeat"

    def as_json(self, t: float) -> dict[str, Any]:
        age = self.heartbeat_age(t)
        return {
            "t": round(t, 3),
            "type": "robot",
            "id": self.sysid,
            "link": self.link_state(),
            "heartbeat_age_s": None if age is None else round(age, 2),
            "stage": self.stage.name if self.stage is not None else None,
            "armed": self.armed,
            "position": None if self.position is None else [round(v, 2) for v in self.position],
            "failed": self.failed,
            "failsafes": sorted(self.failsafes),
            "signature": self.signature.value if self.signature else None,
            "received": self.received,
            "missed": self.missed,
            "loss_pct": round(self.loss_pct, 2),
            "battery_v": self.battery_v,
        }


class Monitor:
    """Per-robot state and the event log, fed frame by frame."""

    def __init__(self, lost_after_s: float = LINK_LOST_S) -> None:
        self.lost_after_s = lost_after_s
        self.robots: dict[int, Robot] = {}
        self.targets: list[Target] = []
        self.log: deque[LogEvent] = deque(maxlen=LOG_KEEP)  # the latest, for the views
        self.counts: Counter[str] = Counter()  # every event logged, by kind
        self._new: list[LogEvent] = []  # logged by the current feed or tick
        self.untrusted: dict[int, Counter[Signature]] = {}  # sysid -> frames left out
        self.pending: dict[tuple[int, int], float] = {}  # (sysid, MAV_CMD) -> when sent

    def note(self, t: float, sysid: int, kind: str, text: str, **fields: Any) -> LogEvent:
        """Add an event to the log (also used by the shells for commands sent)."""
        ev = LogEvent(t, sysid, kind, text, fields)
        self.log.append(ev)
        self.counts[kind] += 1
        self._new.append(ev)
        return ev

    def _drain(self) -> list[LogEvent]:
        new, self._new = self._new, []
        return new

    def feed(self, t: float, msg: mav.MAVLink_message, signature: Signature) -> list[LogEvent]:
        """Take one received frame; return the events it caused."""
        sysid = msg.get_srcSystem()
        if sysid not in mp.ROBOT_SYSIDS:
            return []  # the GCS's own sysid, or a broadcast id
        self._new = []
        if signature is not Signature.SIGNED:
            self._untrusted(t, sysid, signature)
            return self._drain()
        r = self.robots.get(sysid)
        if r is None:
            r = self.robots[sysid] = Robot(sysid, t, t)
            self.note(t, sysid, "appeared", f"robot {sysid} appeared")
        r.last_frame = t
        self._count_seq(r, msg.get_seq())
        self._signature(t, r, signature)
        handler = getattr(self, "_on_" + msg.get_type().lower(), None)
        if handler is not None:
            handler(t, r, msg)
        return self._drain()

    def expect_ack(self, t: float, target: int, command: int) -> list[int]:
        """A command went to ``target`` (0: every robot not lost): wait for their ACKs;
        the robots it went to."""
        ids = [target] if target else [r.sysid for r in self.robots.values() if not r.lost]
        for sysid in ids:
            self.pending[sysid, command] = t
        return ids

    def tick(self, t: float) -> list[LogEvent]:
        """Mark robots whose last HEARTBEAT is older than ``lost_after_s`` as lost, and
        report commands no ACK answered within ``ACK_TIMEOUT_S``."""
        self._new = []
        for (sysid, command), sent in list(self.pending.items()):
            if t - sent > ACK_TIMEOUT_S:
                del self.pending[sysid, command]
                name = _enum_name("MAV_CMD", command)
                self.note(t, sysid, "no_ack", f"no ACK for {name} in {ACK_TIMEOUT_S:g} s",
                          command=command)  # fmt: skip
        for r in self.robots.values():
            age = r.heartbeat_age(t)
            if not r.lost and age is not None and age > self.lost_after_s:
                r.lost = True
                self.note(t, r.sysid, "lost", f"robot {r.sysid} lost: no heartbeat for {age:.1f} s",
                          heartbeat_age_s=round(age, 2))  # fmt: skip
        return self._drain()

    # ------------------------------------------------------------------ per frame
    @staticmethod
    def _count_seq(r: Robot, seq: int) -> None:
        if r.last_seq is not None:
            r.missed += (seq - r.last_seq - 1) % 256
        r.last_seq = seq
        r.received += 1

    def _untrusted(self, t: float, sysid: int, signature: Signature) -> None:
        counts = self.untrusted.setdefault(sysid, Counter())
        counts[signature] += 1
        r = self.robots.get(sysid)
        if r is not None:
            self._signature(t, r, signature)  # a robot we know: its frames have turned
        elif counts[signature] == 1:
            self.note(t, sysid, "untrusted", f"frames from {sysid} left out: {signature.value}",
                      signature=signature.value)  # fmt: skip

    def _signature(self, t: float, r: Robot, signature: Signature) -> None:
        r.signatures[signature] += 1
        if signature is not r.signature:
            if r.signature is not None or signature is not Signature.SIGNED:
                self.note(t, r.sysid, "signature", f"signature {signature.value}",
                          signature=signature.value)  # fmt: skip
            r.signature = signature

    def _on_heartbeat(self, t: float, r: Robot, msg: mav.MAVLink_heartbeat_message) -> None:
        if r.last_heartbeat is not None:
            r.max_heartbeat_gap = max(r.max_heartbeat_gap or 0.0, t - r.last_heartbeat)
        r.heartbeats += 1
        r.last_heartbeat = t
        if r.lost:
            r.lost = False
            self.note(t, r.sysid, "back", f"robot {r.sysid} back")
        r.armed = mp.is_armed(msg)
        stage = mp.stage_of(msg)
        if stage is not None and stage != r.stage:
            self._set_stage(t, r, stage)
            self.note(t, r.sysid, "stage", f"stage {stage.name}", stage=stage.name)

    @staticmethod
    def _set_stage(t: float, r: Robot, stage: Stage) -> None:
        r.stage = stage
        r.stages.append((t, stage))

    def _on_local_position_ned(self, t: float, r: Robot, msg: Any) -> None:
        r.position = (msg.x, msg.y, msg.z)
        r.track.add(t, r.position)

    def _on_attitude(self, t: float, r: Robot, msg: Any) -> None:
        r.yaw = msg.yaw

    def _on_sys_status(self, t: float, r: Robot, msg: mav.MAVLink_sys_status_message) -> None:
        mv = msg.voltage_battery
        r.battery_v = None if mv == 0xFFFF else round(mv / 1000, 2)
        failed = mp.failed_sensors(msg)
        if failed != r.failed:
            r.failed = failed
            text = "failed: " + ",".join(failed) if failed else "all sensors healthy"
            self.note(t, r.sysid, "health", text, failed=failed)

    def _on_named_value_float(self, t: float, r: Robot, msg: Any) -> None:
        r.named[msg.name] = msg.value

    _on_named_value_int = _on_named_value_float

    def _on_statustext(self, t: float, r: Robot, msg: Any) -> None:
        text = msg.text
        parsed = mp.parse_status_text(text)
        if parsed is None:
            self.note(t, r.sysid, "text", text, severity=msg.severity)
            return
        event, fields = parsed
        match event:
            case mp.Event.STAGE if fields["stage"] != r.stage:
                self._set_stage(t, r, fields["stage"])  # may last less than a heartbeat
            case mp.Event.FAILSAFE:
                r.failsafes.add(fields["name"])
            case mp.Event.FAILSAFE_CLEARED:
                r.failsafes.discard(fields["name"])
            case mp.Event.NOTICED:
                self.targets.append(Target(t, r.sysid, False, r.position, fields["intensity"]))
            case mp.Event.LOCKED:
                self.targets.append(Target(t, r.sysid, True, fields["position"]))
        self.note(t, r.sysid, event.value, text, **{k: _jsonable(v) for k, v in fields.items()})

    def _on_command_ack(self, t: float, r: Robot, msg: Any) -> None:
        result = _enum_name("MAV_RESULT", msg.result)
        command = _enum_name("MAV_CMD", msg.command)
        r.last_ack = f"{command} {result}"
        self.pending.pop((r.sysid, msg.command), None)
        self.note(t, r.sysid, "ack", f"{command}: {result}", command=msg.command, result=result)


def _jsonable(v: Any) -> Any:
    if isinstance(v, Stage):
        return v.name
    if isinstance(v, tuple):
        return list(v)
    return v.value if hasattr(v, "value") else v
