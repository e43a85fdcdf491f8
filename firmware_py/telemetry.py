"""What the agent tells the ground station over MAVLink, and how often.

Each periodic message is a stream with an interval (``protocol.mavlink.TELEMETRY_RATES_HZ``,
in agent time) that SET_MESSAGE_INTERVAL may change, off, or back to its default, as
ArduPilot's stream rates; REQUEST_MESSAGE sends one at once. ``Streams`` is the pure
timetable; ``Telemetry`` builds each message from what the agent knows (its EKF, its
ESCs' reports, its brain) and is run by the agent's telemetry task, whose rate is the
fastest a stream may go. HEARTBEAT is not a stream: the heartbeat task sends it at 1 Hz
with the CAN FcHeartbeat, whatever is asked, since link-loss detection depends on it.

Units and frames: LOCAL_POSITION_NED is the scenario frame (NED already); global position
is the scenario frame put on the Earth at ``[world] origin_deg`` (protocol/geodesy.py),
altitude is minus the depth. SYSTEM_TIME's boot time and TIMESYNC are agent time (sim
time: in lockstep it runs faster than the wall); its Unix time is the wall clock.
The battery is the thruster bus: its voltage from the ESC heartbeat, the jets' current
from their status frames, the charge used integrated from that current.
"""

from __future__ import annotations

import math
import time
from importlib import metadata
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mav

from firmware_py.drivers.mavlink_io import MavlinkIO, boot_ms
from protocol import mavlink as mp
from protocol import thrusters
from protocol.geodesy import e7, to_geodetic

if TYPE_CHECKING:
    from firmware_py.agent import Agent

STREAMS = tuple(n for n in mp.TELEMETRY_RATES_HZ if n != "HEARTBEAT")


class IntervalError(ValueError):
    """A stream that does not exist or an interval it may not have."""


class Streams:
    """Which stream is due when: each an interval in seconds (None: off)."""

    def __init__(self, fastest_hz: float = mp.TELEMETRY_FASTEST_HZ) -> None:
        self.shortest_s = 1.0 / fastest_hz
        self.interval: dict[str, float | None] = {}
        self._next: dict[str, float] = {}
        for name in STREAMS:
            self.set(name, 0)

    def set(self, name: str, interval_us: float) -> None:
        """SET_MESSAGE_INTERVAL's rule: -1 off, 0 the default, else microseconds, at least
        the shortest the task can keep. IntervalError for anything else."""
        if name not in STREAMS:
            raise IntervalError(f"{name} is not a stream")
        if interval_us == -1:
            self.interval[name] = None
        elif interval_us == 0:
            self.interval[name] = 1.0 / mp.TELEMETRY_RATES_HZ[name]
        elif math.isfinite(interval_us) and interval_us * 1e-6 >= self.shortest_s - 1e-9:
            self.interval[name] = interval_us * 1e-6
        else:
            raise IntervalError(f"{name}: {interval_us} µs is shorter than {self.shortest_s} s")
        self._next.pop(name, None)  # due at the next look, then on its new interval

    def interval_us(self, name: str) -> int:
        """MESSAGE_INTERVAL's answer: µs, -1 off, 0 not a stream of ours."""
        if name not in STREAMS:
            return 0
        iv = self.interval[name]
        return -1 if iv is None else round(iv * 1e6)

    def due(self, t: float) -> list[str]:
        """The streams to send at ``t``, each then set to its next time on its grid."""
        out = []
        for name, iv in self.interval.items():
            if iv is None:
                continue
            nxt = self._next.get(name, t)
            if t >= nxt - 1e-9:
                out.append(name)
                # on the grid, but never a burst after a long gap
                self._next[name] = max(nxt + iv, t + iv / 2)
        return out


class Telemetry:
    """The agent's MAVLink messages: the streams, and those sent on request."""

    def __init__(self, agent: Agent, mav_io: MavlinkIO) -> None:
        self.agent, self.io = agent, mav_io
        self.streams = Streams()
        # asked for by a command, sent after its ACK: (message, what it is about)
        self.requested: list[tuple[str, str]] = []
        self.consumed_mah = 0.0
        self._last_battery_t: float | None = None
        cfg = agent.cfg
        self._home_lla = to_geodetic(cfg.origin_deg, cfg.start_position)
        self._origin_lla = to_geodetic(cfg.origin_deg, (0.0, 0.0, 0.0))

    def run(self, t: float) -> None:
        """Send what was requested, what is due at ``t``, and a GPS_RAW_INT for each new
        USBL fix."""
        for name, about in self.requested:
            if name == "MESSAGE_INTERVAL":
                msg_id = mp.message_id(about)
                self.io.send("MESSAGE_INTERVAL", msg_id, self._interval_us(about))
            else:
                self.send(name, t)
        self.requested.clear()
        for name in self.streams.due(t):
            self.send(name, t)
        fixes = self.agent.new_fixes
        while fixes:
            fix = fixes.popleft()
            lla = to_geodetic(self.agent.cfg.origin_deg, fix.position_m)
            self.io.gps_raw(fix.t_measured, lla, fix.sd_m)

    def _interval_us(self, name: str) -> int:
        if name == "HEARTBEAT":
            return round(1e6 / mp.TELEMETRY_RATES_HZ[name])
        return self.streams.interval_us(name)

    def send(self, name: str, t: float) -> None:
        """Send message ``name`` now, if it is one this robot sends (``REQUESTABLE``) and it
        has something to say (BATTERY_STATUS waits for the ESCs' first report)."""
        sender = getattr(self, "_" + name.lower(), None)
        if name in mp.REQUESTABLE and sender is not None:
            sender(t)

    # ------------------------------------------------------------------ the messages
    def _heartbeat(self, t: float) -> None:
        self.io.heartbeat(self.agent.stage, self.agent.armed)

    def _sys_status(self, t: float) -> None:
        a = self.agent
        # every bit healthy but the failed units', those of units not present too: GCSs
        # read a health bit alone (MAVProxy said "fence breach" for a fence that is none)
        healthy = mp.HEALTH_ALL
        if a.health.reason is not None:
            healthy &= ~mp.SENSOR_EKF
        if a.esc_faults:
            healthy &= ~mp.SENSOR_THRUSTERS
        fast = a.fast_task
        load = min(1000, int(1000 * fast.worst_run / fast.period))
        self.io.sys_status(mp.SENSORS_ALL, healthy, load, a.bus_voltage_v, self._current_a())

    def _current_a(self) -> float | None:
        a = self.agent
        return sum(a.jet_current_a) if a.can.esc_status else None

    def _battery_status(self, t: float) -> None:
        volts, amps = self.agent.bus_voltage_v, self._current_a()
        if volts is None:
            return
        if amps is not None and self._last_battery_t is not None:
            self.consumed_mah += amps * max(t - self._last_battery_t, 0.0) / 3.6
        self._last_battery_t = t
        cells = [mp.millivolts(volts)] + [mp.UNKNOWN_U16] * 9
        self.io.send("BATTERY_STATUS", 0, mav.MAV_BATTERY_FUNCTION_ALL,
                     mav.MAV_BATTERY_TYPE_UNKNOWN, 0x7FFF, cells, mp.centiamps(amps),
                     round(self.consumed_mah), -1, -1)  # fmt: skip

    def _system_time(self, t: float) -> None:
        self.io.send("SYSTEM_TIME", int(time.time() * 1e6), boot_ms(t))

    def _attitude(self, t: float) -> None:
        a = self.agent
        imu = a.imu
        rpy = (imu.attitude_rad[0], imu.attitude_rad[1], a.ekf.yaw) if imu else (0, 0, 0)
        self.io.attitude(t, rpy, imu.gyro_rad_s if imu else (0.0, 0.0, 0.0))

    def _local_position_ned(self, t: float) -> None:
        self.io.local_position(t, self.agent.ekf.position, self.agent.ekf.velocity)

    def _global_position_int(self, t: float) -> None:
        ekf = self.agent.ekf
        lla = to_geodetic(self.agent.cfg.origin_deg, ekf.position)
        self.io.global_position(t, lla, ekf.velocity, ekf.yaw)

    def _vfr_hud(self, t: float) -> None:
        a = self.agent
        v = a.ekf.velocity
        speed = math.hypot(v[0], v[1])  # through the water and over the ground alike:
        # the robot cannot tell the current
        heading = round(math.degrees(a.ekf.yaw)) % 360
        model = a.cfg.model
        thrust = float(sum(a.jets.thrust_n)) if a.jets is not None and a.armed else 0.0
        throttle = min(100, round(100 * thrust / (thrusters.NUM_THRUSTERS * model.thrust_max_n)))
        self.io.send("VFR_HUD", speed, speed, heading, throttle, -float(a.ekf.position[2]),
                     -float(v[2]))  # fmt: skip

    def _home_position(self, t: float) -> None:
        lat, lon, alt = self._home_lla
        self.io.send("HOME_POSITION", e7(lat), e7(lon), round(alt * 1000), 0.0, 0.0, 0.0,
                     [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0)  # fmt: skip

    def _gps_global_origin(self, t: float) -> None:
        lat, lon, alt = self._origin_lla
        self.io.send("GPS_GLOBAL_ORIGIN", e7(lat), e7(lon), round(alt * 1000))

    def _named_value_float(self, t: float) -> None:
        a, io, name = self.agent, self.io, mp.NamedFloat
        io.named_float(t, name.EKF_PSTD, a.position_sd())
        io.named_float(t, name.SPEED_SP, a.speed)
        if a.last_intensity is not None:
            io.named_float(t, name.INTENSITY, a.last_intensity)
        if (fit := a.brain.fitness_here()) is not None:
            io.named_float(t, name.FITNESS, fit)

    def _named_value_int(self, t: float) -> None:
        a, io, name = self.agent, self.io, mp.NamedInt
        io.named_int(t, name.TARGET_N, a.locked_count())
        alliance, capture = a.brain.alliance, a.brain.capture
        io.named_int(t, name.ALLIANCE, alliance.leader if alliance else 0)
        io.named_int(t, name.ITER, capture.iteration if capture else 0)

    def _autopilot_version(self, t: float) -> None:
        self.io.send("AUTOPILOT_VERSION", mp.CAPABILITIES, software_version(), 0, 0, 0,
                     [0] * 8, [0] * 8, [0] * 8, 0, 0, self.agent.id)  # fmt: skip


def software_version() -> int:
    """AUTOPILOT_VERSION.flight_sw_version: major, minor, patch and FIRMWARE_VERSION_TYPE
    in one byte each, from the installed package's version."""
    try:
        text = metadata.version("asr-swarm")
    except metadata.PackageNotFoundError:
        text = "0.0.0"
    parts = [int(p) if p.isdigit() else 0 for p in text.split(".")[:3]] + [0, 0, 0]
    major, minor, patch = (min(v, 255) for v in parts[:3])
    return major << 24 | minor << 16 | patch << 8 | mav.FIRMWARE_VERSION_TYPE_DEV
