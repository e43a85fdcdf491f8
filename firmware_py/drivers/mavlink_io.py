"""The agent's MAVLink link to the ground station (DESIGN.md §5, protocol/mavlink.py).

Telemetry goes out signed as this robot (sysid = robot id, MAV_TYPE_SUBMARINE). Incoming
COMMAND_LONGs are checked (signature, sender, command set) and every one is answered with
one COMMAND_ACK: a refused one with its refusal result and a STATUSTEXT saying why, at
most one text per command and reason each ``REFUSAL_TEXT_PERIOD_S`` (a GCS that polls a
refused command must not flood the log; the ACK always goes). Other requests go to the
handler named for their message type (the agent's services). The loop and the agent's
watchdog both send, so every send holds the link's lock: pymavlink's sequence number and
signing timestamp are not safe from two threads.
"""

from __future__ import annotations

import math
import threading
import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from pymavlink.dialects.v20 import common as mav

from protocol import mavlink as mp
from protocol import messages as m
from protocol.acoustic import Stage
from protocol.geodesy import e7
from protocol.transport.mavlink_link import Frame, check_command, open_link, send_ack

# a command handler returns None to accept, or the reason it refuses
Handler = Callable[[mav.MAVLink_command_long_message], mp.Refusal | mp.Refused | None]
# a handler of any other message type it is given
Service = Callable[[Frame], None]

REFUSAL_TEXT_PERIOD_S = 5.0  # wall seconds between two texts for one refusal


class MavlinkIO:
    def __init__(self, url: str, robot_id: int, key: bytes) -> None:
        self.link = open_link(url, robot_id, mp.ROBOT_COMPID, key, sign_outgoing=True)
        # wall (monotonic) time: the ground station and its link live in real time, even
        # when the sim runs faster, so its silence is measured on the wall clock
        self.last_gcs_heartbeat: float | None = None
        self.sent: Counter[str] = Counter()
        self.commands: Counter[str] = Counter()  # accepted / refused: <reason>
        self.texts_held = 0  # refusal texts not sent: the same was sent just before
        self._texted: dict[tuple[object, str], float] = {}  # (what, reason) -> when
        self._lock = threading.RLock()

    def close(self) -> None:
        self.link.close()

    # ---------------------------------------------------------------- telemetry out
    def send(self, kind: str, *fields: object, **named: object) -> None:
        """Send message ``kind`` (its name in the dialect) with these fields, and count it."""
        with self._lock:
            getattr(self.link.mav, kind.lower() + "_send")(*fields, **named)
            self.sent[kind] += 1

    def heartbeat(self, stage: Stage, armed: bool) -> None:
        self.send("HEARTBEAT", **mp.heartbeat_fields(stage, armed))

    def sys_status(
        self,
        present: int,
        healthy: int,
        load_permille: int,
        voltage_v: float | None = None,
        current_a: float | None = None,
    ) -> None:
        """SYS_STATUS; the battery is the thruster bus: its voltage (the ESC heartbeat's)
        and the jets' current, each unknown (UINT16_MAX, -1) until the ESCs report it."""
        mv, ca = mp.millivolts(voltage_v), mp.centiamps(current_a)
        self.send("SYS_STATUS", present, present, healthy, load_permille, mv, ca, -1, 0, 0, 0,
                  0, 0, 0)  # fmt: skip

    def attitude(self, t: float, rpy: Sequence[float], rates: Sequence[float]) -> None:
        self.send("ATTITUDE", boot_ms(t), *map(float, rpy), *map(float, rates))

    def local_position(self, t: float, pos: Sequence[float], vel: Sequence[float]) -> None:
        # the scenario frame is NED already (protocol/vehicle.py)
        self.send("LOCAL_POSITION_NED", boot_ms(t), *map(float, pos), *map(float, vel))

    def global_position(
        self, t: float, lla: Sequence[float], vel: Sequence[float], yaw_rad: float
    ) -> None:
        """GLOBAL_POSITION_INT: latitude, longitude, altitude (m above sea level: minus the
        depth, which is also the altitude relative to home), NED velocity, heading."""
        lat, lon, alt = lla
        vx, vy, vz = (round(v * 100) for v in vel)
        hdg = round(math.degrees(yaw_rad) * 100) % 36000
        self.send("GLOBAL_POSITION_INT", boot_ms(t), e7(lat), e7(lon), round(alt * 1000),
                   round(alt * 1000), vx, vy, vz, hdg)  # fmt: skip

    def gps_raw(self, t_measured: float, lla: Sequence[float], sd_m: float) -> None:
        """GPS_RAW_INT for one USBL fix: the robot's raw position sensor (a 3D fix; its sd
        as eph), stamped with when it was measured, so that log tools see a track."""
        lat, lon, alt = lla
        # epv, vel, cog not measured
        eph, unknown = min(round(sd_m * 100), mp.UNKNOWN_U16 - 1), mp.UNKNOWN_U16
        t_us, fix3d = round(max(t_measured, 0.0) * 1e6), mav.GPS_FIX_TYPE_3D_FIX
        self.send("GPS_RAW_INT", t_us, fix3d, e7(lat), e7(lon), round(alt * 1000), eph,
                   unknown, unknown, unknown, 255)  # fmt: skip

    def named_float(self, t: float, name: mp.NamedFloat, value: float) -> None:
        self.send("NAMED_VALUE_FLOAT", boot_ms(t), name.value.encode(), float(value))

    def named_int(self, t: float, name: mp.NamedInt, value: int) -> None:
        self.send("NAMED_VALUE_INT", boot_ms(t), name.value.encode(), int(value))

    def text(self, st: mp.StatusText) -> None:
        self.send("STATUSTEXT", st.severity, st.text.encode())

    def refusal_text(self, what: object, reason: str, st: mp.StatusText) -> None:
        """Send ``st``, the text of a refusal, unless the same refusal of ``what`` was
        texted within REFUSAL_TEXT_PERIOD_S."""
        now, key = time.monotonic(), (what, reason)
        if now - self._texted.get(key, -math.inf) < REFUSAL_TEXT_PERIOD_S:
            self.texts_held += 1
            return
        self._texted[key] = now
        self.text(st)

    def received(self) -> Counter[str]:
        """Frames received from every system, by signature (signed, unsigned, bad, ...)."""
        out: Counter[str] = Counter()
        for counts in self.link.signature_counts.values():
            out.update({sig.value: n for sig, n in counts.items()})
        return out

    def counts(self) -> m.MavlinkCounts:
        """This link's counters, as the agent's status carries them."""
        return m.MavlinkCounts(sum(self.sent.values()), dict(self.received()), dict(self.commands),
                               self.texts_held)  # fmt: skip

    # ---------------------------------------------------------------- commands in
    def poll(
        self, handle: Handler, services: Mapping[str, Service] | None = None, budget: int = 1000
    ) -> None:
        """Read all that has arrived: answer every command (``handle``), and hand each other
        frame to the service named for its type, if any. ``budget`` bounds the frames
        taken in one run: far more than a ground station sends in 0.1 s, so a run drains
        the socket (twenty a run used to leave a flood's backlog growing)."""
        for _ in range(budget):
            frame = self.link.recv(0.0)
            if frame is None:
                return
            self._take(frame, handle, services or {})

    def _take(self, frame: Frame, handle: Handler, services: Mapping[str, Service]) -> None:
        msg = frame.msg
        kind = msg.get_type()
        if kind == "HEARTBEAT" and msg.get_srcSystem() == mp.GCS_SYSID and frame.trusted:
            self.last_gcs_heartbeat = time.monotonic()
        if kind not in mp.COMMAND_MESSAGES:
            if (service := services.get(kind)) is not None:
                service(frame)
            return
        refusal = check_command(frame) or handle(msg)
        command = int(getattr(msg, "command", 0))
        self.answer(msg, command, refusal)

    def answer(self, msg: Any, command: int, refused: mp.Refusal | mp.Refused | None) -> None:
        """COMMAND_ACK ``command`` to ``msg``'s sender, accepted or refused (with the
        refusal's text, rate-limited), and count it."""
        refusal, limit = refused if isinstance(refused, mp.Refused) else (refused, "")
        self.commands["accepted" if refusal is None else f"refused: {refusal.value}"] += 1
        result = mp.RESULT_ACCEPTED if refusal is None else mp.REFUSAL_RESULT[refusal]
        with self._lock:
            send_ack(self.link, msg, result, command)
        if refusal is not None:
            self.refusal_text(command, refusal.value, mp.refused_text(command, refusal, limit))


def boot_ms(t: float) -> int:
    """``time_boot_ms`` for agent time ``t``."""
    return int(max(t, 0.0) * 1000) & 0xFFFFFFFF
