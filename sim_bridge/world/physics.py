"""Rigid-body dynamics of every robot in the water, vectorised over the swarm.

Pure: no I/O, no clock. Robot index i is ``sc.robots[i]``. Frames as ``protocol.vehicle``:
world NED (x, y horizontal, z depth down), body FRD, attitude Z-Y-X (roll, pitch, yaw).

Model of one robot, a sphere of radius r:

- Translation, world frame: (m + m_a) dv/dt = R f_jets - net_buoyancy e_z + F_drag with
  added mass m_a = C_a rho V, V = 4/3 pi r^3, and quadratic drag
  F_drag = -1/2 rho C_d A |v_rel| v_rel, A = pi r^2, v_rel = v - current (uniform current).
- Rotation, body frame: I dw/dt = tau_jets + tau_righting - (c1 + c2 |w|) w with one scalar
  inertia I about every axis (a sphere: no gyroscopic term, w x I w = 0), the righting
  moment tau_righting = r_cg x R^T (0, 0, m g) of the centre of gravity ``CG_BELOW_M``
  below the centre, and the rotational damping of ``ROT_DAMPING_LINEAR`` (c1) and
  ``ROT_DAMPING_QUADRATIC`` (c2): a sphere sheds little torque into the water, so these
  are small figures for the jets' housings and the skin friction, not derived ones.
- Jets: thrust is the ESC's output (the ESC applies the motor lag), applied at once and
  clipped to [0, thrust_max_n]; the nozzle servos follow their set-points at
  ``nozzle_rate_deg_s`` within the angle limits. A yaw set-point is taken modulo a turn
  into (-pi, pi]; the servo itself does not wrap (from 170 to -170 degrees it turns back
  through zero). ``protocol.vehicle.wrench`` gives the body force and torque, evaluated
  again only when a command or a moving nozzle changes it.

Integrator: semi-implicit (symplectic) Euler at dt = 1 / rate_hz. Velocities first, from
the forces at the start of the step, with the drag and the rotational damping taken
implicitly in their magnitude-linearised form, u' = (u + a dt) / (1 + dt k |u| / M) for
the velocity u relative to the water (and alike for the rates), so they can never
overshoot or go unstable at any rate and keep the exact steady state (k |u| u = F).
Then positions and attitude from the new velocities. One force evaluation
a step (RK2 would cost two and gain little: the damped modes are handled implicitly and
the only oscillator, the righting pendulum, is well resolved: omega dt < 0.02 at 400 Hz
for the lab robot, and symplectic Euler keeps its energy bounded). Attitude is a unit
quaternion advanced by q' = q + dt/2 q (x) (0, w) and renormalised every step; roll,
pitch and yaw are read from it (yaw in (-pi, pi]; roll and yaw are ill-defined at pitch
+-90 degrees, which the righting moment keeps far away).

Contacts, with the world box (surface z = 0, bottom, four sides), the obstacle spheres
and the other robots. A sphere in contact is pushed back to touching, its velocity into
the contact is reversed times ``RESTITUTION`` (zero below ``RESTING_SPEED_M_S``, so a
robot resting on a wall does not jitter); tangential velocity is kept (frictionless, so
contacts apply no torque). Robots share the impulse equally (equal masses). A contact
episode starts when a sphere touches and ends when it is more than ``CONTACT_RELEASE_M``
clear, so a bounce that comes straight back is one episode; each robot counts its
episodes per kind (box, obstacle, robot). The check is an overlap test at the end of
every step, not a swept one: the constructor refuses a rate at which the fastest
possible closing motion in one step (two robots at full-thrust terminal speed plus the
current) exceeds ``MAX_STEP_FRACTION`` of a radius. A straight step of length s can then
cut a corner off a contact sphere of radius R_c undetected only by s^2 / (8 R_c): under
0.1 mm at any rate accepted (0.02 mm for the lab robot at 200 Hz). Walls are planes,
clipped whatever the step.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from protocol.scenario import Scenario
from protocol.vehicle import CG_BELOW_M, GRAVITY_M_S2, N_JETS, wrench

Arr = NDArray[np.float64]

ROT_DAMPING_LINEAR = 0.1  # N m s / rad
ROT_DAMPING_QUADRATIC = 0.05  # N m s^2 / rad^2
RESTITUTION = 0.2
RESTING_SPEED_M_S = 0.02  # normal speeds below this stop dead
CONTACT_RELEASE_M = 0.05  # a contact episode ends this far clear
MAX_STEP_FRACTION = 0.1  # of a radius: the most two robots may close in one step


def _quat_rate_matrix() -> Arr:
    """(12, 4) T with q (x) (0, w) = (q[:, None] * w[None, :]).ravel() @ T."""
    t = np.zeros((4, 3, 4))
    # q (x) (0, p, q, r), components w x y z; T[i, j, k]: coefficient of q_i w_j in k.
    for i, j, k, s in [
        (1, 0, 0, -1), (2, 1, 0, -1), (3, 2, 0, -1),
        (0, 0, 1, 1), (2, 2, 1, 1), (3, 1, 1, -1),
        (0, 1, 2, 1), (1, 2, 2, -1), (3, 0, 2, 1),
        (0, 2, 3, 1), (1, 1, 3, 1), (2, 0, 3, -1),
    ]:  # fmt: skip
        t[i, j, k] = s
    return t.reshape(12, 4)


def _quat_rotation_matrix() -> Arr:
    """(16, 9) Q with R(q).ravel() = (q[:, None] * q[None, :]).ravel() @ Q for a unit q."""
    q = np.zeros((4, 4, 3, 3))
    w, x, y, z = range(4)
    # Homogeneous (quadratic) form of the body-to-world matrix of q = (w, x, y, z).
    for a, b, r, c, s in [
        (w, w, 0, 0, 1), (x, x, 0, 0, 1), (y, y, 0, 0, -1), (z, z, 0, 0, -1),
        (w, w, 1, 1, 1), (x, x, 1, 1, -1), (y, y, 1, 1, 1), (z, z, 1, 1, -1),
        (w, w, 2, 2, 1), (x, x, 2, 2, -1), (y, y, 2, 2, -1), (z, z, 2, 2, 1),
        (x, y, 0, 1, 2), (w, z, 0, 1, -2), (x, z, 0, 2, 2), (w, y, 0, 2, 2),
        (x, y, 1, 0, 2), (w, z, 1, 0, 2), (y, z, 1, 2, 2), (w, x, 1, 2, -2),
        (x, z, 2, 0, 2), (w, y, 2, 0, -2), (y, z, 2, 1, 2), (w, x, 2, 1, 2),
    ]:  # fmt: skip
        q[a, b, r, c] = s
    return q.reshape(16, 9)


_QUAT_RATE = _quat_rate_matrix()
_QUAT_ROT = _quat_rotation_matrix()


def quaternion(roll: ArrayLike, pitch: ArrayLike, yaw: ArrayLike) -> Arr:
    """(..., 4) unit quaternions (w, x, y, z) of Z-Y-X angles, as ``vehicle.rotation``."""
    r, p, y = (np.asarray(a, dtype=np.float64) / 2 for a in (roll, pitch, yaw))
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        -1,
    )


class Physics:
    """Every robot of a scenario in the water; ``step()`` advances all by 1 / rate_hz.

    State (SI units, robot i is row i, in scenario order):
    ``position`` (N, 3) m world, ``velocity`` (N, 3) m/s world, ``rates`` (N, 3) rad/s body
    (all three writable), ``attitude`` (N, 3) rad roll/pitch/yaw, ``nozzle_yaw`` and
    ``nozzle_pitch`` (N, 4) rad actual, ``thrust`` (N, 4) N applied, ``accel`` (N, 3) m/s^2
    world acceleration over the last step (contacts included, as an accelerometer feels
    them); these are read-only views. Contact episodes: ``collisions_bounds``,
    ``collisions_obstacle``, ``collisions_robot`` (N,) and their sum ``collision_count``.
    """

    def __init__(self, sc: Scenario, rate_hz: float = 400.0) -> None:
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be positive, got {rate_hz}")
        m, w = sc.robot_model, sc.world
        n = len(sc.robots)
        self.n = n
        self.rate_hz = float(rate_hz)
        self.dt = dt = 1.0 / self.rate_hz
        self.ids: list[int] = [rb.id for rb in sc.robots]
        self._index = {rid: i for i, rid in enumerate(self.ids)}
        self._steps = 0

        r = m.radius_m
        rho = w.water_density_kg_m3
        mass = m.mass_kg + m.added_mass_coefficient * rho * (4.0 / 3.0) * math.pi * r**3
        k_drag = 0.5 * rho * m.drag_coefficient * math.pi * r**2  # F = k |v| v
        self.radius = r
        self.thrust_max = m.thrust_max_n
        self._mass, self._inertia = mass, m.inertia_kg_m2
        righting = CG_BELOW_M * m.mass_kg * GRAVITY_M_S2  # N m per rad of tilt
        current = np.asarray(w.current_m_s, dtype=np.float64)
        self._check_rate(sc, k_drag, righting, float(np.linalg.norm(current)))

        # Velocity block Y = [v; w] (N, 2, 3): translation and rotation in the same ops.
        self._y = np.zeros((n, 2, 3))
        self._v = self._y[:, 0]
        self._w = self._y[:, 1]
        self._x = np.array([rb.position_m for rb in sc.robots], dtype=np.float64)
        self._q = quaternion(0.0, 0.0, np.radians([rb.yaw_deg for rb in sc.robots]))
        self._r9 = np.empty((n, 9))  # body-to-world matrices, kept in step with _q
        self._r33 = self._r9.reshape(n, 3, 3)

        # Per-step constants, dt and the inverse inertias folded in.
        self._cur = np.zeros((2, 3))
        self._cur[0] = current
        self._has_current = bool(current.any())
        damp_q = np.array([dt * k_drag / mass, dt * ROT_DAMPING_QUADRATIC / self._inertia])
        self._damp_q2 = np.kron(np.eye(2), np.ones((3, 1))) * damp_q**2  # (6, 2) block sums
        self._damp_1 = np.array([1.0, 1.0 + dt * ROT_DAMPING_LINEAR / self._inertia])
        self._right = np.zeros((9, 3))  # tau_righting dt / I = R.ravel() @ _right
        self._right[7, 0] = -righting * dt / self._inertia  # -d m g R[2, 1]
        self._right[6, 1] = righting * dt / self._inertia  # +d m g R[2, 0]
        self._qrate = _QUAT_RATE * (dt / 2)

        # Jets: applied thrust, actual and commanded nozzle angles, cached wrench.
        self._thrust = np.zeros((n, N_JETS))
        self._noz = np.zeros((2, n, N_JETS))  # yaw, pitch (actual)
        self._noz_cmd = np.zeros((2, n, N_JETS))
        self._cmd_raw = np.zeros((n, 3, N_JETS))  # thrust, yaw, pitch as commanded
        self._cmd_ok = np.zeros((n, 3, N_JETS))  # the last applied, to undo a bad command
        self._cmd_stale = False
        self._noz_lim = np.radians([m.nozzle_yaw_limit_deg, m.nozzle_pitch_limit_deg])
        self._noz_step = math.radians(m.nozzle_rate_deg_s) * dt
        self._noz_moving = False
        self._wrench_stale = False
        self._noz_d = np.empty((2, n, N_JETS))
        self._fb = np.zeros((n, 3, 1))  # body force dt / M
        self._const = np.zeros((n, 2, 3))  # [buoyancy dt / M; jet torque dt / I]
        self._const[:, 0, 2] = -m.net_buoyancy_n * dt / mass

        # Step buffers, and views made once: building a view costs as much as a ufunc.
        self._acc = np.empty((n, 2, 3))
        self._acc_f = self._acc[:, 0, :, None]
        self._acc_t = self._acc[:, 1]
        self._sq = np.empty((n, 2, 3))
        self._sq6 = self._sq.reshape(n, 6)
        self._den = np.empty((n, 2))
        self._den3 = self._den[:, :, None]
        self._dx = np.empty((n, 3))
        self._qw = np.empty((n, 4, 3))
        self._qw12 = self._qw.reshape(n, 12)
        self._dq = np.empty((n, 4))
        self._qn = np.empty((n, 1))
        self._qsq = np.empty((n, 4))
        self._qq = np.empty((n, 4, 4))
        self._qq16 = self._qq.reshape(n, 16)
        self._q_col = self._q[:, :, None]
        self._q_row = self._q[:, None, :]
        self._w_row = self._w[:, None, :]
        self._v_prev = np.zeros((n, 3))
        self._ones4 = np.ones((4, 1))

        # Contacts. Pair table: robots then obstacles as columns, robots as rows.
        size = np.asarray(w.size_m, dtype=np.float64)
        self._lo, self._hi = r, size - r
        self._lo_near, self._hi_near = r + CONTACT_RELEASE_M, size - r - CONTACT_RELEASE_M
        self._obst_c = np.array([o.center_m for o in sc.obstacles], dtype=np.float64).reshape(-1, 3)
        obst_r = np.array([o.radius_m for o in sc.obstacles], dtype=np.float64)
        cols = n + len(obst_r)
        self._has_pairs = cols > 1
        # Points as columns (3, cols) and differences as (n, 3, cols): numpy's inner loops
        # then run along the long axis, several times faster than over x, y, z.
        self._pts = np.empty((3, cols))
        self._pts[:, n:] = self._obst_c.T
        self._reach = np.concatenate([np.full(n, 2 * r), obst_r + r])[None, :].repeat(n, 0)
        self._near2 = (self._reach + CONTACT_RELEASE_M) ** 2
        np.fill_diagonal(self._reach, -np.inf)  # a robot never touches itself
        np.fill_diagonal(self._near2, -1.0)
        self._pd = np.empty((n, 3, cols))
        self._pd2_3 = np.empty((n, 1, cols))
        self._pd2 = self._pd2_3.reshape(n, cols)
        self._ones13 = np.ones((1, 3))
        self._margin = np.full(n * (6 + cols), np.inf)  # [lo faces, hi faces, pairs]
        self._m_box = self._margin[: 6 * n]
        self._m_lo = self._margin[: 3 * n].reshape(n, 3)
        self._m_hi = self._margin[3 * n : 6 * n].reshape(n, 3)
        self._m_pair = self._margin[6 * n :].reshape(n, cols)
        self._x_col = self._x[:, :, None]
        self._pts_robots = self._pts[:, :n]
        self._x_t = self._x.T
        self.collisions_bounds = np.zeros(n, dtype=np.int64)
        self.collisions_obstacle = np.zeros(n, dtype=np.int64)
        self.collisions_robot = np.zeros(n, dtype=np.int64)
        self._touch_bounds = np.zeros(n, dtype=bool)
        self._touch_obstacle = np.zeros(n, dtype=bool)
        self._touch_robot = np.zeros(n, dtype=bool)
        self._touching = False  # any of the three

        self._attitude = np.empty((n, 3))
        self._attitude_at = -1
        self._update_rotation()
        # A scenario may place a robot at the surface or a wall (the loader allows 0 to
        # size): start it touching, in an episode that is not a collision.
        self._collide()
        for c in (self.collisions_bounds, self.collisions_obstacle, self.collisions_robot):
            c[:] = 0

    def _check_rate(self, sc: Scenario, k_drag: float, righting: float, current: float) -> None:
        m = sc.robot_model
        v_max = math.sqrt((N_JETS * m.thrust_max_n + abs(m.net_buoyancy_n)) / k_drag) + current
        closing = 2.0 * v_max * self.dt
        if closing > MAX_STEP_FRACTION * m.radius_m:
            raise ValueError(
                f"rate_hz {self.rate_hz:g} too low: robots may close {closing * 1e3:.1f} mm in "
                f"one step, more than {MAX_STEP_FRACTION:g} of a radius"
            )
        if math.sqrt(righting / m.inertia_kg_m2) * self.dt > 0.5:
            raise ValueError(f"rate_hz {self.rate_hz:g} too low for the righting pendulum")

    # ----------------------------------------------------------------- public API
    @property
    def t(self) -> float:
        """Sim time, s: whole steps times dt (no accumulated rounding)."""
        return self._steps * self.dt

    def index(self, robot_id: int) -> int:
        """Row of the robot with this id (KeyError if none)."""
        return self._index[robot_id]

    @property
    def position(self) -> Arr:
        """(N, 3) centre positions, m, world. Writable in place."""
        return self._x

    @property
    def velocity(self) -> Arr:
        """(N, 3) velocities, m/s, world. Writable in place."""
        return self._v

    @property
    def rates(self) -> Arr:
        """(N, 3) angular rates, rad/s, body. Writable in place."""
        return self._w

    @property
    def attitude(self) -> Arr:
        """(N, 3) roll, pitch, yaw in rad; yaw in (-pi, pi]. Read-only."""
        if self._attitude_at != self._steps:
            r9, a = self._r9, self._attitude
            np.arctan2(r9[:, 7], r9[:, 8], out=a[:, 0])
            np.arcsin(np.clip(-r9[:, 6], -1.0, 1.0), out=a[:, 1])
            np.arctan2(r9[:, 3], r9[:, 0], out=a[:, 2])
            a[a[:, 2] <= -math.pi, 2] = math.pi
            self._attitude_at = self._steps
        return _read_only(self._attitude)

    @property
    def nozzle_yaw(self) -> Arr:
        """(N, 4) actual nozzle yaw angles, rad. Read-only."""
        return _read_only(self._noz[0])

    @property
    def nozzle_pitch(self) -> Arr:
        """(N, 4) actual nozzle pitch angles, rad. Read-only."""
        return _read_only(self._noz[1])

    @property
    def thrust(self) -> Arr:
        """(N, 4) applied thrust per jet, N. Read-only."""
        if self._cmd_stale:
            self._apply_commands()
        return _read_only(self._thrust)

    @property
    def accel(self) -> Arr:
        """(N, 3) world acceleration over the last step, m/s^2 (new array)."""
        return (self._v - self._v_prev) * self.rate_hz

    @property
    def collision_count(self) -> NDArray[np.int64]:
        """(N,) contact episodes of every kind."""
        return self.collisions_bounds + self.collisions_obstacle + self.collisions_robot

    def command(
        self, i: int, thrust_n: ArrayLike, yaw_rad: ArrayLike, pitch_rad: ArrayLike
    ) -> None:
        """Set robot i's jets: thrust (the ESC's output, N) and nozzle set-points (rad).

        Each is one value per jet (a scalar stands for all four). Thrust is clipped to
        [0, thrust_max_n]; a yaw set-point is taken modulo a turn into (-pi, pi], then
        clipped to the yaw limit; pitch is clipped to its limit. Stored raw here and
        applied for every robot at once at the next step (or read): the bridge commands
        each robot every tick, and per-robot numpy calls would cost more than the step.
        """
        raw = self._cmd_raw[i]
        try:
            raw[0], raw[1], raw[2] = thrust_n, yaw_rad, pitch_rad
            if not math.isfinite(raw.sum()):  # a nan or inf anywhere makes the sum one
                raise ValueError(f"robot index {i}: non-finite command")
        except ValueError:
            raw[:] = self._cmd_ok[i]  # a refused command leaves the last good one
            raise
        self._cmd_stale = True

    def _apply_commands(self) -> None:
        raw, ok = self._cmd_raw, self._cmd_ok
        np.copyto(ok, raw)
        np.clip(raw[:, 0], 0.0, self.thrust_max, out=self._thrust)
        yaw = math.pi - np.mod(math.pi - raw[:, 1], 2 * math.pi)
        np.clip(yaw, -self._noz_lim[0], self._noz_lim[0], out=self._noz_cmd[0])
        np.clip(raw[:, 2], -self._noz_lim[1], self._noz_lim[1], out=self._noz_cmd[1])
        self._cmd_stale = False
        self._noz_moving = True
        self._wrench_stale = True

    def set_attitude(self, i: int, roll: float, pitch: float, yaw: float) -> None:
        """Put robot i at this attitude (rad), rates unchanged."""
        self._q[i] = quaternion(roll, pitch, yaw)
        self._update_rotation()
        self._attitude_at = -1

    def advance(self, seconds: float) -> int:
        """Run round(seconds * rate_hz) steps; returns how many."""
        steps = round(seconds * self.rate_hz)
        for _ in range(steps):
            self.step()
        return steps

    def step(self) -> None:
        """One step of dt: nozzles, velocities, then positions and attitude, then contacts."""
        if self._cmd_stale:
            self._apply_commands()
        if self._noz_moving:
            self._move_nozzles()
            self._wrench_stale = True
        if self._wrench_stale:
            self._update_wrench()
            self._wrench_stale = False
        y, acc, sq = self._y, self._acc, self._sq
        np.copyto(self._v_prev, self._v)
        # Accelerations times dt: jet force to the world, righting moment from R's last row.
        np.matmul(self._r33, self._fb, out=self._acc_f)
        np.matmul(self._r9, self._right, out=self._acc_t)
        acc += self._const
        # Implicit quadratic damping on the velocity relative to the water.
        if self._has_current:
            y -= self._cur
        np.multiply(y, y, out=sq)
        np.matmul(self._sq6, self._damp_q2, out=self._den)  # (k dt / M)^2 |v|^2, ...
        np.sqrt(self._den, out=self._den)
        self._den += self._damp_1
        y += acc
        y /= self._den3
        if self._has_current:
            y += self._cur
        # Positions and attitude from the new velocities (symplectic Euler).
        np.multiply(self._v, self.dt, out=self._dx)
        self._x += self._dx
        np.multiply(self._q_col, self._w_row, out=self._qw)
        np.matmul(self._qw12, self._qrate, out=self._dq)
        self._q += self._dq
        self._update_rotation()
        self._collide()
        self._steps += 1

    # ----------------------------------------------------------------- internals
    def _update_rotation(self) -> None:
        """Renormalise q and recompute the rotation matrices from it."""
        q = self._q
        np.multiply(q, q, out=self._qsq)
        np.matmul(self._qsq, self._ones4, out=self._qn)
        np.sqrt(self._qn, out=self._qn)
        q /= self._qn
        np.multiply(self._q_col, self._q_row, out=self._qq)
        np.matmul(self._qq16, _QUAT_ROT, out=self._r9)

    def _move_nozzles(self) -> None:
        d = self._noz_d
        np.subtract(self._noz_cmd, self._noz, out=d)
        np.clip(d, -self._noz_step, self._noz_step, out=d)
        self._noz += d
        self._noz_moving = not np.array_equal(self._noz, self._noz_cmd)

    def _update_wrench(self) -> None:
        force, torque = wrench(self._thrust, self._noz[0], self._noz[1])
        self._fb[:, :, 0] = force * (self.dt / self._mass)
        self._const[:, 1] = torque * (self.dt / self._inertia)

    def _collide(self) -> None:
        # Broad phase: one reduction over every margin to the release distance (box faces
        # in m, pairs in m^2: only the sign matters); almost every step ends here.
        if self._has_pairs:
            np.copyto(self._pts_robots, self._x_t)
            np.subtract(self._x_col, self._pts, out=self._pd)
            np.multiply(self._pd, self._pd, out=self._pd)
            np.matmul(self._ones13, self._pd, out=self._pd2_3)
            np.subtract(self._pd2, self._near2, out=self._m_pair)
        np.subtract(self._x, self._lo_near, out=self._m_lo)
        np.subtract(self._hi_near, self._x, out=self._m_hi)
        if np.minimum.reduce(self._margin) >= 0.0:
            if self._touching:
                for touch in (self._touch_bounds, self._touch_obstacle, self._touch_robot):
                    touch[:] = False
                self._touching = False
            return
        if self._has_pairs:
            if np.minimum.reduce(self._m_pair, axis=None) < 0.0:
                self._resolve_pairs()
            else:
                self._touch_obstacle[:] = False
                self._touch_robot[:] = False
        # After the pairs: a push off a robot may not leave the box.
        if np.minimum.reduce(self._m_box) < 0.0:  # a pair's push is far less than the margin
            self._resolve_bounds()
        else:
            self._touch_bounds[:] = False
        self._touching = bool(
            self._touch_bounds.any() or self._touch_obstacle.any() or self._touch_robot.any()
        )

    def _resolve_pairs(self) -> None:
        n, x, v, r = self.n, self._x, self._v, self.radius
        gap = np.sqrt(self._pd2) - self._reach  # from the positions at the end of the step
        for i, j in zip(*np.nonzero(np.triu(gap[:, :n] < 0.0, 1)), strict=True):
            d = x[i] - x[j]
            dist = math.sqrt(d @ d)
            normal = d / dist if dist > 0 else np.array([1.0, 0.0, 0.0])
            push = (2 * r - dist) / 2
            if push > 0:
                x[i] += push * normal
                x[j] -= push * normal
            vn = float((v[i] - v[j]) @ normal)  # < 0: closing
            if vn < 0:
                dv = (_bounce(-vn) - vn) / 2  # equal masses share the impulse
                v[i] += dv * normal
                v[j] -= dv * normal
        for i, k in zip(*np.nonzero(gap[:, n:] < 0.0), strict=True):
            d = x[i] - self._obst_c[k]
            dist = math.sqrt(d @ d)
            normal = d / dist if dist > 0 else np.array([0.0, 0.0, -1.0])
            x[i] = self._obst_c[k] + normal * (self._reach[0, n + k])
            vn = float(v[i] @ normal)
            if vn < 0:
                v[i] += (_bounce(-vn) - vn) * normal
        if n > 1:
            _episodes(gap[:, :n].min(axis=1), self._touch_robot, self.collisions_robot)
        if len(self._obst_c):
            _episodes(gap[:, n:].min(axis=1), self._touch_obstacle, self.collisions_obstacle)

    def _resolve_bounds(self) -> None:
        x, v = self._x, self._v
        gap = np.minimum(x - self._lo, self._hi - x).min(axis=1)
        if gap.min() < 0.0:
            inside = np.clip(x, self._lo, self._hi)
            push = inside - x  # > 0 pushed up from a low face, < 0 down from a high one
            speed = np.abs(v)
            away = np.where(speed > RESTING_SPEED_M_S, RESTITUTION * speed, 0.0)
            np.copyto(v, np.copysign(away, push), where=push * v < 0.0)
            x[:] = inside
        _episodes(gap, self._touch_bounds, self.collisions_bounds)


def _bounce(speed: float) -> float:
    """Speed away from a contact after hitting it at ``speed``."""
    return RESTITUTION * speed if speed > RESTING_SPEED_M_S else 0.0


def _episodes(gap: Arr, touching: NDArray[np.bool_], count: NDArray[np.int64]) -> None:
    """Count new contact episodes from each robot's (N,) least gap; update who is in one."""
    contact = gap <= 0.0
    count += contact & ~touching
    touching[:] = contact | (touching & (gap <= CONTACT_RELEASE_M))


def _read_only(a: Arr) -> Arr:
    view = a.view()
    view.flags.writeable = False
    return view
