"""The agent's MAVLink link to the ground station (DESIGN.md §5, protocol/mavlink.py).

Telemetry goes out signed as this robot (sysid = robot id, MAV_TYPE_SUBMARINE). Incoming
COMMAND_LONGs are checked (signature, sender, command set) and every one is answered with
COMMAND_ACK: a refused one with its refusal result and a STATUSTEXT saying why. The loop
and the agent's watchdog both send, so every send holds the link's lock: pymavlink's
sequence number and signing timestamp are not safe from two threads.
"""

from __future__ import annotations

import math
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence

from pymavlink.dialects.v20 import common as mav

from protocol import mavlink as mp
from protocol import messages as m
from protocol.acoustic import Stage
from protocol.geodesy import e7
from protocol.transport.mavlink_link import Frame, check_command, open_link, send_ack

# a command handler returns None to accept, or the reason it refuses
Handler = Callable[[mav.MAVLink_command_long_message], mp.Refusal | None]


class MavlinkIO:
    def __init__(self, url: str, robot_id: int, key: bytes) -> None:
        self.link = open_link(url, robot_id, mp.ROBOT_COMPID, key, sign_outgoing=True)
        # wall (monotonic) time: the ground station and its link live in real time, even
        # when the sim runs faster, so its silence is measured on the wall clock
        self.last_gcs_heartbeat: float | None = None
        self.sent: Counter[str] = Counter()
        self.commands: Counter[str] = Counter()  # accepted / refused: <reason>
        self._lock = threading.RLock()

    def close(self) -> None:
        self.link.close()

    # ---------------------------------------------------------------- telemetry out
    def _send(self, kind: str, *fields: object, **named: object) -> None:
        """Send message ``kind`` (its name in the dialect) with these fields, and count it."""
        with self._lock:
            getattr(self.link.mav, kind.lower() + "_send")(*fields, **named)
            self.sent[kind] += 1

    def heartbeat(self, stage: Stage, armed: bool) -> None:
        self._send("HEARTBEAT", **mp.heartbeat_fields(stage, armed))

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
        mv = 0xFFFF if voltage_v is None else min(round(voltage_v * 1000), 0xFFFE)
        ca = -1 if current_a is None else min(round(current_a * 100), 0x7FFF)
        self._send("SYS_STATUS", present, present, healthy, load_permille, mv, ca, -1, 0, 0, 0,
                   0, 0, 0)  # fmt: skip

    def attitude(self, t: float, rpy: Sequence[float], rates: Sequence[float]) -> None:
        self._send("ATTITUDE", _ms(t), *map(float, rpy), *map(float, rates))

    def local_position(self, t: float, pos: Sequence[float], vel: Sequence[float]) -> None:
        # the scenario frame is NED already (protocol/vehicle.py)
        self._send("LOCAL_POSITION_NED", _ms(t), *map(float, pos), *map(float, vel))

    def global_position(
        self, t: float, lla: Sequence[float], vel: Sequence[float], yaw_rad: float
    ) -> None:
        """GLOBAL_POSITION_INT: latitude, longitude, altitude (m above sea level: minus the
        depth, which is also the altitude relative to home), NED velocity, heading."""
        lat, lon, alt = lla
        vx, vy, vz = (round(v * 100) for v in vel)
        hdg = round(math.degrees(yaw_rad) * 100) % 36000
        self._send("GLOBAL_POSITION_INT", _ms(t), e7(lat), e7(lon), round(alt * 1000),
                   round(alt * 1000), vx, vy, vz, hdg)  # fmt: skip

    def gps_raw(self, t_measured: float, lla: Sequence[float], sd_m: float) -> None:
        """GPS_RAW_INT for one USBL fix: the robot's raw position sensor (a 3D fix; its sd
        as eph), stamped with when it was measured, so that log tools see a track."""
        lat, lon, alt = lla
        eph, unknown = min(round(sd_m * 100), 0xFFFE), 0xFFFF  # epv, vel, cog not measured
        t_us, fix3d = round(max(t_measured, 0.0) * 1e6), mav.GPS_FIX_TYPE_3D_FIX
        self._send("GPS_RAW_INT", t_us, fix3d, e7(lat), e7(lon), round(alt * 1000), eph,
                   unknown, unknown, unknown, 255)  # fmt: skip

    def home(self, home_lla: Sequence[float], origin_lla: Sequence[float]) -> None:
        """HOME_POSITION (where the robot was launched) and GPS_GLOBAL_ORIGIN (the world's
        corner: the origin of LOCAL_POSITION_NED)."""
        lat, lon, alt = home_lla
        self._send("HOME_POSITION", e7(lat), e7(lon), round(alt * 1000), 0.0, 0.0, 0.0,
                   [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0)  # fmt: skip
        lat, lon, alt = origin_lla
        self._send("GPS_GLOBAL_ORIGIN", e7(lat), e7(lon), round(alt * 1000))

    def named_float(self, t: float, name: mp.NamedFloat, value: float) -> None:
        self._send("NAMED_VALUE_FLOAT", _ms(t), name.value.encode(), float(value))

    def named_int(self, t: float, name: mp.NamedInt, value: int) -> None:
        self._send("NAMED_VALUE_INT", _ms(t), name.value.encode(), int(value))

    def text(self, st: mp.StatusText) -> None:
        self._send("STATUSTEXT", st.severity, st.text.encode())

    def received(self) -> Counter[str]:
        """Frames received from every system, by signature (signed, unsigned, bad, ...)."""
        out: Counter[str] = Counter()
        for counts in self.link.signature_counts.values():
            out.update({sig.value: n for sig, n in counts.items()})
        return out

    def counts(self) -> m.MavlinkCounts:
        """This link's counters, as the agent's status carries them."""
        return m.MavlinkCounts(sum(self.sent.values()), dict(self.received()), dict(self.commands))

    # ---------------------------------------------------------------- commands in
    def poll(self, handle: Handler, budget: int = 1000) -> None:
        """Read all that has arrived and answer every command. ``budget`` bounds the frames
        taken in one run: far more than a ground station sends in 0.1 s, so a run drains
        the socket (twenty a run used to leave a flood's backlog growing)."""
        for _ in range(budget):
            frame = self.link.recv(0.0)
            if frame is None:
                return
            self._take(frame, handle)

    def _take(self, frame: Frame, handle: Handler) -> None:
        msg = frame.msg
        kind = msg.get_type()
        if kind == "HEARTBEAT" and msg.get_srcSystem() == mp.GCS_SYSID and frame.trusted:
            self.last_gcs_heartbeat = time.monotonic()
        if kind not in mp.COMMAND_MESSAGES:
            return
        refusal = check_command(frame) or handle(msg)
        self.commands["accepted" if refusal is None else f"refused: {refusal.value}"] += 1
        with self._lock:
            send_ack(self.link, msg, mp.RESULT_ACCEPTED if refusal is None
                     else mp.REFUSAL_RESULT[refusal])  # fmt: skip
        if refusal is not None:
            self.text(mp.refused_text(int(getattr(msg, "command", 0)), refusal))


def _ms(t: float) -> int:
    return int(max(t, 0.0) * 1000) & 0xFFFFFFFF
