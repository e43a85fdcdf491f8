"""Kinematic robots for the fast-time study: straight to the goal at the speed limit.

Pure: a loop over the robots on Python floats (a study has a handful of robots, where
numpy's per-call cost would be most of the time) that computes what the vectorised form
did, operation for operation and in its order, so runs are unchanged to the last bit
(tests/sim/test_kinematics.py keeps the vectorised form to check against). A step never
ends inside an obstacle, outside the box or overlapping another robot: motion into an
obstacle slides along its surface, into a wall is clipped, into another robot is
cancelled. Each new contact counts once. Per step a robot moves at most speed * dt,
which the study keeps below a robot's diameter, so nothing tunnels through another
robot or a wall."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from protocol.scenario import Scenario, intensity
from protocol.scenario.signal_model import intensity_at
from sim_bridge.world.raycast import AxisSonar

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
        self._touching = [False] * self.n
        # Python floats for the per-robot loops (a handful of robots: numpy's per-call cost
        # would dominate); the arithmetic is the vectorised form's, operation for operation.
        # The box and the obstacles are fixed for the swarm's life.
        r = self.r
        self._obstacles = [
            (cx, cy, cz, rad + r, rad + r + 1e-6)
            for (cx, cy, cz), rad in zip(self.obst_c.tolist(), self.obst_r.tolist(), strict=True)
        ]
        self._hi = (self.size - r).tolist()
        self._sonar = AxisSonar(self.size, self.obst_c, self.obst_r, r)

    def intensity(self) -> Arr:
        """Eq. 1 summed over the targets, at every robot."""
        sig = self.signal
        if len(self.targets) >= 8:  # numpy sums eight or more pairwise: leave it the sum
            d = np.linalg.norm(self.p[:, None, :] - self.targets[None, :, :], axis=2)
            return intensity(d, sig).sum(axis=1)
        targets = self.targets.tolist()
        out = []
        for px, py, pz in self.p.tolist():
            total = 0.0
            for tx, ty, tz in targets:
                dx, dy, dz = px - tx, py - ty, pz - tz
                total += intensity_at(math.sqrt(dx * dx + dy * dy + dz * dz), sig)
            out.append(total)
        return np.array(out, dtype=np.float64)

    def sonar(self, max_range: float) -> Arr:
        """Range along each world-aligned beam to the nearest obstacle or wall (max_range caps)."""
        return self._sonar.ranges(self.p, max_range)

    def step(self, goals: Arr, speeds: Arr, dt: float) -> None:
        r = self.r
        hx, hy, hz = self._hi
        p = self.p.tolist()
        most = np.asarray(speeds, dtype=np.float64) * dt
        reach_max = most.tolist() if most.ndim else [float(most)] * self.n
        obstacles = self._obstacles
        q = []
        touching = []
        for (px, py, pz), (gx, gy, gz), longest in zip(
            p, np.asarray(goals, dtype=np.float64).tolist(), reach_max, strict=True
        ):
            dx, dy, dz = gx - px, gy - py, gz - pz
            dist = math.sqrt(dx * dx + dy * dy + dz * dz)
            reach = longest if longest <= dist else dist
            if dist > 1e-12:
                x, y, z = px + dx / dist * reach, py + dy / dist * reach, pz + dz / dist * reach
            else:
                x, y, z = px + 0.0 * reach, py + 0.0 * reach, pz + 0.0 * reach
            hit = False
            for cx, cy, cz, touch, surface in obstacles:  # slide along each in turn
                vx, vy, vz = x - cx, y - cy, z - cz
                d = math.sqrt(vx * vx + vy * vy + vz * vz)
                if d < touch:
                    d = d if d > 1e-9 else 1e-9
                    x, y, z = cx + vx / d * surface, cy + vy / d * surface, cz + vz / d * surface
                    hit = True
            out = x < r or y < r or z < r or x > hx or y > hy or z > hz
            q.append((_clip(x, r, hx), _clip(y, r, hy), _clip(z, r, hz)))
            touching.append(hit or out)
        apart = 2 * r
        clash = [False] * self.n
        for i in range(self.n - 1):
            xi, yi, zi = q[i]
            for j in range(i + 1, self.n):
                xj, yj, zj = q[j]
                dx, dy, dz = xi - xj, yi - yj, zi - zj
                if math.sqrt(dx * dx + dy * dy + dz * dz) < apart:
                    clash[i] = clash[j] = True
        path = self.path_m.tolist()
        new = 0
        for i in range(self.n):
            if clash[i]:  # the move is cancelled (its length, zero, is not added)
                q[i] = p[i]
                touching[i] = True
            else:
                (x, y, z), (px, py, pz) = q[i], p[i]
                dx, dy, dz = x - px, y - py, z - pz
                path[i] += math.sqrt(dx * dx + dy * dy + dz * dz)
            new += touching[i] and not self._touching[i]
        self.collisions += new
        self._touching = touching
        self.path_m[:] = path
        self.p = np.array(q, dtype=np.float64).reshape(-1, 3)


def _clip(v: float, lo: float, hi: float) -> float:
    """np.clip's order for one value: the floor, then the cap (NaN stays NaN)."""
    v = lo if v <= lo else v
    return hi if v >= hi else v
