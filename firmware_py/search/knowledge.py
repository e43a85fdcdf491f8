"""What a robot has learnt of its surroundings, and the crash cost it implies (Eq. 9).

Obstacles are unknown at the start; sonar returns become remembered obstacle points.
Peers are known only from the positions (and the goals) they report in their frames.
The world box is known (it is the mission's search area). Claims are the spheres of
targets that other alliances hold, where this robot's cruise does not go.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from types import MappingProxyType

import numpy as np

from firmware_py.search.types import Vec

# The six sonar beams, body frame: +x, -x, +y, -y, +z (down), -z (up); the vertical two
# whatever the yaw (``add_sonar`` turns the horizontal four).
_DOWN, _UP = (0.0, 0.0, 1.0), (0.0, 0.0, -1.0)
_POINT_GRID_M = 0.5  # obstacle points closer than this are kept once
_MAX_POINTS = 20000
_WALL_TOL_M = 0.5  # a sonar return this close to a face of the box is the box


def _xyz(p: Vec | Sequence[float]) -> list:
    """A point's coordinates as Python numbers (exactly the values numpy would use)."""
    return p.tolist() if isinstance(p, np.ndarray) else list(p)


def _grid_key(x: float, y: float, z: float) -> tuple[int, int, int]:
    """The obstacle-point grid cell of a point (ValueError for NaN, as ever)."""
    return (
        math.floor(x / _POINT_GRID_M),
        math.floor(y / _POINT_GRID_M),
        math.floor(z / _POINT_GRID_M),
    )


class Knowledge:
    def __init__(self, world_size_m: tuple[float, float, float], robot_radius_m: float) -> None:
        self.size = np.asarray(world_size_m, dtype=np.float64)
        self.radius = robot_radius_m
        self._point_keys: set[tuple[int, int, int]] = set()
        self._points = np.empty((_MAX_POINTS, 3))
        self._n = 0
        self._peers: dict[int, tuple[float, Vec]] = {}  # id -> (time reported, position)
        # The same as Python floats, for the per-point tests (float arithmetic is numpy's,
        # element for element, without a small array's overhead).
        self._peer_xyz: dict[int, tuple[float, float, float, float]] = {}  # id -> (t, x, y, z)
        self._goal_xyz: dict[int, tuple[float, float, float, float]] = {}  # where each heads
        r = robot_radius_m
        self._inner = tuple((self.size - r).tolist())  # the far faces a robot radius in
        self._walls = tuple((self.size - _WALL_TOL_M).tolist())
        self._claims: list[tuple[float, float, float, float]] = []  # (x, y, z, radius squared)

    # --- learning
    def add_sonar(
        self, position: Vec, yaw_rad: float, ranges: tuple[float, ...], max_m: float
    ) -> None:
        beams = None
        for b, r in zip(range(6), ranges, strict=True):
            if not 0.0 < r < max_m:
                continue
            if beams is None:  # the first return: most steps see none
                c, s = math.cos(yaw_rad), math.sin(yaw_rad)
                # each beam turned by the yaw (Rz @ beam, exact: every beam is on one axis)
                beams = ((c, s, 0.0), (-c, -s, 0.0), (-s, c, 0.0), (s, -c, 0.0), _DOWN, _UP)
                px, py, pz = _xyz(position)
                wx, wy, wz = self._walls
            ux, uy, uz = beams[b]
            k = float(r) + self.radius
            x, y, z = px + ux * k, py + uy * k, pz + uz * k
            if (
                x <= _WALL_TOL_M or y <= _WALL_TOL_M or z <= _WALL_TOL_M
                or x >= wx or y >= wy or z >= wz
            ):  # fmt: skip
                continue  # the box is already known: only remember real obstacles
            key = _grid_key(x, y, z)
            if key not in self._point_keys and self._n < _MAX_POINTS:
                self._point_keys.add(key)
                self._points[self._n] = (x, y, z)
                self._n += 1

    def add_peer(
        self, robot_id: int, t: float, position: Vec, goal: Vec | Sequence[float] | None = None
    ) -> None:
        """A peer's report at t: its position, and where it is heading (None: no goal to
        leave to it)."""
        q = np.asarray(position, dtype=np.float64)
        self._peers[robot_id] = (t, q)
        self._peer_xyz[robot_id] = (t, *q.tolist())
        if goal is None:
            self._goal_xyz.pop(robot_id, None)
        else:
            self._goal_xyz[robot_id] = (t, *_xyz(goal))

    def set_claims(self, spheres: Sequence[tuple[Vec, float]]) -> None:
        """The claimed spheres, (centre, radius) each, in place of the last ones."""
        self._claims = [(*_xyz(c), r * r) for c, r in spheres]

    def claimed(self, p: Vec) -> bool:
        """Is p inside a sphere another alliance claims?"""
        if not self._claims:
            return False
        x, y, z = _xyz(p)
        return any((x - a) ** 2 + (y - b) ** 2 + (z - c) ** 2 < r2 for a, b, c, r2 in self._claims)

    @property
    def peers(self) -> Mapping[int, tuple[float, Vec]]:
        """id -> (time reported, position), read-only: ``add_peer`` keeps both forms."""
        return MappingProxyType(self._peers)

    # --- judging positions
    @property
    def obstacle_points(self) -> np.ndarray:
        return self._points[: self._n]

    def inside(self, p: Vec) -> bool:
        """Within the world box, a robot radius clear of its faces (z = 0 is the surface)."""
        return self._inside(*_xyz(p))

    def _inside(self, x: float, y: float, z: float) -> bool:
        r = self.radius
        hx, hy, hz = self._inner
        return x >= r and y >= r and z >= r and x <= hx and y <= hy and z <= hz

    def clamp(self, p: Vec) -> Vec:
        """``np.clip(p, radius, size - radius)``, element for element (NaN stays NaN)."""
        lo = self.radius
        out = []
        for v, hi in zip(_xyz(p), self._inner, strict=True):
            v = lo if v <= lo else v
            out.append(hi if v >= hi else v)
        return np.array(out, dtype=np.float64)

    def obstacle_near(self, p: Vec, margin_m: float) -> bool:
        if self._n == 0:
            return False
        d2 = ((self._points[: self._n] - p) ** 2).sum(axis=1)
        return bool(d2.min() < margin_m**2)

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
        fresh = [q for tp, q in self._peers.values() if t - tp <= max_age_s]
        return np.array(fresh).reshape(-1, 3)

    def peer_goals(self, t: float, max_age_s: float) -> np.ndarray:
        """Where the peers reported within ``max_age_s`` are heading, one row each."""
        fresh = [g for tg, *g in self._goal_xyz.values() if t - tg <= max_age_s]
        return np.array(fresh, dtype=np.float64).reshape(-1, 3)

    def near_peer_goal(self, p: Vec, t: float, radius_m: float, max_age_s: float) -> bool:
        """Is p within ``radius_m`` of where a peer reported within ``max_age_s`` heads?"""
        return _any_within(self._goal_xyz, *_xyz(p), t, radius_m, max_age_s)

    def peer_near(self, p: Vec, t: float, margin_m: float, max_age_s: float) -> bool:
        return self._peer_near(*_xyz(p), t, margin_m, max_age_s)

    def _peer_near(
        self, x: float, y: float, z: float, t: float, margin_m: float, max_age_s: float
    ) -> bool:
        return _any_within(self._peer_xyz, x, y, z, t, margin_m, max_age_s)

    def crash_cost(self, p: Vec, t: float, margin_m: float, peer_age_s: float) -> int:
        """Eq. 9: one for each of Obstacle(P), AUV(P) and Range(P) that holds.

        A hazard "holds" within ``margin_m`` of P: a robot steering for P would come that
        close, and its sonar and its peers' reports are all it has to go by.
        """
        x, y, z = _xyz(p)
        return (
            int(self.obstacle_near(p, margin_m))
            + int(self._peer_near(x, y, z, t, margin_m, peer_age_s))
            + int(not self._inside(x, y, z))
        )


def _any_within(
    reports: Mapping[int, tuple[float, float, float, float]],
    x: float, y: float, z: float, t: float, radius_m: float, max_age_s: float,
) -> bool:  # fmt: skip
    """Is a point of ``reports`` (id -> (t, x, y, z)) no older than ``max_age_s`` within
    ``radius_m`` of (x, y, z)?"""
    r2 = radius_m**2
    for tp, qx, qy, qz in reports.values():
        if t - tp <= max_age_s:
            dx, dy, dz = qx - x, qy - y, qz - z
            if dx * dx + dy * dy + dz * dz < r2:  # summed in numpy's order: x, y, z
                return True
    return False
