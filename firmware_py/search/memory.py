"""The memorisation list L of the improved random walk (III-A): cells already visited.

The list is a bytearray, one byte per cell of the grid in C order (1: visited), so a
cell is looked up or marked in O(1), and a sensed sphere is marked with one numpy store
of its cells' indices. Those depend only on the point, the radius and the grid, and each
peer's STATUS position reaches every robot of the swarm, so they are worked out once and
shared (``_SPHERES``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from firmware_py.search.types import Vec

Cell = tuple[int, int, int]

_EXACT = 2.0**62  # below this a float's floor is an int64, as numpy casts it
# (cell size, grid shape) -> {(x, y, z, radius): that sensed sphere's cell indices}
_SPHERES: dict[tuple, dict[tuple, np.ndarray]] = {}
_SPHERES_MAX = 1024  # spheres kept per grid (a STATUS is heard within a step or so)


def _xyz(p: Vec | Sequence[float]) -> list:
    """A point's coordinates as Python numbers (exactly the values numpy would use)."""
    return p.tolist() if isinstance(p, np.ndarray) else list(p)


def _index_of(f: float, n: int) -> int:
    """``floor(f)`` clipped into 0..n-1: the grid index of a coordinate over the cell size.

    NaN, infinities and absurd values go through numpy's float-to-int cast, as they
    always did, so whatever it makes of them (a warning, and some index) stays the same.
    """
    if -_EXACT < f < _EXACT:
        return min(max(math.floor(f), 0), n - 1)
    return int(min(max(np.floor(np.float64(f)).astype(np.int64), 0), n - 1))


class VisitedCells:
    """Visited cells of a grid over the world box (own path, and peers' reported positions)."""

    def __init__(self, world_size_m: tuple[float, float, float], cell_m: float) -> None:
        self.cell_m = cell_m
        self.shape = tuple(max(1, math.ceil(s / cell_m)) for s in world_size_m)
        nx, ny, nz = self.shape
        self._n_cells = nx * ny * nz
        self._strides = (ny * nz, nz)
        self._flags = bytearray(self._n_cells)  # cell i, j, k is byte (i * ny + j) * nz + k
        self._view = np.frombuffer(self._flags, dtype=np.uint8)  # the same bytes, for numpy
        self._count: int | None = 0  # None: to be counted again
        self._centres: np.ndarray | None = None  # every cell's centre, C order, made on demand
        self._spheres = _SPHERES.setdefault((cell_m, self.shape), {})

    def cell(self, p: Vec) -> Cell:
        c = self.cell_m
        nx, ny, nz = self.shape
        x, y, z = _xyz(p)
        fx, fy, fz = x / c, y / c, z / c
        if -_EXACT < fx < _EXACT and -_EXACT < fy < _EXACT and -_EXACT < fz < _EXACT:
            i, j, k = math.floor(fx), math.floor(fy), math.floor(fz)  # _index_of, inline
            return (
                0 if i < 0 else nx - 1 if i >= nx else i,
                0 if j < 0 else ny - 1 if j >= ny else j,
                0 if k < 0 else nz - 1 if k >= nz else k,
            )
        return (_index_of(fx, nx), _index_of(fy, ny), _index_of(fz, nz))

    def _index(self, p: Vec) -> int:
        i, j, k = self.cell(p)
        return i * self._strides[0] + j * self._strides[1] + k

    def add(self, p: Vec) -> None:
        k = self._index(p)
        if not self._flags[k]:
            self._flags[k] = 1
            if self._count is not None:
                self._count += 1

    def add_sensed(self, p: Vec, radius_m: float) -> None:
        """Remember every cell whose centre lies within ``radius_m`` of p: a robot that
        passed there without noticing a target has examined all of them."""
        x, y, z = _xyz(p)
        key = (x, y, z, radius_m)
        cells = self._spheres.get(key)
        if cells is None:
            cells = self._sphere(x, y, z, radius_m)
            if len(self._spheres) >= _SPHERES_MAX:
                self._spheres.clear()
            self._spheres[key] = cells
        self._view[cells] = 1
        self._count = None

    def _sphere(self, x: float, y: float, z: float, radius_m: float) -> np.ndarray:
        """The indices of the cells add_sensed marks: those whose centre's squared offsets
        from p, summed in x, y, z order, are within radius^2 (the arithmetic of the numpy
        form this replaced), and the cell of p.

        Along z the squared offset falls and then rises, so the cells within radius^2 of
        one (x, y) column are a run, found from its two ends. ``not a <= b``: NaN is out.
        """
        c = self.cell_m
        r2 = radius_m**2
        axes = []
        for v, n in zip((x, y, z), self.shape, strict=True):
            lo = _index_of((v - radius_m) / c, n)
            hi = _index_of((v + radius_m) / c, n)
            offsets = [(k + 0.5) * c - v for k in range(lo, hi + 1)]
            axes.append((lo, [d * d for d in offsets]))  # numpy's d**2 is d * d
        (i0, ax), (j0, ay), (k0, az) = axes
        sx, sy = self._strides
        cells = []
        for i, dx in enumerate(ax, i0):
            if not dx <= r2:
                continue
            for j, dy in enumerate(ay, j0):
                dxy = dx + dy
                if not dxy <= r2:
                    continue
                first, last = 0, len(az) - 1
                while first <= last and not dxy + az[first] <= r2:
                    first += 1
                while last >= first and not dxy + az[last] <= r2:
                    last -= 1
                start = i * sx + j * sy + k0
                cells.extend(range(start + first, start + last + 1))
        cells.append(self._index((x, y, z)))
        return np.array(cells, dtype=np.intp)

    def __contains__(self, p: Vec) -> bool:
        return bool(self._flags[self._index(p)])

    def __len__(self) -> int:
        if self._count is None:
            self._count = self._flags.count(1)
        return self._count

    @property
    def full(self) -> bool:
        return len(self) >= self._n_cells

    def clear(self) -> None:
        self._view[:] = 0
        self._count = 0

    def nearest_unvisited(
        self,
        p: Vec,
        peers: np.ndarray | None = None,
        goals: np.ndarray | None = None,
        clearance_m: float = 0.0,
    ) -> Vec | None:
        """Centre of the closest cell not in the list (None when every cell is). With the
        peers' last known positions, prefer cells nearer this robot than to any peer, so
        robots heading for new ground spread out instead of racing for the same cell; of
        those, with the goals the peers announced, prefer cells farther than
        ``clearance_m`` from every one: a peer heading there will sense them."""
        if self.full:
            return None
        if self._centres is None:
            grid = np.indices(self.shape).reshape(3, -1).T
            self._centres = (grid + 0.5) * self.cell_m
        centres = self._centres[self._view == 0]
        mine = np.linalg.norm(centres - p, axis=1)
        if peers is not None and len(peers):
            mine = _preferring(mine, mine <= _nearest(centres, peers))
        if goals is not None and len(goals) and clearance_m > 0:
            mine = _preferring(mine, _nearest(centres, goals) >= clearance_m)
        return centres[np.argmin(mine)]


def _nearest(points: np.ndarray, others: np.ndarray) -> np.ndarray:
    """Each point's distance to the nearest of ``others``."""
    return np.min(np.linalg.norm(points[:, None, :] - others[None], axis=2), axis=1)


def _preferring(distance: np.ndarray, preferred: np.ndarray) -> np.ndarray:
    """``distance`` with the cells not preferred set out of reach, unless that leaves none
    (cells already out of reach stay so)."""
    kept = np.where(preferred, distance, np.inf)
    return kept if np.any(np.isfinite(kept)) else distance
