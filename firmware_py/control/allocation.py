"""Thruster allocation: a wanted body wrench to the four water-jets' thrust and nozzle angles.

Method. Each jet is treated as a free 3D force vector u_i = T_i d_i in the body frame:
with nozzle yaw over +-180 degrees and pitch over +-90 every direction is reachable, and
a pump pushing one way makes the direction unique (T_i = |u_i|, yaw = atan2(u_y, u_x),
pitch = atan2(u_z, |u_xy|)). The wrench is linear in the twelve components,
[F; tau] = B u, with B from ``protocol.vehicle.jet_wrench_matrix``; the allocation is the
minimum-norm u (least sum of squared thrusts, every jet weighted alike), and the wrench
actually made is computed back from the angles, as ``protocol.vehicle.wrench`` does.

All six axes are allocated: force x, y, z and torque roll, pitch, yaw. Roll and pitch
torque are usually asked as zero, which is not "don't care": the jets sit below the
centre, so a horizontal force alone would pitch the sphere (about 4 degrees at full
thrust against its righting moment); asking zero makes the jets cancel their own roll and
pitch moment (about 10 % more thrust) and keeps the sphere level.

Saturation, by priority. The wrench is served in three levels, each the minimum-norm
solution for its own rows within the null space of the levels above (so it cannot undo
them), scaled by the largest factor in [0, 1] that keeps every jet at or under
``thrust_max`` on top of the levels before it:

1. depth force and yaw torque (F_z, tau_z): holding depth and heading matter most;
2. horizontal force (F_x, F_y);
3. roll and pitch torque (the levelling).

Each level keeps its own direction (a scaled horizontal force still points the same
way), and a level is given up only after the ones above it are fully served. Without
saturation the three add up to the exact minimum-norm solution of all six axes.

Nozzles slew at a finite rate, so the allocation keeps them where they are when that
costs nothing in the wrench, constraining a jet and letting the others make up the
difference (an active set: each pass adds constraints and solves again):

- idle: a jet asked for less than the CAN thrust resolution (``THRUST_EPS_N``) gets none
  and keeps its angles, so a zero wrench gives zero thrust and the previous angles (if
  that would leave more than dust of the wrench undone, the jets are solved again
  without idling);
- seam: the yaw servo does not wrap (from +170 to -170 degrees it turns 340 back through
  zero), so a jet whose azimuth lies less than ``SEAM_HYSTERESIS_RAD`` past +-180 from
  its side of the seam is held there, its force kept in the half-plane of that yaw; a
  yaw limit under 180 degrees is the same constraint at the limit (there a hard one);
- plumb: a jet whose horizontal part is under ``THRUST_EPS_N`` (pushing straight up or
  down; the direction left is rounding noise) keeps its previous yaw, in that yaw's
  half-plane;
- a jet held in a half-plane that would need a negative thrust along it is held
  vertical.

The seam and plumb holds are preferences: if they leave the wrench out of reach (four
nozzles held at 180 degrees have no sideways force) or make a jet saturate, the jet
furthest from its wanted yaw is let go and the solve repeats, until only the yaw limit
is left. Without a previous command the nozzles are taken to be at rest (yaw and pitch
0), where the ESC holds them while disabled.

Thrust bias at low horizontal load. A robot holding station, or diving, asks for small
horizontal forces in wandering directions (estimate noise); followed as they come, every
nozzle would keep slewing round. So the jets also push against each other, the two on
the right (+y) pushing right and the two on the left pushing left (a set of forces in
the null space of B, so the wrench is unchanged, and every nozzle 90 degrees from the
seam): ``BIAS_MAX_FRACTION`` of thrust_max, at most ``BIAS_GAIN`` times the largest
jet's share (none for no wrench), fading out as the largest horizontal share grows
through ``BIAS_FADE_FRACTION`` of thrust_max. A nozzle then stays within
asin(horizontal share / bias) of sideways, whichever way the small demand points: 20
degrees at the smallest loads, 50 at a share of three quarters of the bias (0.3 N of
horizontal force in all for the lab robot). This is the thrust biasing of
dynamic-positioning ships with azimuth thrusters; it costs little: a bias across a
vertical push adds only its square (1 % in a dive), and it is gone under a large
horizontal one.
"""

from __future__ import annotations

import functools
import math
import operator
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from protocol.thrusters import ThrusterSetpoint
from protocol.vehicle import (
    JET_AZIMUTH_RAD,
    JET_RADIUS_M,
    N_JETS,
    jet_wrench_matrix,
)

Arr = NDArray[np.float64]

SEAM_HYSTERESIS_RAD = math.radians(20.0)
# A nozzle within this of straight ahead may reach the seam either way round at about the
# same cost, and takes its jet's side of ``_SEAM_SIDE``.
SEAM_FREE_CHOICE_RAD = math.radians(30.0)
# Diagonal jets on opposite sides of the seam: pushing back (braking) the nozzles then
# slew round in mirrored pairs whose side forces and torques cancel on the way, and,
# once there, one side can turn a little towards +y and the other towards -y.
_SEAM_SIDE = (1, -1, 1, -1)
BIAS_GAIN = 3.0  # bias / largest jet share
BIAS_MAX_FRACTION = 0.1
BIAS_FADE_FRACTION = (0.1, 0.3)  # largest horizontal share where the bias fades out
# The CAN thrust resolution (1 mN): a horizontal part below it has no direction worth
# turning to, and the nozzle keeps its yaw.
THRUST_EPS_N = 1e-3
# The DBC set-point ranges and the 4-bit alive counter.
_THRUST_RANGE_N = (0.0, 10.0)
_YAW_RANGE_DEG = 180.0
_PITCH_RANGE_DEG = 90.0
_COUNTER_MODULO = 16

# Jet modes: (kind, yaw of the half-plane or of the held vertical nozzle).
_FREE, _PLANE, _VERTICAL, _IDLE = 0, 1, 2, 3
Mode = tuple[int, float]
_FREE_MODE: Mode = (_FREE, 0.0)
# Wrench rows of the priority levels: (F_z, tau_z), (F_x, F_y), (tau_x, tau_y).
_LEVELS = (np.array([2, 5]), np.array([0, 1]), np.array([3, 4]))
_SINGULAR = 1e-9  # a singular value below this (absolute: B is O(0.1..1)) is a lost axis


_B = jet_wrench_matrix()
Rows = tuple[tuple[float, ...], ...]
_B_ROWS: Rows = tuple(tuple(row) for row in _B.tolist())  # the solve's floats
_LEVEL_ROWS = tuple((int(a), int(b)) for a, b in _LEVELS)
_B_LEVELS = tuple((_B_ROWS[a], _B_ROWS[b]) for a, b in _LEVEL_ROWS)
# Torque counted as the force at the jets' radius that makes it.
_RESIDUAL_WEIGHT = np.array([1.0, 1.0, 1.0, *[1.0 / JET_RADIUS_M] * 3])
# The bias pattern: the two jets on the right pushing right, the two on the left pushing
# left; no net force or torque, and every nozzle 90 degrees from the seam and from rest.
_BIAS = np.stack([np.zeros(N_JETS), np.sign(np.sin(JET_AZIMUTH_RAD)), np.zeros(N_JETS)], 1)


@dataclass(frozen=True, eq=False)
class JetCommand:
    """Four jets' commands (index = thruster) and the wrench they make, body frame."""

    thrust_n: Arr  # (4,) in [0, thrust_max]
    yaw_rad: Arr  # (4,) nozzle yaw from body +x, within the yaw limit
    pitch_rad: Arr  # (4,) nozzle pitch in [-pi/2, pi/2], positive pushes down (+z body)
    saturated: bool  # thrust_max or the nozzle yaw limit kept the wanted wrench out of reach
    achieved_force: Arr  # (3,) N, from protocol.vehicle.wrench
    achieved_torque: Arr  # (3,) N m about the centre


def _pinv(a: Arr) -> Arr:
    """Pseudo-inverse with an absolute cut-off: numpy's relative one would invert the
    round-off left in a null space that is really empty."""
    u, s, vt = np.linalg.svd(a, full_matrices=False)
    keep = s > _SINGULAR
    return (vt[keep].T / s[keep]) @ u[:, keep].T


@functools.lru_cache(maxsize=512)
def _solver(modes: tuple[Mode, ...]) -> tuple[tuple[Rows, ...], Rows, tuple[float, ...]]:
    """Linear maps for jets in these modes, as plain floats: the solve runs on four jets'
    twelve numbers, where numpy's per-call overhead is most of the cost.

    Per level, the 12 rows of the (12, 2) map from that level's residual to the jets'
    stacked force vectors, minimum-norm within the null space of the levels above (so it
    leaves them alone); the 6 rows of (B W - I) weighted by ``_RESIDUAL_WEIGHT``, with W
    the minimum-norm map of the whole wrench (what of a wrench these modes cannot make);
    the bias (12,): its pattern projected on the null space of all six rows, a set of
    forces that makes no wrench at all.
    """
    cols = []
    for i, (kind, yaw) in enumerate(modes):
        basis = {
            _FREE: np.eye(3),
            _PLANE: np.array([[math.cos(yaw), 0.0], [math.sin(yaw), 0.0], [0.0, 1.0]]),
            _VERTICAL: np.array([[0.0], [0.0], [1.0]]),
            _IDLE: np.zeros((3, 0)),
        }[kind]
        block = np.zeros((3 * N_JETS, basis.shape[1]))
        block[3 * i : 3 * i + 3] = basis
        cols.append(block)
    n = np.hstack(cols)
    bn = _B @ n
    null = np.eye(n.shape[1])
    levels = []
    for rows in _LEVELS:
        a = bn[rows] @ null
        inv = _pinv(a)
        levels.append(_rows(n @ inv))
        null = null - inv @ a  # what is left free by this level and those above
    miss = (_B @ (n @ _pinv(bn)) - np.eye(6)) * _RESIDUAL_WEIGHT[:, None]
    bias = n @ null @ n.T @ _BIAS.ravel()
    return tuple(levels), _rows(miss), tuple(bias.tolist())


def _rows(a: Arr) -> Rows:
    return tuple(tuple(row) for row in a.tolist())


def _room(base: list[float], step: list[float], thrust_max: float) -> float:
    """Largest t in [0, 1] with every jet |base_i + t step_i| <= thrust_max (12 stacked
    components each)."""
    t, cap2 = 1.0, thrust_max * thrust_max
    for i in range(0, 3 * N_JETS, 3):
        ax, ay, az = base[i : i + 3]
        bx, by, bz = step[i : i + 3]
        bb = bx * bx + by * by + bz * bz
        if bb > 1e-18:
            ab = ax * bx + ay * by + az * bz
            aa = ax * ax + ay * ay + az * az
            # Positive root of |b|^2 t^2 + 2 a.b t + |a|^2 - T^2 = 0 (|a| <= T: it exists).
            t = min(t, (math.sqrt(max(ab * ab - bb * (aa - cap2), 0.0)) - ab) / bb)
    return max(t, 0.0)


def _side(jet: int, previous: float) -> int:
    """The side of the seam (+-1) a nozzle at yaw ``previous`` is on, or will go to."""
    if abs(previous) <= SEAM_FREE_CHOICE_RAD:
        return _SEAM_SIDE[jet]
    return 1 if previous > 0.0 else -1


def _seam(yaw: float, jet: int, previous: float | None, limit: float) -> tuple[int, float]:
    """(side, past): side 0 if the nozzle may take ``yaw``, else the side (+-1) of the yaw
    limit to hold it at; past: how far ``yaw`` lies beyond that side's limit (rad).

    Without a previous yaw the nearest limit; with one, its side's limit while ``yaw`` lies
    less than the hysteresis past it (going round instead would swing the servo through
    zero).
    """
    if previous is None:
        side, band = (1 if yaw >= 0.0 else -1), 0.0
    else:
        side, band = _side(jet, previous), SEAM_HYSTERESIS_RAD
    # Angle past this side's limit, counted on round through the seam.
    past = side * (yaw if side * yaw >= 0.0 else yaw + side * 2.0 * math.pi) - limit
    gap = math.pi - limit  # half the forbidden wedge about 180 degrees (0 at a 180 limit)
    if past <= 0.0:
        return 0, past
    if past < gap + band:
        return side, past
    if past < 2.0 * gap:
        return -side, past
    return 0, past


def _solve(
    w: list[float],
    thrust_max: float,
    limit: float,
    prev_yaw: list[float],
    soft: list[bool],
    idle: bool,
) -> tuple[list[float], list[Mode], float, dict[int, float]]:
    """Active-set priority solve. Returns the jets' stacked force vectors (12,), their
    modes, the least level scale, and {jet: angle from its wanted yaw} for the jets held by
    a preference alone (seam hysteresis or plumb); ``soft[i]`` allows those for jet i,
    ``idle`` allows idling."""
    idle2 = THRUST_EPS_N**2 if idle else -1.0
    modes = [_FREE_MODE] * N_JETS
    held: dict[int, float] = {}
    jets = range(0, 3 * N_JETS, 3)
    for _ in range(3 * N_JETS + 1):
        levels, _, bias = _solver(tuple(modes))
        u = [0.0] * (3 * N_JETS)
        scale = 1.0
        for g, (r0, r1), (b0, b1) in zip(levels, _LEVEL_ROWS, _B_LEVELS, strict=True):
            e0 = w[r0] - sum(map(operator.mul, b0, u))
            e1 = w[r1] - sum(map(operator.mul, b1, u))
            step = [g0 * e0 + g1 * e1 for g0, g1 in g]
            a = _room(u, step, thrust_max)
            scale = min(scale, a)
            u = [x + a * dx for x, dx in zip(u, step, strict=True)]
        sq = [x * x for x in u]
        demand = math.sqrt(max(sq[i] + sq[i + 1] + sq[i + 2] for i in jets)) / thrust_max
        sideways = math.sqrt(max(sq[i] + sq[i + 1] for i in jets)) / thrust_max
        lo, hi = BIAS_FADE_FRACTION
        fade = BIAS_MAX_FRACTION * max(0.0, (hi - sideways) / (hi - lo))
        beta = thrust_max * min(BIAS_GAIN * demand, BIAS_MAX_FRACTION, fade)
        if beta > 0.0:
            push = [beta * b for b in bias]
            a = _room(u, push, thrust_max)
            u = [x + a * dx for x, dx in zip(u, push, strict=True)]
        new = list(modes)
        for i, (kind, plane_yaw) in enumerate(modes):
            if kind == _IDLE:
                continue
            ux, uy, uz = u[3 * i : 3 * i + 3]
            total2 = ux * ux + uy * uy + uz * uz
            if total2 < idle2:
                new[i] = (_IDLE, 0.0)
            elif kind == _PLANE:
                if ux * math.cos(plane_yaw) + uy * math.sin(plane_yaw) < -1e-12:
                    new[i] = (_VERTICAL, plane_yaw)
            elif kind == _FREE:
                horizontal = math.hypot(ux, uy)
                if horizontal < THRUST_EPS_N and soft[i]:
                    new[i], held[i] = (_PLANE, prev_yaw[i]), 0.0  # let go last
                    continue
                yaw = math.atan2(uy, ux)
                prev = prev_yaw[i] if soft[i] else None
                side, past = _seam(yaw, i, prev, limit)
                if side:
                    new[i] = (_PLANE, side * limit)
                    if prev is not None and _seam(yaw, i, None, limit)[0] != side:
                        held[i] = past
        if new == modes:
            break
        modes = new
    return u, modes, scale, held


def _reachable(w: list[float], modes: list[Mode]) -> bool:
    """Whether jets in these modes can make the wrench (thrust aside), but for less than
    the CAN thrust resolution: a sub-mN horizontal part held to a nozzle's plane leaves
    dust like that, not worth a nozzle swinging round."""
    miss = _solver(tuple(modes))[1]
    return sum(sum(map(operator.mul, row, w)) ** 2 for row in miss) <= THRUST_EPS_N**2


def allocate(
    force_body: ArrayLike,
    torque_body: ArrayLike,
    *,
    thrust_max: float,
    yaw_limit_rad: float,
    previous: JetCommand | None = None,
) -> JetCommand:
    """Jets' thrust and nozzle angles for a body wrench (N, N m about the centre).

    ``previous`` (the last command; None: nozzles at rest) gives the angles an idle jet
    keeps, the side of the yaw seam each nozzle is on and the yaw a plumb jet holds.
    Raises ValueError on a non-finite wrench or a non-positive ``thrust_max``.
    """
    w = np.concatenate([np.asarray(force_body, float), np.asarray(torque_body, float)])
    if w.shape != (6,) or not np.isfinite(w).all():
        raise ValueError(f"force and torque must be finite 3-vectors, got {w!r}")
    if not thrust_max > 0.0:
        raise ValueError(f"thrust_max must be positive, got {thrust_max}")
    limit = min(abs(float(yaw_limit_rad)), math.pi)
    half_pi = math.pi / 2
    # No previous command: the nozzles at rest, where the ESC holds them when disabled.
    prev_yaw, prev_pitch = [0.0] * N_JETS, [0.0] * N_JETS
    if previous is not None:
        prev_yaw = [min(max(y, -limit), limit) for y in previous.yaw_rad.tolist()]
        prev_pitch = [min(max(p, -half_pi), half_pi) for p in previous.pitch_rad.tolist()]

    wl = w.tolist()
    soft, idle = [True] * N_JETS, True
    while True:
        u, modes, scale, held = _solve(wl, thrust_max, limit, prev_yaw, soft, idle)
        reachable = _reachable(wl, modes)
        if scale == 1.0 and reachable:
            break
        if idle and any(kind == _IDLE for kind, _ in modes):
            idle = False  # the idle jets were needed after all
        elif held:
            soft[max(held, key=held.__getitem__)] = False
        else:
            break

    thrust, yaw, pitch = [], [], []
    for i, (kind, mode_yaw) in enumerate(modes):
        if kind == _IDLE:
            t, y, p = 0.0, prev_yaw[i], prev_pitch[i]
        else:
            ux, uy, uz = u[3 * i : 3 * i + 3]
            t = min(math.sqrt(ux * ux + uy * uy + uz * uz), thrust_max)
            y, p = math.atan2(uy, ux), math.atan2(uz, math.hypot(ux, uy))
            if kind != _FREE:
                y = mode_yaw
            elif abs(y) >= math.pi:
                y = _side(i, prev_yaw[i]) * math.pi  # +-180 are one: stay this side
        thrust.append(t)
        yaw.append(y)
        pitch.append(p)

    force, torque = _wrench(thrust, yaw, pitch)
    return JetCommand(
        thrust_n=np.array(thrust),
        yaw_rad=np.array(yaw),
        pitch_rad=np.array(pitch),
        saturated=scale < 1.0 or not reachable,
        achieved_force=np.array(force),
        achieved_torque=np.array(torque),
    )


def _wrench(
    thrust: list[float], yaw: list[float], pitch: list[float]
) -> tuple[list[float], list[float]]:
    """The force and torque the jets make at these angles: their force vectors through B,
    as protocol.vehicle.wrench does, on floats (a fifth of its cost on four jets; a test
    holds the two equal)."""
    u: list[float] = []
    for t, psi, theta in zip(thrust, yaw, pitch, strict=True):
        c = t * math.cos(theta)
        u += (c * math.cos(psi), c * math.sin(psi), t * math.sin(theta))
    w = [sum(map(operator.mul, row, u)) for row in _B_ROWS]
    return w[:3], w[3:]


def setpoints(cmd: JetCommand, counter: int, enable: bool) -> list[ThrusterSetpoint]:
    """The four CAN set-point records (degrees, clipped into the DBC's ranges).

    ``counter`` is the caller's running count, wrapped to the DBC's 4-bit alive counter.
    """
    lo, hi = _THRUST_RANGE_N
    thrust, yaw, pitch = cmd.thrust_n.tolist(), cmd.yaw_rad.tolist(), cmd.pitch_rad.tolist()
    # plain floats: numpy's clip on a scalar costs 3 us, called 12 times a tick
    return [
        ThrusterSetpoint(
            thruster=i,
            thrust_n=min(max(thrust[i], lo), hi),
            yaw_deg=min(max(math.degrees(yaw[i]), -_YAW_RANGE_DEG), _YAW_RANGE_DEG),
            pitch_deg=min(max(math.degrees(pitch[i]), -_PITCH_RANGE_DEG), _PITCH_RANGE_DEG),
            counter=counter % _COUNTER_MODULO,
            enable=bool(enable),
        )
        for i in range(N_JETS)
    ]
