"""What a robot has learnt of its surroundings, and the crash cost it implies (Eq. 9).

Obstacles are unknown at the start; sonar returns become remembered obstacle points.
Peers are known only from the positions they report in their frames. The world box is
known (it is the mission's search area).
"""

from __future__ import annotations

import math

import numpy as np

from firmware_py.search.types import Vec

# Body-frame directions of the six sonar beams: +x, -x, +y, -y, +z (down), -z (up).
_BEAMS = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64
)
_POINT_GRID_M = 0.5  # obstacle points closer than this are kept once
_MAX_POINTS = 20000


class Knowledge:
    def __init__(self, world_size_m: tuple[float, float, float], robot_radius_m: float) -> None:
        self.size = np.asarray(world_size_m, dtype=np.float64)
        self.radius = robot_radius_m
        self._point_keys: set[tuple[int, int, int]] = set()
        self._points = np.empty((_MAX_POINTS, 3))
        self._n = 0
        self.peers: dict[int, tuple[float, Vec]] = {}  # id -> (time reported, position)

    # --- learning
    def add_sonar(
        self, position: Vec, yaw_rad: float, ranges: tuple[float, ...], max_m: float
    ) -> None:
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        for beam, r in zip(_BEAMS, ranges, strict=True):
            if not 0.0 < r < max_m:
                continue
            p = position + rot @ beam * (r + self.radius)
            if self._is_wall(p):
                continue  # the box is already known: only remember real obstacles
            key = tuple(int(v) for v in np.floor(p / _POINT_GRID_M))
            if key not in self._point_keys and self._n < _MAX_POINTS:
                self._point_keys.add(key)
                self._points[self._n] = p
                self._n += 1

    def add_peer(self, robot_id: int, t: float, position: Vec) -> None:
        self.peers[robot_id] = (t, np.asarray(position, dtype=np.float64))

    def _is_wall(self, p: Vec) -> bool:
        tol = 0.5
        return bool(np.any(p <= tol) or np.any(p >= self.size - tol))

    # --- judging positions
    @property
    def obstacle_points(self) -> np.ndarray:
        return self._points[: self._n]

    def inside(self, p: Vec) -> bool:
        """Within the world box, a robot radius clear of its faces (z = 0 is the surface)."""
        r = self.radius
        return bool(np.all(p >= r) and np.all(p <= self.size - r))

    def clamp(self, p: Vec) -> Vec:
        return np.clip(p, self.radius, self.size - self.radius)

    def obstacle_near(self, p: Vec, margin_m: float) -> bool:
        pts = self.obstacle_points
        if len(pts) == 0:
            return False
        return bool(np.min(np.sum((pts - p) ** 2, axis=1)) < margin_m**2)

    def path_blocked(self, a: Vec, b: Vec, clearance_m: float) -> bool:
        """Does the segment a->b pass within ``clearance_m`` of a remembered obstacle point?"""
        pts = self.obstacle_points
        if len(pts) == 0:
            return False
        ab = b - a
        denom = float(ab @ ab)
        t = np.zeros(len(pts)) if denom == 0 else np.clip((pts - a) @ ab / denom, 0.0, 1.0)
        closest = a + t[:, None] * ab
        return bool(np.min(np.sum((pts - closest) ** 2, axis=1)) < clearance_m**2)

    def peer_positions(self, t: float, max_age_s: float) -> np.ndarray:
        fresh = [q for tp, q in self.peers.values() if t - tp <= max_age_s]
        return np.array(fresh).reshape(-1, 3)

    def peer_near(self, p: Vec, t: float, margin_m: float, max_age_s: float) -> bool:
        return any(
            t - tp <= max_age_s and float(np.sum((q - p) ** 2)) < margin_m**2
            for tp, q in self.peers.values()
        )

    def crash_cost(self, p: Vec, t: float, margin_m: float, peer_age_s: float) -> int:
        """Eq. 9: one for each of Obstacle(P), AUV(P) and Range(P) that holds.

        A hazard "holds" within ``margin_m`` of P: a robot steering for P would come that
        close, and its sonar and its peers' reports are all it has to go by.
        """
        return (
            int(self.obstacle_near(p, margin_m))
            + int(self.peer_near(p, t, margin_m, peer_age_s))
            + int(not self.inside(p))
        )
