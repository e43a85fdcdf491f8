"""Kinematic robots for the fast-time study: straight to the goal at the speed limit.

Pure and vectorised over the robots. A step never ends inside an obstacle, outside the
box or overlapping another robot: motion into an obstacle slides along its surface, into
a wall is clipped, into another robot is cancelled. Each new contact counts once.
Per step a robot moves at most speed * dt, which the study keeps below a robot's
diameter, so nothing tunnels through another robot or a wall.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from protocol.scenario import Scenario, intensity
from sim_bridge.world.raycast import ranges

Arr = NDArray[np.float64]

# World-aligned sonar beams (study robots keep yaw 0): +x, -x, +y, -y, +z (down), -z (up).
BEAMS = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64
)


class KinematicSwarm:
    def __init__(self, sc: Scenario, positions: Arr) -> None:
        self.size = np.asarray(sc.world.size_m, dtype=np.float64)
        self.r = sc.robot_model.radius_m
        self.p = np.array(positions, dtype=np.float64)
        self.n = len(self.p)
        self.obst_c = np.array([o.center_m for o in sc.obstacles], dtype=np.float64).reshape(-1, 3)
        self.obst_r = np.array([o.radius_m for o in sc.obstacles], dtype=np.float64)
        self.targets = np.array([t.position_m for t in sc.targets], dtype=np.float64)
        self.signal = sc.signal
        self.path_m = np.zeros(self.n)
        self.collisions = 0
        self._touching = np.zeros(self.n, dtype=bool)

    def intensity(self) -> Arr:
        """Eq. 1 summed over the targets, at every robot."""
        d = np.linalg.norm(self.p[:, None, :] - self.targets[None, :, :], axis=2)
        return intensity(d, self.signal).sum(axis=1)

    def sonar(self, max_range: float) -> Arr:
        """Range along each world-aligned beam to the nearest obstacle or wall (max_range caps)."""
        beams = np.broadcast_to(BEAMS, (self.n, *BEAMS.shape))
        return ranges(self.p, beams, self.size, self.obst_c, self.obst_r, self.r, max_range)

    def step(self, goals: Arr, speeds: Arr, dt: float) -> None:
        delta = goals - self.p
        dist = np.linalg.norm(delta, axis=1)
        reach = np.minimum(speeds * dt, dist)
        move = np.where(dist[:, None] > 1e-12, delta / np.maximum(dist, 1e-12)[:, None], 0.0)
        q = self.p + move * reach[:, None]
        touching = np.zeros(self.n, dtype=bool)
        if len(self.obst_r):
            q, hit = self._slide(q)
            touching |= hit
        lo, hi = self.r, self.size - self.r
        out = np.any((q < lo) | (q > hi), axis=1)
        q = np.clip(q, lo, hi)
        touching |= out
        d = np.linalg.norm(q[:, None, :] - q[None, :, :], axis=2)
        np.fill_diagonal(d, np.inf)
        clash = np.any(d < 2 * self.r, axis=1)
        q[clash] = self.p[clash]
        touching |= clash
        self.collisions += int(np.sum(touching & ~self._touching))
        self._touching = touching
        self.path_m += np.linalg.norm(q - self.p, axis=1)
        self.p = q

    def _slide(self, q: Arr) -> tuple[Arr, NDArray[np.bool_]]:
        """Push positions that would enter an obstacle back onto its surface (sliding)."""
        hit = np.zeros(self.n, dtype=bool)
        for c, rad in zip(self.obst_c, self.obst_r, strict=True):
            v = q - c
            d = np.linalg.norm(v, axis=1)
            inside = d < rad + self.r
            if inside.any():
                normal = v[inside] / np.maximum(d[inside], 1e-9)[:, None]
                q[inside] = c + normal * (rad + self.r + 1e-6)
                hit |= inside
        return q, hit
