"""The ESC of one robot's four water-jets, emulated on its CAN bus (DESIGN.md §5).

Pure logic: the sim process owns the bus, hands every received frame to ``receive``,
calls ``step`` once per tick and sends what ``due`` returns. All times are sim seconds.

Behaviour, from ``protocol/thrusters.dbc``:

- A set-point is *fresh* when its alive counter differs from the previous one of that
  jet; a repeated counter is *stale*: counted and otherwise ignored, so it does not
  refresh the timeout. ``Enable = 0`` holds pump and nozzle at rest.
- ``SETPOINT_TIMEOUT_S`` (200 ms) after a jet's last fresh set-point its target goes to
  rest and its ``COMMAND_TIMEOUT`` fault bit is set; the next fresh set-point clears it.
- State: INIT for ``HOMING_S`` after start (servos homing, output at rest), then STANDBY;
  a jet is ARMED while its fresh set-points are enabled; the ESC is ARMED while any jet is.
- Thrust follows its target through a first-order lag (``motor_time_constant_s``, exact
  discretisation, so it reaches 63 % after one time constant at any tick rate). Nozzle
  angle set-points are passed through (the physics applies the servo rate limit).

Telemetry model (EscStatus at 20 Hz per jet, EscHeartbeat at 1 Hz, from start):

- rpm = ``RPM_AT_MAX`` * sqrt(T / T_max): a pump's thrust grows with the square of speed.
- current = ``IDLE_CURRENT_A`` + ``CURRENT_AT_MAX_A`` * (T / T_max)^1.5: ideal jet power
  grows with thrust^1.5 at a fixed bus voltage.
- temperature: first-order (``THERMAL_TIME_CONSTANT_S``) towards the water temperature
  plus ``TEMP_RISE_AT_MAX_C`` * (I / I_max)^2 (Joule losses).
- bus voltage = ``BATTERY_V`` - ``BATTERY_RESISTANCE_OHM`` * total current.
"""

from __future__ import annotations

import math
from collections import Counter

import can
import numpy as np

from protocol.scenario.schema import RobotModel
from protocol.thrusters import (
    CYCLE_S,
    NUM_THRUSTERS,
    SETPOINT_TIMEOUT_S,
    CanFrameError,
    EscFault,
    EscHeartbeat,
    EscState,
    EscStatus,
    FcHeartbeat,
    ThrusterSetpoint,
    decode,
    encode,
)

HOMING_S = 0.5
RPM_AT_MAX = 12000.0
IDLE_CURRENT_A = 0.1
CURRENT_AT_MAX_A = 2.5
TEMP_RISE_AT_MAX_C = 40.0
THERMAL_TIME_CONSTANT_S = 60.0
BATTERY_V = 12.6
BATTERY_RESISTANCE_OHM = 0.05
_EPS = 1e-9  # sim times are sums of ticks


def _currents(loads: list[float]) -> list[float]:
    """Each jet's current (A) at these loads (thrust over its maximum)."""
    return [IDLE_CURRENT_A + CURRENT_AT_MAX_A * load**1.5 for load in loads]


def _lag(x: float, target: float, h: float, tau: float) -> float:
    """First-order lag over ``h`` seconds, exact (so independent of the tick rate)."""
    return target + (x - target) * (math.exp(-h / tau) if tau > 0 else 0.0)


class _Schedule:
    """Due at start + k * period; never emits a burst after a long gap."""

    def __init__(self, start: float, period: float) -> None:
        self.start, self.period, self.k = start, period, 0

    def due(self, t: float) -> bool:
        if t + _EPS < self.start + self.k * self.period:
            return False
        self.k = math.floor((t - self.start) / self.period + _EPS) + 1
        return True


class EscEmulator:
    """One robot's ESC: set-points in, jet outputs and telemetry frames out."""

    def __init__(self, model: RobotModel, now: float, water_temperature_c: float = 15.0) -> None:
        self.model = model
        self.water_temperature_c = water_temperature_c
        self._homed_at = now + HOMING_S
        self.homed = False
        # Outputs (read as arrays, for the physics), in plain floats as is the rest of the
        # state: numpy's per-call overhead on four numbers was most of the ESCs' cost
        self._thrust = [0.0] * NUM_THRUSTERS
        self._yaw = [0.0] * NUM_THRUSTERS
        self._pitch = [0.0] * NUM_THRUSTERS
        # Last fresh set-point of each jet (thrust and angles already limited; 0 if disabled).
        self._cmd_thrust = [0.0] * NUM_THRUSTERS
        self._cmd_yaw = [0.0] * NUM_THRUSTERS
        self._cmd_pitch = [0.0] * NUM_THRUSTERS
        self._enabled = [False] * NUM_THRUSTERS
        self._counter: list[int | None] = [None] * NUM_THRUSTERS
        self._last_fresh: list[float | None] = [None] * NUM_THRUSTERS
        self._timed_out = [False] * NUM_THRUSTERS
        self.fault = [EscFault(0)] * NUM_THRUSTERS
        self._temperature = [water_temperature_c] * NUM_THRUSTERS
        # Counters.
        self.frames = 0
        self.fresh = 0
        self.stale = 0
        self.timeouts = 0
        self.fc_heartbeats = 0
        self.ignored = 0  # valid frames not for the ESC (another node's status or heartbeat)
        self.bad: Counter[str] = Counter()  # CanFrameError reason -> frames
        self._status = _Schedule(now, CYCLE_S[EscStatus])
        self._heartbeat = _Schedule(now, CYCLE_S[EscHeartbeat])
        self._heartbeat_counter = 0

    # ------------------------------------------------------------------ input
    def receive(self, t: float, msg: can.Message) -> None:
        """Take one frame off the bus at sim time ``t``; a bad frame is counted, never raised."""
        self.frames += 1
        try:
            rec = decode(msg)
        except CanFrameError as exc:
            self.bad[exc.reason] += 1
            return
        if isinstance(rec, FcHeartbeat):
            self.fc_heartbeats += 1
        elif not isinstance(rec, ThrusterSetpoint):
            self.ignored += 1
        elif rec.counter == self._counter[rec.thruster]:
            self.stale += 1
        else:
            self._take(t, rec)

    def _take(self, t: float, sp: ThrusterSetpoint) -> None:
        j, m = sp.thruster, self.model
        self.fresh += 1
        self._counter[j] = sp.counter
        self._last_fresh[j] = t
        if self._timed_out[j]:  # the only way the fault bit is set (flag arithmetic is slow)
            self._timed_out[j] = False
            self.fault[j] &= ~EscFault.COMMAND_TIMEOUT
        self._enabled[j] = sp.enable
        on = 1.0 if sp.enable else 0.0
        self._cmd_thrust[j] = on * min(sp.thrust_n, m.thrust_max_n)
        yaw = min(max(sp.yaw_deg, -m.nozzle_yaw_limit_deg), m.nozzle_yaw_limit_deg)
        pitch = min(max(sp.pitch_deg, -m.nozzle_pitch_limit_deg), m.nozzle_pitch_limit_deg)
        self._cmd_yaw[j] = on * math.radians(yaw)
        self._cmd_pitch[j] = on * math.radians(pitch)

    # ------------------------------------------------------------------ dynamics
    def armed(self, j: int) -> bool:
        """Whether jet ``j`` follows its set-point (homed, enabled, not timed out)."""
        return self.homed and self._enabled[j] and not self._timed_out[j]

    def step(self, t: float, dt: float) -> None:
        """Advance the outputs from sim time ``t`` to ``t + dt``.

        A timeout that falls inside the step zeroes the thrust target from that instant.
        """
        end = t + dt
        self.homed = self.homed or end + _EPS >= self._homed_at
        tau = self.model.motor_time_constant_s
        thrust = self._thrust
        for j, last in enumerate(self._last_fresh):
            x = thrust[j]
            target = self._cmd_thrust[j] if self.armed(j) else 0.0
            waiting = last is not None and not self._timed_out[j]
            deadline = last + SETPOINT_TIMEOUT_S if waiting else math.inf
            rest = dt
            if end + _EPS >= deadline:  # times out in this step: target zero from the deadline
                before = min(max(deadline - t, 0.0), dt)
                x, target, rest = _lag(x, target, before, tau), 0.0, dt - before
                self._timed_out[j] = True
                self.fault[j] |= EscFault.COMMAND_TIMEOUT
                self.timeouts += 1
            thrust[j] = _lag(x, target, rest, tau)
        live = [self.armed(j) for j in range(NUM_THRUSTERS)]
        self._yaw = [y if on else 0.0 for on, y in zip(live, self._cmd_yaw, strict=True)]
        self._pitch = [p if on else 0.0 for on, p in zip(live, self._cmd_pitch, strict=True)]
        heat = 1.0 - math.exp(-dt / THERMAL_TIME_CONSTANT_S)
        temperature = self._temperature
        for j, current in enumerate(_currents(self._load())):
            rise = TEMP_RISE_AT_MAX_C * (current / (IDLE_CURRENT_A + CURRENT_AT_MAX_A)) ** 2
            temperature[j] += (self.water_temperature_c + rise - temperature[j]) * heat

    @property
    def thrust_n(self) -> np.ndarray:
        """Each jet's thrust (N), as the pump makes it."""
        return np.array(self._thrust)

    @property
    def yaw_rad(self) -> np.ndarray:
        """Each nozzle's yaw set-point (rad; 0 for a jet not armed)."""
        return np.array(self._yaw)

    @property
    def pitch_rad(self) -> np.ndarray:
        """Each nozzle's pitch set-point (rad; 0 for a jet not armed)."""
        return np.array(self._pitch)

    @property
    def temperature_c(self) -> np.ndarray:
        """Each jet's motor temperature (C), as its EscStatus reports it."""
        return np.array(self._temperature)

    # ------------------------------------------------------------------ telemetry
    def _load(self) -> list[float]:
        top = self.model.thrust_max_n
        return [min(max(x / top, 0.0), 1.0) for x in self._thrust]

    def channel_state(self, j: int) -> EscState:
        """The state of jet ``j``, as its EscStatus reports it."""
        if not self.homed:
            return EscState.INIT
        return EscState.ARMED if self.armed(j) else EscState.STANDBY

    def state(self) -> EscState:
        """The ESC's state: INIT while homing, ARMED while any jet is, else STANDBY."""
        if not self.homed:
            return EscState.INIT
        return EscState.ARMED if any(map(self.armed, range(NUM_THRUSTERS))) else EscState.STANDBY

    def due(self, t: float) -> list[can.Message]:
        """The frames to send at sim time ``t``: EscStatus per jet at 20 Hz, EscHeartbeat 1 Hz."""
        out: list[can.Message] = []
        if self._status.due(t):
            loads = self._load()
            current = _currents(loads)
            for j, load in enumerate(loads):
                status = EscStatus(
                    thruster=j,
                    rpm=round(RPM_AT_MAX * math.sqrt(load)),
                    current_a=current[j],
                    temperature_c=self._temperature[j],
                    fault=self.fault[j],
                    state=self.channel_state(j),
                )
                out.append(encode(status))
        if self._heartbeat.due(t):
            volts = BATTERY_V - BATTERY_RESISTANCE_OHM * sum(_currents(self._load()))
            out.append(encode(EscHeartbeat(self._heartbeat_counter, self.state(), volts)))
            self._heartbeat_counter = (self._heartbeat_counter + 1) % 256
        return out

    def counters(self) -> dict[str, int]:
        """Flat counters for logs and the mission report (``bad_<reason>`` per bad frame)."""
        return {
            "frames": self.frames,
            "fresh": self.fresh,
            "stale": self.stale,
            "timeouts": self.timeouts,
            "fc_heartbeats": self.fc_heartbeats,
            "ignored": self.ignored,
            **{f"bad_{reason}": n for reason, n in sorted(self.bad.items())},
        }
