"""The ASR's frames and water-jet layout: one definition for the physics and the allocation.

World frame: the scenario's, x and y horizontal, z depth (positive down), read as NED
(x north, y east, z down). Body frame: FRD (x forward, y right, z down). Attitude is
(roll, pitch, yaw), Z-Y-X Tait-Bryan angles; yaw 0 faces +x and grows towards +y.

Four water-jets sit in the lower hemisphere at azimuths 45, 135, 225 and 315 degrees
from +x, ``JET_RADIUS_M`` from the vertical axis and ``JET_BELOW_M`` below the centre.
Each nozzle turns on two servos: yaw psi about body z (from +x) and pitch theta (down
from the horizontal). A pump pushes one way only, so a jet's force on the robot is
T * d(psi, theta) with T >= 0 and d = (cos theta cos psi, cos theta sin psi, sin theta).
The centre of gravity is ``CG_BELOW_M`` below the centre of buoyancy, so the sphere rights
itself in roll and pitch.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

N_JETS = 4
JET_AZIMUTH_RAD = np.radians([45.0, 135.0, 225.0, 315.0])
JET_RADIUS_M = 0.09
JET_BELOW_M = 0.03
CG_BELOW_M = 0.02
GRAVITY_M_S2 = 9.80665  # standard gravity, along +z (down)

Arr = NDArray[np.float64]


def wrap_angle(a: float) -> float:
    """An angle brought into [-pi, pi]."""
    return math.remainder(a, 2.0 * math.pi)


def jet_positions() -> Arr:
    """(4, 3) body-frame positions of the nozzles."""
    a = JET_AZIMUTH_RAD
    return np.stack(
        [JET_RADIUS_M * np.cos(a), JET_RADIUS_M * np.sin(a), np.full(N_JETS, JET_BELOW_M)], 1
    )


_JETS = jet_positions()


def thrust_directions(yaw_rad: ArrayLike, pitch_rad: ArrayLike) -> Arr:
    """(..., 4, 3) unit vectors of the jets' forces for nozzle angles of shape (..., 4)."""
    psi, theta = np.asarray(yaw_rad, dtype=np.float64), np.asarray(pitch_rad, dtype=np.float64)
    c = np.cos(theta)
    return np.stack([c * np.cos(psi), c * np.sin(psi), np.sin(theta)], axis=-1)


def jet_wrench_matrix() -> Arr:
    """(6, 12) B with [F; tau] = B u for the four jets' force vectors u stacked (body frame,
    torque about the centre)."""
    b = np.zeros((6, 3 * N_JETS))
    for i, (x, y, z) in enumerate(_JETS.tolist()):
        b[:3, 3 * i : 3 * i + 3] = np.eye(3)
        b[3:, 3 * i : 3 * i + 3] = [[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]]  # r x
    return b


_WRENCH_T = np.ascontiguousarray(jet_wrench_matrix().T)  # (12, 6): row vectors on the left


def wrench(thrust_n: ArrayLike, yaw_rad: ArrayLike, pitch_rad: ArrayLike) -> tuple[Arr, Arr]:
    """Body-frame force (..., 3) and torque about the centre (..., 3) of the four jets."""
    f = np.asarray(thrust_n, dtype=np.float64)[..., None] * thrust_directions(yaw_rad, pitch_rad)
    w = f.reshape(*f.shape[:-2], 3 * N_JETS) @ _WRENCH_T  # one matmul for both
    return w[..., :3], w[..., 3:]


def rotation(roll: ArrayLike, pitch: ArrayLike, yaw: ArrayLike) -> Arr:
    """(..., 3, 3) body-to-world rotation matrices (Z-Y-X)."""
    r, p, y = (np.asarray(v, dtype=np.float64) for v in (roll, pitch, yaw))
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.stack(
        [
            np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1),
            np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1),
            np.stack([-sp, cp * sr, cp * cr], -1),
        ],
        -2,
    )
