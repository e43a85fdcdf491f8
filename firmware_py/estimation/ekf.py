"""The navigation EKF: IMU strapdown prediction, depth, compass-like yaw and late acoustic fixes.

State (11), world frame NED as ``protocol.vehicle``:

    0:3  position p           3:6  velocity v           6  yaw psi
    7:10 accelerometer bias b_a (body)                  10 z-gyro bias b_g

Roll and pitch are not states: the IMU's own filter observes them well through gravity,
so they are taken from each reading. Yaw is a state because the IMU's yaw is the weak
one (magnetic, drifting): it is propagated with the gyro and corrected by the IMU's yaw
at ``yaw_rate_hz``. b_a absorbs a constant accelerometer error and slow tilt errors
(g times a tilt error leaks into horizontal acceleration); b_g keeps yaw from drifting
while yaw updates are gated out. Both are observable: b_a from depth (z) and fixes (x, y),
b_g from the yaw updates.

Prediction: each reading's specific force is rotated into the level frame by its own roll
and pitch and summed; every ``1 / predict_rate_hz`` (the agent's 50 Hz fast loop by
default) the sum is rotated by the state's yaw and integrated, a = R(roll, pitch, yaw)
(f - b_a) + g, in one filterpy predict. The noise is white per reading, so a step's
process noise is the sum over its readings (variance sigma^2 dt_i^2 on velocity).

Late fixes: a ring of (t, x, P, step inputs, updates applied) per step covers
``history_s``. A measurement taken at t is applied to the stored state nearest t, and
the stored steps and updates after it are replayed to now: the result is the estimate of
a filter that had the fix on time. Replay rather than the cheaper delayed-state (Larsen)
correction: it re-linearises the steps about the corrected yaw, which matters after a
large correction (the first fixes, a long outage), and it stays right when fixes arrive
out of order. Its cost is about 2 ms per second of delay (50 predicts and 20 depth and
yaw updates replayed), paid once per fix, at 0.2 Hz.

Every update is gated: Mahalanobis distance squared against the chi-square quantile
``gate_probability`` for the measurement's dimension. A bad message (not finite, out of
order, older than the history, from the future) is counted and ignored, never raised.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from numpy.typing import ArrayLike, NDArray
from scipy.special import chdtri

from protocol.messages import Depth, Fix, Imu
from protocol.vehicle import GRAVITY_M_S2, wrap_angle

Arr = NDArray[np.float64]

N_STATE = 11
POS, VEL, YAW, ACC_BIAS, GYRO_BIAS = slice(0, 3), slice(3, 6), 6, slice(7, 10), 10
SENSORS = ("yaw", "depth", "fix")
# After this many rejections in a row the filter, not the sensor, is presumed wrong (a
# knock or a long outage walked it off): its covariance on the measured states is widened
# to the innovation and the measurement taken, as PX4's EKF resets to a measurement. The
# compass too: a robot that turned while its IMU was silent had it refused for ever, and
# the EKF failsafe never cleared after a 3 s IMU dropout.
RESET_AFTER = {"depth": 20, "fix": 3, "yaw": 20}
_EYE = np.eye(N_STATE)
# where the IMU noise enters Q: p-p, v-v, p-v, v-p (per axis), yaw-yaw
_Q_ROWS = np.array([0, 1, 2, 3, 4, 5, 0, 1, 2, 3, 4, 5, YAW])
_Q_COLS = np.array([0, 1, 2, 3, 4, 5, 3, 4, 5, 0, 1, 2, YAW])

_H = {
    "yaw": np.eye(N_STATE)[[YAW]],
    "depth": np.eye(N_STATE)[[2]],
    "fix": np.eye(N_STATE)[POS],
}


class _Step(NamedTuple):
    """The IMU readings of one prediction step, summed (each weighted by its dt)."""

    dt: float
    force: Arr  # sum of R(roll, pitch, 0) f dt: level-frame specific force
    tilt: Arr  # sum of R(roll, pitch, 0) dt (3, 3): how b_a enters the force
    dyaw: float  # sum of the Euler yaw rate (q sin roll + r cos roll) / cos pitch, dt
    dyaw_dbias: float  # sum of cos roll / cos pitch dt: how b_g enters dyaw
    dt2: float  # sum of dt^2: white per-reading noise integrates with this


class _Update(NamedTuple):
    sensor: str
    z: Arr
    R: Arr


@dataclass(slots=True)
class _Entry:
    t: float
    x: Arr
    P: Arr
    step: _Step | None  # None: the first entry, nothing propagated into it
    updates: list[_Update] = field(default_factory=list)


def _residual(z: Arr, hx: Arr) -> Arr:
    return z - hx


def _yaw_residual(z: Arr, hx: Arr) -> Arr:
    return (z - hx + math.pi) % (2.0 * math.pi) - math.pi


_RESIDUAL = {"yaw": _yaw_residual, "depth": _residual, "fix": _residual}  # z - h(x), by sensor


def _jacobian(x: Arr, H: Arr) -> Arr:
    return H


def _hx(x: Arr, H: Arr) -> Arr:
    return H @ x


def _floats(*parts: Any) -> list[float] | None:
    """Numbers and sequences of numbers, flattened to floats; None if any is not finite."""
    try:
        out = [float(v) for p in parts for v in (p if isinstance(p, tuple | list) else (p,))]
    except (TypeError, ValueError):
        return None
    return out if all(math.isfinite(v) for v in out) else None


class _Strapdown(ExtendedKalmanFilter):
    """filterpy's EKF whose state prediction is the IMU step: predict_x sets x, F and Q,
    then filterpy's predict propagates P = F P F' + Q."""

    def __init__(self, q_accel: Arr, q_gyro: float, q_accel_bias: float, q_gyro_bias: float):
        super().__init__(N_STATE, 3)
        self._q_accel = q_accel  # (3,) per-reading acceleration variance, world axes
        self._q_gyro = q_gyro
        self._q_walk = np.diag([0.0] * 7 + [q_accel_bias] * 3 + [q_gyro_bias])  # per second

    def predict_x(self, u: _Step) -> None:
        x, dt = self.x, u.dt
        c, s = math.cos(x[YAW]), math.sin(x[YAW])
        rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        lx, ly, lz = (u.force - u.tilt @ x[ACC_BIAS]).tolist()
        dv = np.array([c * lx - s * ly, s * lx + c * ly, lz + GRAVITY_M_S2 * dt])

        new = x.copy()
        new[POS] += x[VEL] * dt + 0.5 * dt * dv
        new[VEL] += dv
        new[YAW] = wrap_angle(x[YAW] + u.dyaw - u.dyaw_dbias * x[GYRO_BIAS])
        self.x = new

        dv_d = np.empty((3, 4))  # d(dv) / d(yaw, b_a)
        dv_d[:, 0] = (-s * lx - c * ly, c * lx - s * ly, 0.0)
        dv_d[:, 1:] = -(rz @ u.tilt)
        F = _EYE.copy()
        F[0, 3] = F[1, 4] = F[2, 5] = dt
        F[POS, YAW:GYRO_BIAS] = 0.5 * dt * dv_d
        F[VEL, YAW:GYRO_BIAS] = dv_d
        F[YAW, GYRO_BIAS] = -u.dyaw_dbias
        self.F = F

        qv = self._q_accel * u.dt2  # the step's mean acceleration noise, times dt^2
        Q = self._q_walk * dt
        Q[_Q_ROWS, _Q_COLS] = np.concatenate(
            (0.25 * dt * dt * qv, qv, 0.5 * dt * qv, 0.5 * dt * qv, [self._q_gyro * u.dt2])
        )
        self.Q = Q


class NavEkf:
    """Position, velocity and yaw of one robot from its IMU, depth sensor and acoustic fixes.

    Noise figures default to the scenario's sensors (``protocol.scenario.schema.Sensors``).
    ``attitude_noise_rad`` is the IMU's roll/pitch noise: through gravity it is the largest
    horizontal acceleration error (g * 0.5 deg = 0.086 m/s^2 against 0.02 from the
    accelerometer). ``yaw_noise_rad`` is twice the IMU's 0.5 deg, since its yaw errors
    are correlated in time and the filter treats samples ``1 / yaw_rate_hz`` apart as
    independent. ``max_speed_m_s`` bounds how far the robot may have gone during an IMU
    outage (or clock jump) longer than ``max_imu_gap_s``, which restarts the time base.

    The estimate is at ``t``, the last prediction step: readings since then wait for the
    next step. Counters: ``accepted`` and ``rejected`` (by the gate) per sensor, with
    ``rejected_in_a_row``; ``invalid`` messages (not finite, out of order, from the
    future); ``late_dropped`` (measured before the history); ``restarts``.
    """

    def __init__(
        self,
        initial_position: ArrayLike,
        initial_yaw: float,
        *,
        sigma_position_m: float = 10.0,
        sigma_velocity_m_s: float = 0.5,
        sigma_yaw_rad: float = 0.5,
        sigma_accel_bias_m_s2: float = 0.05,
        sigma_gyro_bias_rad_s: float = 0.005,
        accel_noise_m_s2: float = 0.02,
        attitude_noise_rad: float = math.radians(0.5),
        gyro_noise_rad_s: float = 0.002,
        accel_bias_walk_m_s2: float = 1e-4,  # per sqrt(s)
        gyro_bias_walk_rad_s: float = 1e-5,  # per sqrt(s)
        yaw_noise_rad: float = math.radians(1.0),
        depth_noise_m: float = 0.02,
        yaw_rate_hz: float = 10.0,
        predict_rate_hz: float = 50.0,
        history_s: float = 10.0,
        gate_probability: float = 0.997,
        max_imu_gap_s: float = 1.0,
        max_speed_m_s: float = 0.5,
    ) -> None:
        horizontal = accel_noise_m_s2**2 + (GRAVITY_M_S2 * attitude_noise_rad) ** 2
        self._kf = _Strapdown(
            np.array([horizontal, horizontal, accel_noise_m_s2**2]),
            gyro_noise_rad_s**2,
            accel_bias_walk_m_s2**2,
            gyro_bias_walk_rad_s**2,
        )
        x = np.zeros(N_STATE)
        x[POS] = np.asarray(initial_position, dtype=np.float64)
        x[YAW] = wrap_angle(float(initial_yaw))
        self._kf.x = x
        self._kf.P = np.diag(
            [sigma_position_m**2] * 3
            + [sigma_velocity_m_s**2] * 3
            + [sigma_yaw_rad**2]
            + [sigma_accel_bias_m_s2**2] * 3
            + [sigma_gyro_bias_rad_s**2]
        )
        self._r = {
            "yaw": np.array([[yaw_noise_rad**2]]),
            "depth": np.array([[depth_noise_m**2]]),
        }
        self._gate = {m: float(chdtri(m, 1.0 - gate_probability)) for m in (1, 3)}
        self._step_s = 1.0 / predict_rate_hz
        self._yaw_period_s = 1.0 / yaw_rate_hz
        self._max_gap_s = max_imu_gap_s
        self._max_speed = max_speed_m_s
        self._sigma_v2 = sigma_velocity_m_s**2
        self._history: deque[_Entry] = deque(maxlen=math.ceil(history_s / self._step_s) + 1)
        self._t_imu: float | None = None
        self._t_yaw = -math.inf
        self._clear_step()

        self.accepted: dict[str, int] = dict.fromkeys(SENSORS, 0)
        self.rejected: dict[str, int] = dict.fromkeys(SENSORS, 0)  # by the innovation gate
        self.rejected_in_a_row: dict[str, int] = dict.fromkeys(SENSORS, 0)
        self.invalid: dict[str, int] = dict.fromkeys(("imu", "depth", "fix"), 0)
        self.late_dropped = 0  # measured before the oldest stored state
        self.restarts = 0  # of the time base, after an IMU gap or clock jump
        self.resets: dict[str, int] = dict.fromkeys(RESET_AFTER, 0)  # reset to a measurement

    # -- the estimate ------------------------------------------------------------------

    @property
    def t(self) -> float | None:
        """Time of the estimate (the last prediction step); None before the first IMU."""
        return self._history[-1].t if self._history else None

    @property
    def position(self) -> Arr:
        return self._kf.x[POS].copy()

    @property
    def velocity(self) -> Arr:
        return self._kf.x[VEL].copy()

    @property
    def yaw(self) -> float:
        return float(self._kf.x[YAW])

    @property
    def covariance(self) -> Arr:
        return self._kf.P.copy()

    @property
    def position_sd(self) -> Arr:
        """Per-axis standard deviation of the position (x, y, z)."""
        return np.sqrt(np.diag(self._kf.P)[POS])

    # -- inputs ------------------------------------------------------------------------

    def predict(self, imu: Imu) -> None:
        """Take one IMU reading; propagates when a step's worth of readings has come."""
        v = _floats(imu.t, imu.accel_m_s2, imu.gyro_rad_s, imu.attitude_rad)
        if v is None or len(v) != 10:
            self.invalid["imu"] += 1
            return
        t, f, (_, q, r), (roll, pitch, yaw) = v[0], v[1:4], v[4:7], v[7:10]
        if self._t_imu is None:
            self._t_imu = t
            self._history.append(_Entry(t, self._kf.x, self._kf.P, None))
            self._yaw_update(t, yaw)
            return
        dt = t - self._t_imu
        if abs(dt) > self._max_gap_s:
            self._restart(t, abs(dt))
            return
        if dt <= 0.0:
            self.invalid["imu"] += 1
            return
        self._t_imu = t
        cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
        # protocol.vehicle.rotation(roll, pitch, 0), written out: it is 10x cheaper here
        level = np.array([[cp, sp * sr, sp * cr], [0.0, cr, -sr], [-sp, cp * sr, cp * cr]])
        self._dt += dt
        self._force += (level @ f) * dt
        self._tilt += level * dt
        self._dyaw += (q * sr + r * cr) / cp * dt
        self._dyaw_dbias += cr / cp * dt
        self._dt2 += dt * dt
        if self._dt >= self._step_s - 0.5 * dt:  # the next reading would overshoot more
            step = _Step(self._dt, self._force, self._tilt, self._dyaw, self._dyaw_dbias, self._dt2)
            self._clear_step()
            self._kf.predict(step)
            self._history.append(_Entry(t, self._kf.x, self._kf.P, step))
            self._yaw_update(t, yaw)

    def update_depth(self, msg: Depth) -> None:
        v = _floats(msg.t, msg.depth_m)
        if v is None:
            self.invalid["depth"] += 1
            return
        self._measure(v[0], _Update("depth", np.array(v[1:]), self._r["depth"]))

    def update_fix(self, msg: Fix) -> None:
        """An acoustic fix, applied at its ``t_measured``."""
        v = _floats(msg.t_measured, msg.position_m, msg.sd_m)
        if v is None or len(v) != 5 or v[4] <= 0.0:
            self.invalid["fix"] += 1
            return
        self._measure(v[0], _Update("fix", np.array(v[1:4]), np.eye(3) * v[4] ** 2))

    # -- machinery ---------------------------------------------------------------------

    def _clear_step(self) -> None:
        self._dt = self._dyaw = self._dyaw_dbias = self._dt2 = 0.0
        self._force = np.zeros(3)
        self._tilt = np.zeros((3, 3))

    def _restart(self, t: float, gap: float) -> None:
        """IMU silent or its clock jumped: start again from here, no longer sure where. If it
        turned meanwhile, the compass resets the yaw (RESET_AFTER)."""
        self.restarts += 1
        P = self._kf.P.copy()
        P[POS, POS] += np.eye(3) * (self._max_speed * gap) ** 2
        P[VEL, VEL] += np.eye(3) * self._sigma_v2
        self._kf.P = P
        self._t_imu, self._t_yaw = t, -math.inf
        self._clear_step()
        self._history.clear()
        self._history.append(_Entry(t, self._kf.x, self._kf.P, None))

    def _yaw_update(self, t: float, yaw: float) -> None:
        if t - self._t_yaw >= self._yaw_period_s - 0.5 * self._step_s:
            self._t_yaw = t
            self._measure(t, _Update("yaw", np.array([yaw]), self._r["yaw"]))

    def _measure(self, t: float, upd: _Update) -> None:
        """Apply a measurement taken at t to the stored state nearest t, then replay."""
        h = self._history
        if not h:  # no IMU yet, so no time: the state stands still, apply it as it is
            self._gated(upd)
            return
        if t > h[-1].t + self._max_gap_s:
            self.invalid[upd.sensor] += 1  # from the future: a bad clock
            return
        if t < h[0].t - 0.5 * self._step_s:
            self.late_dropped += 1
            return
        entries = list(h) if t < h[-1].t - 0.5 * self._step_s else [h[-1]]
        k = bisect.bisect_left([e.t for e in entries], t)
        if k == len(entries) or (k > 0 and t - entries[k - 1].t < entries[k].t - t):
            k -= 1
        at = entries[k]
        self._kf.x, self._kf.P = at.x, at.P
        if not self._gated(upd):
            self._kf.x, self._kf.P = entries[-1].x, entries[-1].P
            return
        at.updates.append(upd)
        at.x, at.P = self._kf.x, self._kf.P
        for e in entries[k + 1 :]:
            self._kf.predict(e.step)
            for u in e.updates:
                self._apply(u)
            e.x, e.P = self._kf.x, self._kf.P

    def _gated(self, upd: _Update) -> bool:
        """Update unless the innovation fails the gate (then undo it); count either way."""
        x0, P0 = self._kf.x, self._kf.P
        try:
            self._apply(upd)
            d2 = self._kf.mahalanobis**2
        except (np.linalg.LinAlgError, ValueError):  # S singular or indefinite: P is broken
            d2 = math.inf
        s = upd.sensor
        if not d2 <= self._gate[len(upd.z)]:  # also refuses NaN
            self._kf.x, self._kf.P = x0, P0
            self.rejected[s] += 1
            self.rejected_in_a_row[s] += 1
            if self.rejected_in_a_row[s] < RESET_AFTER.get(s, math.inf) or not math.isfinite(d2):
                return False
            # the streak stands, so the health check still sees it until a normal accept
            self._reset_to(upd)
            self.accepted[s] += 1
            return True
        self.accepted[s] += 1
        self.rejected_in_a_row[s] = 0
        return True

    def _reset_to(self, upd: _Update) -> None:
        """Widen the covariance of the measured states (position and velocity on the
        measured axes, or the yaw) to the innovation, then take the measurement (it now
        passes, being expected)."""
        H = _H[upd.sensor]
        innovation = _RESIDUAL[upd.sensor](upd.z, H @ self._kf.x)
        widen = float(np.max(innovation**2)) + float(np.max(np.diag(upd.R)))
        P = self._kf.P.copy()
        for a in np.flatnonzero(H.any(axis=0)):  # the states this sensor measures
            P[a, a] += widen
            if a < 3:  # a position axis: its velocity too
                P[3 + a, 3 + a] += self._sigma_v2
        self._kf.P = P
        self._apply(upd)
        self.resets[upd.sensor] += 1

    def _apply(self, upd: _Update) -> None:
        H = _H[upd.sensor]
        residual = _RESIDUAL[upd.sensor]
        self._kf.update(upd.z, _jacobian, _hx, R=upd.R, args=(H,), hx_args=(H,), residual=residual)
        x = self._kf.x  # a new array: filterpy does not update in place
        x[YAW] = wrap_angle(x[YAW])
        self._kf.P = 0.5 * (self._kf.P + self._kf.P.T)
