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

    def __contains__(self, p: Vec) -> bool:
        return self.cell(p) in self._cells

    def __len__(self) -> int:
        return len(self._cells)

    @property
    def full(self) -> bool:
        return len(self._cells) >= self.shape[0] * self.shape[1] * self.shape[2]

    def clear(self) -> None:
        self._cells.clear()

    def nearest_unvisited(self, p: Vec) -> Vec | None:
        """Centre of the closest cell not in the list (None when every cell is)."""
        if self.full:
            return None
        grid = np.indices(self.shape).reshape(3, -1).T
        if self._cells:
            visited = np.array(sorted(self._cells))
            flat = np.ravel_multi_index(visited.T, self.shape)
            mask = np.ones(len(grid), bool)
            mask[flat] = False
            grid = grid[mask]
        centres = (grid + 0.5) * self.cell_m
        return centres[np.argmin(np.linalg.norm(centres - p, axis=1))]
