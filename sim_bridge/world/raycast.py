"""Sonar ranges: rays from robots to the nearest obstacle sphere or face of the world box.

Pure and vectorised over robots, beams and obstacles. The world box spans 0..size on
each axis (z = 0 is the water surface, which a beam pointing up sees as a face).
"""

from __future__ import annotations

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
