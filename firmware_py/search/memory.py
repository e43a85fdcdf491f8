"""The memorisation list L of the improved random walk (III-A): cells already visited."""

from __future__ import annotations

import math

import numpy as np

from firmware_py.search.types import Vec

Cell = tuple[int, int, int]


class VisitedCells:
    """Visited cells of a grid over the world box (own path, and peers' reported positions)."""

    def __init__(self, world_size_m: tuple[float, float, float], cell_m: float) -> None:
        self.cell_m = cell_m
        self.shape = tuple(max(1, math.ceil(s / cell_m)) for s in world_size_m)
        self._cells: set[Cell] = set()

    def cell(self, p: Vec) -> Cell:
        c = np.floor(np.asarray(p) / self.cell_m).astype(int)
        return tuple(int(min(max(v, 0), n - 1)) for v, n in zip(c, self.shape, strict=True))

    def add(self, p: Vec) -> None:
        self._cells.add(self.cell(p))

    def add_sensed(self, p: Vec, radius_m: float) -> None:
        """Remember every cell whose centre lies within ``radius_m`` of p: a robot that
        passed there without noticing a target has examined all of them."""
        p = np.asarray(p, dtype=np.float64)
        top = np.array(self.shape) - 1
        lo = np.clip(np.floor((p - radius_m) / self.cell_m).astype(int), 0, top)
        hi = np.clip(np.floor((p + radius_m) / self.cell_m).astype(int), 0, top)
        axes = [np.arange(a, b + 1) for a, b in zip(lo, hi, strict=True)]
        idx = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        near = np.sum(((idx + 0.5) * self.cell_m - p) ** 2, axis=1) <= radius_m**2
        self._cells.update(map(tuple, idx[near].tolist()))
        self._cells.add(self.cell(p))

    def __contains__(self, p: Vec) -> bool:
        return self.cell(p) in self._cells

    def __len__(self) -> int:
        return len(self._cells)

    @property
    def full(self) -> bool:
        return len(self._cells) >= self.shape[0] * self.shape[1] * self.shape[2]

    def clear(self) -> None:
        self._cells.clear()

    def nearest_unvisited(self, p: Vec, peers: np.ndarray | None = None) -> Vec | None:
        """Centre of the closest cell not in the list (None when every cell is). With the
        peers' last known positions, prefer cells nearer this robot than to any peer, so
        robots heading for new ground spread out instead of racing for the same cell."""
        if self.full:
            return None
        grid = np.indices(self.shape).reshape(3, -1).T
        if self._cells:
            visited = np.array(sorted(self._cells))
            mask = np.ones(len(grid), bool)
            mask[np.ravel_multi_index(visited.T, self.shape)] = False
            grid = grid[mask]
        centres = (grid + 0.5) * self.cell_m
        mine = np.linalg.norm(centres - p, axis=1)
        if peers is not None and len(peers):
            theirs = np.min(np.linalg.norm(centres[:, None, :] - peers[None], axis=2), axis=1)
            if np.any(mine <= theirs):
                mine = np.where(mine <= theirs, mine, np.inf)
        return centres[np.argmin(mine)]
