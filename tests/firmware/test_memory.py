"""The memorisation list L (III-A): the grid, the sensed sphere, and the nearest new cell.

``VisitedCells`` keeps its cells as a row of bytes and caches sensed spheres; these tests
hold it to the plain set-of-cells form it replaced (``SetCells``, numpy arithmetic), cell
for cell, because the study's runs must not change by a bit when the list gets faster.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_py.search import memory
from firmware_py.search.memory import VisitedCells


class SetCells:
    """The reference: the list as it was first written, a set of cell tuples."""

    def __init__(self, world_size_m, cell_m):
        self.cell_m = cell_m
        self.shape = tuple(max(1, math.ceil(s / cell_m)) for s in world_size_m)
        self.cells = set()

    def cell(self, p):
        c = np.floor(np.asarray(p) / self.cell_m).astype(int)
        return tuple(int(min(max(v, 0), n - 1)) for v, n in zip(c, self.shape, strict=True))

    def add_sensed(self, p, radius_m):
        p = np.asarray(p, dtype=np.float64)
        top = np.array(self.shape) - 1
        lo = np.clip(np.floor((p - radius_m) / self.cell_m).astype(int), 0, top)
        hi = np.clip(np.floor((p + radius_m) / self.cell_m).astype(int), 0, top)
        axes = [np.arange(a, b + 1) for a, b in zip(lo, hi, strict=True)]
        idx = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        near = np.sum(((idx + 0.5) * self.cell_m - p) ** 2, axis=1) <= radius_m**2
        self.cells.update(map(tuple, idx[near].tolist()))
        self.cells.add(self.cell(p))

    def nearest_unvisited(self, p, peers=None):
        grid = np.indices(self.shape).reshape(3, -1).T
        if self.cells:
            visited = np.array(sorted(self.cells))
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


def cells_of(mem: VisitedCells) -> set[tuple[int, int, int]]:
    """The cells in the list, read from its bytes (one per cell, C order)."""
    flags = np.frombuffer(mem._flags, dtype=np.uint8)
    assert set(flags.tolist()) <= {0, 1}
    return set(map(tuple, np.argwhere(flags.reshape(mem.shape)).tolist()))


GRIDS = [((100.0, 100.0, 100.0), 10.0), ((200.0, 150.0, 30.0), 7.0), ((12.0, 9.0, 5.0), 0.5)]


@pytest.mark.parametrize(("size", "cell_m"), GRIDS)
def test_sensed_spheres_mark_exactly_the_cells_the_set_form_does(size, cell_m):
    rng = np.random.default_rng(7)
    mem, ref = VisitedCells(size, cell_m), SetCells(size, cell_m)
    lo, hi = -0.1 * np.array(size), 1.1 * np.array(size)  # outside the box too
    for _ in range(300):
        p = rng.uniform(lo, hi)
        r = float(rng.choice([0.0, cell_m / 2, rng.uniform(0, 3 * cell_m)]))
        mem.add_sensed(p, r)
        ref.add_sensed(p, r)
        assert len(mem) == len(ref.cells)
        if mem.full:
            assert len(ref.cells) == math.prod(ref.shape)
            mem.clear()
            ref.cells.clear()
    assert cells_of(mem) == ref.cells


@settings(max_examples=200, deadline=None)
@given(
    st.tuples(*[st.floats(-20, 120, allow_nan=False)] * 3),
    st.floats(0, 40),
    st.sampled_from([v / 2 for v in range(1, 7)] + [10.0]),  # cell centres on the sphere
)
def test_one_sphere_is_the_set_forms_cell_for_cell(p, radius, cell_m):
    mem, ref = VisitedCells((30.0, 20.0, 10.0), cell_m), SetCells((30.0, 20.0, 10.0), cell_m)
    mem.add_sensed(np.array(p), radius)
    ref.add_sensed(np.array(p), radius)
    assert cells_of(mem) == ref.cells and len(mem) == len(ref.cells)


def test_a_centre_exactly_on_the_sphere_is_in():
    mem = VisitedCells((100.0, 100.0, 100.0), 10.0)
    mem.add_sensed(np.array([15.0, 15.0, 15.0]), 10.0)  # centres (25, 15, 15) etc. at 10 m
    assert np.array([25.0, 15.0, 15.0]) in mem and np.array([5.0, 15.0, 15.0]) in mem
    assert np.array([25.0, 25.0, 15.0]) not in mem  # 14.1 m
    assert len(mem) == 7


def test_cells_clip_into_the_grid_and_nan_and_infinity_keep_numpys_cast():
    mem, ref = VisitedCells((100.0, 100.0, 100.0), 10.0), SetCells((100.0, 100.0, 100.0), 10.0)
    points = [
        [-5.0, 50.0, 105.0],
        [100.0, 0.0, 99.999],
        [1e300, -1e300, 55.0],
        [9.3e19, -9.3e19, 1e18],
        [np.nan, np.inf, -np.inf],
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # numpy's cast of NaN warns
        for p in points:
            assert mem.cell(np.array(p)) == ref.cell(np.array(p))
            assert mem.cell(p) == ref.cell(p)  # a list, as well as an array
            mem.add_sensed(np.array(p), 17.6)
            ref.add_sensed(np.array(p), 17.6)
    assert cells_of(mem) == ref.cells


def test_add_contains_len_full_clear():
    mem = VisitedCells((20.0, 20.0, 10.0), 10.0)
    assert len(mem) == 0 and not mem.full
    mem.add(np.array([5.0, 5.0, 5.0]))
    mem.add(np.array([6.0, 4.0, 2.0]))  # the same cell
    assert len(mem) == 1 and np.array([1.0, 1.0, 1.0]) in mem
    assert np.array([15.0, 5.0, 5.0]) not in mem
    for x in (5.0, 15.0):
        for y in (5.0, 15.0):
            mem.add(np.array([x, y, 5.0]))
    assert len(mem) == 4 and mem.full and mem.nearest_unvisited(np.zeros(3)) is None
    mem.clear()
    assert len(mem) == 0 and np.array([5.0, 5.0, 5.0]) not in mem


def test_sphere_cache_is_per_grid_and_does_not_carry_visits_between_lists():
    a, b = VisitedCells((100.0, 100.0, 100.0), 10.0), VisitedCells((100.0, 100.0, 100.0), 10.0)
    c = VisitedCells((100.0, 100.0, 100.0), 5.0)
    p = np.array([50.0, 50.0, 50.0])
    a.add_sensed(p, 12.0)
    assert len(b) == 0  # the mask is shared, the visits are not
    b.add_sensed(p, 12.0)
    c.add_sensed(p, 12.0)
    assert cells_of(a) == cells_of(b) and len(a) == 8  # 8.66 m to the nearest centres
    ref = SetCells((100.0, 100.0, 100.0), 5.0)
    ref.add_sensed(p, 12.0)
    assert cells_of(c) == ref.cells


def test_sphere_cache_is_bounded(monkeypatch):
    monkeypatch.setattr(memory, "_SPHERES_MAX", 3)
    mem = VisitedCells((10.0, 10.0, 10.0), 3.0)  # a grid of its own: a fresh cache
    for x in range(5):
        mem.add_sensed(np.array([x + 0.5, 1.0, 1.0]), 1.0)
        assert len(mem._spheres) <= 3
    ref = SetCells((10.0, 10.0, 10.0), 3.0)
    for x in range(5):
        ref.add_sensed(np.array([x + 0.5, 1.0, 1.0]), 1.0)
    assert cells_of(mem) == ref.cells


@pytest.mark.parametrize("peers", [None, np.empty((0, 3)), "some"])
def test_nearest_unvisited_is_the_set_forms(peers):
    rng = np.random.default_rng(3)
    mem, ref = VisitedCells((100.0, 100.0, 60.0), 10.0), SetCells((100.0, 100.0, 60.0), 10.0)
    for _ in range(40):
        p = rng.uniform(0, 100, 3)
        if isinstance(peers, str):
            fresh = rng.uniform(0, 100, (int(rng.integers(1, 5)), 3))
        else:
            fresh = peers
        got = mem.nearest_unvisited(p, fresh)
        assert np.array_equal(got, ref.nearest_unvisited(p, fresh))
        assert got not in mem
        mem.add_sensed(p, 14.0)
        ref.add_sensed(p, 14.0)


def test_the_nearest_unvisited_cell_is_left_to_a_peer_heading_near_it():
    mem = VisitedCells((100.0, 100.0, 100.0), 10.0)
    p = np.array([5.0, 5.0, 5.0])
    assert np.array_equal(mem.nearest_unvisited(p), p)  # its own cell, nothing remembered
    goal = np.array([[15.0, 15.0, 15.0]])  # a peer heads just past this robot's corner
    got = mem.nearest_unvisited(p, None, goal, 30.0)
    assert np.linalg.norm(got - goal[0]) >= 30.0
    centres = (np.indices(mem.shape).reshape(3, -1).T + 0.5) * 10.0
    clear = centres[np.linalg.norm(centres - goal[0], axis=1) >= 30.0]
    assert np.linalg.norm(got - p) == np.linalg.norm(clear - p, axis=1).min()  # the nearest such
    assert np.array_equal(mem.nearest_unvisited(p, None, goal, 0.0), p)  # clearance 0: off
    # every unvisited cell near the goal: the rule gives way rather than give nothing
    everywhere = np.array([[50.0, 50.0, 50.0]])
    assert np.array_equal(mem.nearest_unvisited(p, None, everywhere, 500.0), p)
    # of the cells nearer this robot than a peer, those away from the goals
    peer = np.array([[95.0, 95.0, 95.0]])
    both = mem.nearest_unvisited(p, peer, goal, 30.0)
    assert np.array_equal(both, got)
