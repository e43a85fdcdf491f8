"""Position, depth and heading controller: the brain's goal and the EKF estimate to a body
force and torque for the allocation.

Translation, world frame (NED, z depth down), one loop for all three axes, so depth is
held by the same loop as x and y and the speed limit bounds the 3D speed:

- position -> velocity set-point: ArduPilot's square-root controller on the distance to
  the goal (linear ``kp e`` near it, ``sqrt(2 a e)`` further out, so the robot brakes at
  a deceleration it can make and does not overshoot), along the direction to the goal,
  capped at the speed limit and never above the model's ``max_speed_m_s``;
- velocity -> force: PI on the velocity error, scaled by the mass plus added mass, plus a
  feed-forward of the drag at the set-point velocity, 1/2 rho Cd A |v_sp| v_sp, and of
  the net buoyancy. The force is capped in norm at a fraction of what the jets can give,
  so the allocation seldom saturates. Anti-windup: the integral runs only while the cap
  does not bite and the velocity error is small (it trims steady errors, not transients,
  which it would turn into overshoot), and is itself bounded. The force then goes
  through a first-order low-pass (``force_filter_s``, 0.2 s: 11 degrees of lag at the
  velocity loop's 1 rad/s) so that estimate noise does not keep the nozzles slewing.

Heading: PD on yaw with the yaw rate from the gyro (the Euler rate from the body rates);
the set-point points body +x along the horizontal direction to the goal while that is
more than ``heading_hold_radius_m`` away and holds the last one inside it (and for a goal
straight above or below). Near 180 degrees off it keeps turning the way it was, so noise
cannot flip the torque, and every nozzle, tick by tick. Roll and pitch torque are asked as
zero: the sphere rights itself, and the allocation then cancels the jets' own roll and
pitch moment. The world force goes to the body frame with the full attitude (roll and
pitch from the IMU).

Gains are chosen from the plant. The translational mass M = m + C_a rho V is 12.2 kg for
the lab robot and the force cap 3 N (of 4 N), so about 0.25 m/s^2 is available. The
velocity loop gets a 1 rad/s bandwidth (K_v = M * 1 rad/s = 12 N per m/s: a 0.25 m/s
error already asks for the cap), the integral a corner at 0.1 rad/s (well below, so it
only trims steady errors: current, buoyancy, drag model), and the position loop 0.4 rad/s
(the usual factor below the velocity loop) with a braking deceleration of 0.1 m/s^2, 40 %
of what the cap gives, drag aside, so the loop always has room to correct. The yaw loop
is a critically damped 1.5 rad/s on the rigid inertia (a sphere has no added inertia),
slow against the nozzle slew, and its torque is capped at 30 % of the jets' yaw authority
so turning never starves translation.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from protocol.scenario import ControlGains, RobotModel
from protocol.vehicle import JET_RADIUS_M, N_JETS, wrap_angle

Arr = NDArray[np.float64]
Mode = Literal["track", "stop", "surface"]


def _sqrt_controller(error: float, kp: float, accel: float) -> float:
    """Speed towards the set-point for a distance ``error`` >= 0 (ArduPilot's sqrt_controller)."""
    linear = accel / (kp * kp)  # below this distance the P term alone
    if error <= linear:
        return kp * error
    return math.sqrt(2.0 * accel * (error - linear / 2.0))


class Controller:
    """Goal tracking, ``stop()`` and ``return_to_surface()`` for one robot.

    ``stop()`` and ``return_to_surface()`` latch (as failsafes do) until ``reset()``,
    which brings the controller back to tracking with no memory.
    """

    def __init__(
        self,
        model: RobotModel,
        gains: ControlGains | None = None,
        *,
        water_density_kg_m3: float = 1025.0,
    ) -> None:
        self.model = model
        r = model.radius_m
        volume = 4.0 / 3.0 * math.pi * r**3
        self.mass_kg = model.mass_kg + model.added_mass_coefficient * water_density_kg_m3 * volume
        self.drag_k = 0.5 * water_density_kg_m3 * model.drag_coefficient * math.pi * r * r
        self.retune(gains or ControlGains())
        self.reset()

    def retune(self, g: ControlGains) -> None:
        """New gains, at once (a parameter set from the ground station): the loops keep
        their state, so the force does not jump."""
        self.gains, model = g, self.model
        self._kv = self.mass_kg * g.velocity_bandwidth_rad_s
        self._ki = self._kv * g.velocity_integral_rad_s
        self._force_max = g.force_fraction * N_JETS * model.thrust_max_n
        inertia = model.inertia_kg_m2
        self._kp_yaw = inertia * g.yaw_bandwidth_rad_s**2
        self._kd_yaw = 2.0 * g.yaw_damping_ratio * g.yaw_bandwidth_rad_s * inertia
        self._torque_max = g.yaw_torque_fraction * N_JETS * model.thrust_max_n * JET_RADIUS_M

    @property
    def mode(self) -> Mode:
        """ "track" (the goal), "stop" or "surface"."""
        return self._mode

    @property
    def velocity_setpoint(self) -> Arr:
        """The last world velocity set-point, m/s (a copy)."""
        return np.array(self._v_sp)

    @property
    def heading_setpoint(self) -> float | None:
        """The yaw held or turned to, rad (None before the first update)."""
        return self._heading

    def reset(self) -> None:
        """Back to tracking, integral and held heading cleared."""
        self._mode: Mode = "track"
        self._integral = [0.0, 0.0, 0.0]
        self._heading: float | None = None
        self._yaw_error = 0.0
        self._v_sp = [0.0, 0.0, 0.0]
        self._force: list[float] | None = None  # filtered world force
        self._surface_xy: tuple[float, float] | None = None

    def stop(self) -> None:
        """Command zero force and torque from now on (until ``reset()``)."""
        self._mode = "stop"
        self._integral = [0.0, 0.0, 0.0]
        self._v_sp = [0.0, 0.0, 0.0]
        self._force = None

    def return_to_surface(self) -> None:
        """Rise at ``rise_speed_m_s`` (slowing over the last metre or so) until the sphere
        touches the surface, holding x, y where the next update finds the robot."""
        if self._mode != "surface":
            self._mode = "surface"
            self._surface_xy = None

    def update(
        self,
        dt: float,
        goal: ArrayLike,
        speed_limit: float,
        position: ArrayLike,
        velocity: ArrayLike,
        attitude: ArrayLike,
        gyro: ArrayLike,
    ) -> tuple[Arr, Arr]:
        """Body force (N) and torque (N m) for one tick of ``dt`` s.

        ``goal``, ``position`` and ``velocity`` are world (NED, m and m/s), ``attitude`` is
        (roll, pitch, yaw) rad and ``gyro`` the body rates (p, q, r) rad/s. ``goal`` and
        ``speed_limit`` are ignored outside tracking. A non-finite input raises ValueError
        and leaves the state as it was.
        """
        # Plain floats: on 3-vectors numpy's per-call overhead is most of the cost.
        vectors = [_vec3(a) for a in (goal, position, velocity, attitude, gyro)]
        if not (dt > 0.0 and math.isfinite(dt + speed_limit)):
            raise ValueError(
                f"dt must be positive and finite, speed_limit finite: {dt}, {speed_limit}"
            )
        if any(a is None for a in vectors):
            raise ValueError("goal, position, velocity, attitude and gyro must be finite 3-vectors")
        goal_w, x, v, (roll, pitch, yaw), rates = vectors  # type: ignore[misc]
        if self._heading is None:
            self._heading = yaw
        if self._mode == "stop":
            return np.zeros(3), np.zeros(3)

        g = self.gains
        max_speed = self.model.max_speed_m_s
        if self._mode == "surface":
            if self._surface_xy is None:
                self._surface_xy = (x[0], x[1])
            # Up to the centre one radius deep: touching the surface, nothing left to push.
            depth = max(x[2] - self.model.radius_m, 0.0)
            rise = min(
                _sqrt_controller(depth, g.position_bandwidth_rad_s, g.braking_accel_m_s2),
                g.rise_speed_m_s,
                max_speed,
            )
            drift = [self._surface_xy[0] - x[0], self._surface_xy[1] - x[1], 0.0]
            v_sp = self._towards(drift, math.sqrt(max_speed**2 - rise**2))
            v_sp[2] = -rise
        else:
            error = [a - b for a, b in zip(goal_w, x, strict=True)]
            v_sp = self._towards(error, min(max(speed_limit, 0.0), max_speed))
            if math.hypot(error[0], error[1]) > g.heading_hold_radius_m:
                self._heading = math.atan2(error[1], error[0])
        self._v_sp = v_sp

        # Velocity PI with drag and buoyancy feed-forward, world frame.
        e_v = [a - b for a, b in zip(v_sp, v, strict=True)]
        drag = self.drag_k * math.hypot(*v_sp)
        feed = [drag * c for c in v_sp]
        feed[2] += self.model.net_buoyancy_n  # positive floats up: push down
        force = [self._kv * e + i + f for e, i, f in zip(e_v, self._integral, feed, strict=True)]
        norm = math.hypot(*force)
        if norm > self._force_max:
            force = [c * (self._force_max / norm) for c in force]
        elif math.hypot(*e_v) < g.integral_band_m_s:
            k = self._ki * dt
            self._integral = [i + k * e for i, e in zip(self._integral, e_v, strict=True)]
            i_norm = math.hypot(*self._integral)
            if i_norm > g.integral_limit_n:
                self._integral = [i * (g.integral_limit_n / i_norm) for i in self._integral]
        if self._force is None:
            self._force = force
        else:
            a = dt / (g.force_filter_s + dt)
            self._force = [f0 + (f1 - f0) * a for f0, f1 in zip(self._force, force, strict=True)]
        force_body = _to_body(roll, pitch, yaw, self._force)

        # Heading PD; the Euler yaw rate from the body rates.
        q, r = rates[1], rates[2]
        yaw_rate = (q * math.sin(roll) + r * math.cos(roll)) / max(math.cos(pitch), 1e-3)
        # Near 180 degrees off, keep turning the way it already was: either way is as short,
        # and letting noise pick flips the torque, and every nozzle, tick by tick.
        err = wrap_angle(self._heading - yaw)
        if abs(err) > math.pi - g.turn_hysteresis_rad and err * self._yaw_error < 0.0:
            err -= math.copysign(2.0 * math.pi, err)
        self._yaw_error = err
        tau = self._kp_yaw * err - self._kd_yaw * yaw_rate
        tau = min(max(tau, -self._torque_max), self._torque_max)
        return np.array(force_body), np.array([0.0, 0.0, tau])

    def _towards(self, error: list[float], speed_limit: float) -> list[float]:
        """Velocity set-point along ``error`` from the square-root controller, capped."""
        dist = math.hypot(*error)
        if dist == 0.0:
            return [0.0, 0.0, 0.0]
        g = self.gains
        speed = _sqrt_controller(dist, g.position_bandwidth_rad_s, g.braking_accel_m_s2)
        k = min(speed, speed_limit) / dist
        return [c * k for c in error]


def _vec3(a: ArrayLike) -> list[float] | None:
    """Three finite floats, or None for anything else."""
    try:
        vals = [float(c) for c in (a.tolist() if isinstance(a, np.ndarray) else a)]  # type: ignore[union-attr]
    except (TypeError, ValueError):
        return None
    return vals if len(vals) == 3 and all(map(math.isfinite, vals)) else None


def _to_body(roll: float, pitch: float, yaw: float, w: list[float]) -> list[float]:
    """A world vector in the body frame: protocol.vehicle.rotation(roll, pitch, yaw).T @ w,
    written out (a tenth of the numpy cost on one vector)."""
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    x, y, z = w
    return [
        cy * cp * x + sy * cp * y - sp * z,
        (cy * sp * sr - sy * cr) * x + (sy * sp * sr + cy * cr) * y + cp * sr * z,
        (cy * sp * cr + sy * sr) * x + (sy * sp * cr - cy * sr) * y + cp * cr * z,
    ]
