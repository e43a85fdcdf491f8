"""Sonar ranges: rays from robots to the nearest obstacle sphere or face of the world box.

Pure. ``ranges`` is vectorised over robots, beams and obstacles; ``AxisSonar`` is the
same for the six world-aligned beams the study's robots carry, value for value, as loops
over a few robots (tests/sim/test_kinematics.py holds the two equal). The world box spans
0..size on each axis (z = 0 is the water surface, which a beam pointing up sees as a face).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

Arr = NDArray[np.float64]


def ranges(
    origins: ArrayLike,
    directions: ArrayLike,
    world_size: ArrayLike,
    obstacle_centres: ArrayLike,
    obstacle_radii: ArrayLike,
    body_radius: float,
    max_range: float,
) -> Arr:
    """(N, B) distance from each robot's surface along each unit beam, in [0, max_range].

    origins (N, 3) robot centres; directions (N, B, 3) unit vectors in the world frame;
    obstacle_centres (M, 3), obstacle_radii (M,), M may be 0. A robot touching or
    overlapping what a beam sees reads 0.
    """
    p = np.asarray(origins, dtype=np.float64)[:, None, :]  # (N, 1, 3)
    u = np.asarray(directions, dtype=np.float64)  # (N, B, 3)
    size = np.asarray(world_size, dtype=np.float64)
    # walls: per axis, the travel to the face the beam points at; the nearest axis wins
    face = np.where(u > 0, size, 0.0) - p
    wall = np.divide(face, u, out=np.full(u.shape, np.inf), where=u != 0).min(axis=2)
    # obstacles: the first intersection ahead of the centre (0 if the centre is inside)
    c = np.asarray(obstacle_centres, dtype=np.float64).reshape(-1, 3)
    r = np.asarray(obstacle_radii, dtype=np.float64).reshape(-1)
    oc = c[None, :, :] - p  # (N, M, 3)
    along = np.einsum("nbk,nmk->nbm", u, oc)  # (N, B, M)
    disc = r**2 - (np.sum(oc**2, axis=2)[:, None, :] - along**2)
    root = np.sqrt(np.maximum(disc, 0.0))
    hit = (disc >= 0) & (along + root > 0)
    obst = np.where(hit, np.maximum(along - root, 0.0), np.inf).min(axis=2, initial=np.inf)
    return np.clip(np.minimum(wall, obst) - body_radius, 0.0, max_range)


def axis_ranges(
    origins: ArrayLike,
    world_size: ArrayLike,
    obstacle_centres: ArrayLike,
    obstacle_radii: ArrayLike,
    body_radius: float,
    max_range: float,
) -> Arr:
    """``ranges`` for the six world-aligned beams +x, -x, +y, -y, +z, -z: (N, 6)."""
    sonar = AxisSonar(world_size, obstacle_centres, obstacle_radii, body_radius)
    return sonar.ranges(origins, max_range)


class AxisSonar:
    """``ranges`` for the six world-aligned beams +x, -x, +y, -y, +z, -z, in one world.

    The same arithmetic, value for value, on Python floats (a few robots and obstacles,
    where numpy's per-call cost would be most of the time): a beam along one axis makes
    every product with the other two components an exact zero, so the travel to a face is
    one subtraction and a beam's projection on a centre offset is one component of it.
    Obstacles too far to be seen within max_range (a metre to spare) are skipped.
    """

    def __init__(
        self,
        world_size: ArrayLike,
        obstacle_centres: ArrayLike,
        obstacle_radii: ArrayLike,
        body_radius: float,
    ) -> None:
        self.size = tuple(np.asarray(world_size, dtype=np.float64).reshape(3).tolist())
        centres = np.asarray(obstacle_centres, dtype=np.float64).reshape(-1, 3).tolist()
        self.radii = np.asarray(obstacle_radii, dtype=np.float64).reshape(-1).tolist()
        self.centres = [tuple(c) for c in centres]
        self.body_radius = body_radius
        self._seen: tuple[float, list] | None = None  # (max_range, obstacles prepared for it)

    def _obstacles(self, max_range: float) -> list[tuple[float, float, float, float, float]]:
        """(centre, radius^2, the squared distance beyond which it is out of range)."""
        if self._seen is None or self._seen[0] != max_range:
            reach = self.body_radius + max_range + 1.0
            prepared = [
                (cx, cy, cz, r * r, (r + reach) ** 2)
                for (cx, cy, cz), r in zip(self.centres, self.radii, strict=True)
            ]
            self._seen = (max_range, prepared)
        return self._seen[1]

    def ranges(self, origins: ArrayLike, max_range: float) -> Arr:
        """(N, 6) distance from each robot's surface along each beam, in [0, max_range]."""
        sx, sy, sz = self.size
        body = self.body_radius
        obstacles = self._obstacles(max_range)
        out = []
        for px, py, pz in np.asarray(origins, dtype=np.float64).reshape(-1, 3).tolist():
            # (face - p) / u on the beam's axis: u = 1 towards size, u = -1 towards 0
            near = [sx - px, (0.0 - px) / -1.0, sy - py, (0.0 - py) / -1.0, sz - pz]
            near.append((0.0 - pz) / -1.0)
            for cx, cy, cz, r2, seen2 in obstacles:
                ox, oy, oz = cx - px, cy - py, cz - pz
                oc2 = ox * ox + oy * oy + oz * oz
                if oc2 > seen2:
                    continue  # every hit would be beyond max_range: the range is capped anyway
                for b, along in enumerate((ox, -ox, oy, -oy, oz, -oz)):
                    disc = r2 - (oc2 - along * along)
                    root = math.sqrt(disc if disc >= 0.0 else 0.0)
                    if disc >= 0 and along + root > 0:
                        d = along - root
                        d = d if d >= 0.0 else 0.0
                        if d < near[b]:
                            near[b] = d
            # np.clip's order: the floor, then the cap (NaN stays NaN)
            out.append([
                0.0 if (e := d - body) <= 0.0 else max_range if e >= max_range else e
                for d in near
            ])  # fmt: skip
        return np.array(out, dtype=np.float64).reshape(-1, 6)
