"""Cruise strategies: where a robot goes next while no target is known (III-A).

``ImprovedRandomWalk`` is the paper's walk with our additions (cooling, shared memory, a
frontier when every draw fails); ``PaperRandomWalk`` is the walk as the text gives it;
``LevyWalk`` and ``Lawnmower`` are baselines with the same interface. Each returns the next
goal from the robot's own knowledge. ``shares_memory`` says whether the memory list may
hold the peers' reported positions (the brain adds them only then), and whether a walk
leaves the ground around the goals peers announce to them.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
from scipy.optimize import linear_sum_assignment

from firmware_py.search.boltzmann import TemperatureSchedule, accept
from firmware_py.search.evaluation import SignalHistory, evaluation
from firmware_py.search.knowledge import Knowledge
from firmware_py.search.memory import VisitedCells
from firmware_py.search.types import SearchParams, Vec


def random_direction(rng: np.random.Generator) -> Vec:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


@dataclass(eq=False)
class _Cruise:
    knowledge: Knowledge
    memory: VisitedCells
    params: SearchParams
    rng: np.random.Generator
    notice_radius_m: float = field(kw_only=True)

    shares_memory: ClassVar[bool]  # may the memory list hold the peers' cells too?

    def reset(self) -> None:
        """A new cruise begins (at the start, or after an alliance dissolves)."""

    def _clear(self, p: Vec, q: Vec) -> bool:
        return not self.knowledge.path_blocked(p, q, self.knowledge.radius + 0.5)


@dataclass(eq=False)
class _Walk(_Cruise):
    """A walk of random steps (Eq. 4) that never steps into a remembered cell."""

    def _step(self) -> float:
        raise NotImplementedError

    def _clearance(self) -> float:
        """How far from a peer's announced goal this walk keeps its own (0: it heeds none)."""
        return self.params.peer_goal_fraction * self.notice_radius_m if self.shares_memory else 0.0

    def _candidates(self, p: Vec, t: float) -> Iterator[Vec]:
        """Up to ``proposals`` draws of Eq. 4, less those in remembered cells, in another
        alliance's claimed sphere, near where a peer heads, or blocked."""
        kn, clearance, age = self.knowledge, self._clearance(), self.params.peer_memory_s
        for _ in range(self.params.proposals):
            step = self._step()
            q = kn.clamp(p + random_direction(self.rng) * step)
            if (
                q not in self.memory
                and not kn.claimed(q)
                and not (clearance and kn.near_peer_goal(q, t, clearance, age))
                and self._clear(p, q)
            ):
                yield q

    def _nearest_new(self, p: Vec, t: float) -> Vec:
        """Every draw failed: head for the nearest unvisited cell, one nearer to this robot
        than to any peer and away from where the peers head, so that robots heading for
        new ground spread out."""
        if self.memory.full:
            self.memory.clear()  # the whole box is covered: start a fresh sweep
        age = self.params.peer_memory_s
        peers = self.knowledge.peer_positions(t, age)
        goals = self.knowledge.peer_goals(t, age)
        target = self.memory.nearest_unvisited(p, peers, goals, self._clearance())
        assert target is not None
        return self.knowledge.clamp(target)


@dataclass(eq=False)
class ImprovedRandomWalk(_Walk):
    """Random direction and step (Eq. 4), skipping remembered cells, Boltzmann acceptance
    with a cooling temperature; when every draw fails, the nearest unvisited cell."""

    shares_memory: ClassVar[bool] = True
    proposed: int = 0
    rejected: int = 0

    def __post_init__(self) -> None:
        prm = self.params
        self.schedule = TemperatureSchedule(prm.t0, prm.t_decay, prm.t_min)

    def reset(self) -> None:
        self.schedule.reset()

    def _step(self) -> float:
        return float(self.rng.uniform(self.params.step_min_m, self.params.step_max_m))

    def next_goal(self, p: Vec, t: float, history: SignalHistory) -> Vec:
        prm = self.params
        e_here = evaluation(p, t, history, self.knowledge, prm)
        for q in self._candidates(p, t):
            self.proposed += 1
            d_e = evaluation(q, t, history, self.knowledge, prm) - e_here
            if accept(d_e, self.schedule.temperature, self.rng.random()):
                self.schedule.cool()
                return q
            self.rejected += 1  # p stays p (Eq. 7): draw again
        return self._exhausted(p, t)

    def _exhausted(self, p: Vec, t: float) -> Vec:
        """Every draw was remembered, blocked or refused."""
        return self._nearest_new(p, t)


@dataclass(eq=False)
class PaperRandomWalk(ImprovedRandomWalk):
    """The improved random walk as III-A gives it: Eq. 4's step, the memory list, E (Eq. 5)
    and Boltzmann acceptance (Eq. 6, 7) at one temperature T, nothing else.

    The memory list L is the positions this robot has been at (their cells), its own: the
    text keeps no peers' positions in L, nor the spheres a robot sensed. Give it a
    VisitedCells of its own; the brain's holds sensed spheres wider than the longest step,
    in which every draw of Eq. 4 lands. There is no frontier: when every draw is
    remembered, blocked or refused, p stays p (Eq. 7) this step and the robot draws again
    at the next. The text names no cooling, so T = t0 throughout. Eq. 6's sign is the
    maximising one (``boltzmann.py``): the literal exp(-dE / T) exceeds one for every
    worse move, against the text's "with a certain probability".
    """

    shares_memory: ClassVar[bool] = False

    def __post_init__(self) -> None:
        self.schedule = TemperatureSchedule(self.params.t0, 1.0, self.params.t0)

    def next_goal(self, p: Vec, t: float, history: SignalHistory) -> Vec:
        self.memory.add(p)
        return super().next_goal(p, t, history)

    def _exhausted(self, p: Vec, t: float) -> Vec:
        if self.memory.full:
            self.memory.clear()  # L holds every cell: the text's rule would stop the robot for good
        return p


def mantegna_step(beta: float, rng: np.random.Generator) -> float:
    """A Levy-stable step length by Mantegna's algorithm (heavy tail of index ``beta``)."""
    sigma = (
        math.gamma(1 + beta)
        * math.sin(math.pi * beta / 2)
        / (math.gamma((1 + beta) / 2) * beta * 2 ** ((beta - 1) / 2))
    ) ** (1 / beta)
    return abs(rng.normal(0.0, sigma)) / abs(rng.normal()) ** (1 / beta)


@dataclass(eq=False)
class LevyWalk(_Walk):
    """Levy-flight cruise: uniform direction, heavy-tailed step, the shared memory list
    (remembered cells skipped, the nearest unvisited cell when every draw fails); no
    acceptance test.

    Step lengths l >= step_min follow p(l) ~ l^-mu with mu = 2, the optimum of Viswanathan
    et al. (1999) for sparse, revisitable targets; Mantegna's index is beta = mu - 1, so that
    P(l > x) ~ x^-1. Steps are capped at the box's diagonal: longer ones only hit a wall.
    """

    shares_memory: ClassVar[bool] = True
    beta: ClassVar[float] = 1.0

    def _step(self) -> float:
        step_min = self.params.step_min_m
        longest = float(np.linalg.norm(self.knowledge.size))
        return max(min(step_min * mantegna_step(self.beta, self.rng), longest), step_min)

    def next_goal(self, p: Vec, t: float, history: SignalHistory) -> Vec:
        q = next(self._candidates(p, t), None)
        return self._nearest_new(p, t) if q is None else q


@dataclass(eq=False)
class Lawnmower(_Cruise):
    """Boustrophedon lanes along x, spaced so the notice spheres tile the y-z section, split
    into one contiguous block of lanes per robot.

    Blocks go to robots by an optimal assignment (least total distance from each launch
    position to the nearer end of its block); every robot solves the same problem from the
    deployment plan, so they agree without a word. A robot sweeps its own block first from
    the end nearer its launch point, entering each lane where the last one left it (so the
    lanes alternate direction). Then it helps with the rest: the unswept block whose end
    is nearest, swept the same way, until all are done; then the whole plan repeats.
    Without launch positions a robot takes the block of its rank by id (blocks evenly
    spread over the roster) and enters it from where it is at its first goal.
    """

    shares_memory: ClassVar[bool] = True
    robot_id: int = field(kw_only=True)
    roster: tuple[int, ...] = field(kw_only=True)
    launch_positions_m: tuple[tuple[float, float, float], ...] = field(default=(), kw_only=True)

    def __post_init__(self) -> None:
        if self.launch_positions_m and len(self.launch_positions_m) != len(self.roster):
            raise ValueError("launch_positions_m must give one position per robot of the roster")
        self.lanes = self._lanes()
        # more robots than lanes: the extra robots own no block and only help
        split = np.array_split(np.arange(len(self.lanes)), min(len(self.roster), len(self.lanes)))
        self.blocks = [self.lanes[b] for b in split]
        self.waypoints: list[Vec] = []
        self.index = 0
        if self.launch_positions_m:
            starts = np.asarray(self.launch_positions_m, dtype=np.float64)
            me = self.roster.index(self.robot_id)
            self.block = int(assign_blocks(starts, self.blocks)[me])
            self.waypoints = self._plan(starts[me])
        else:
            rank = sorted(self.roster).index(self.robot_id)
            self.block = rank if rank < len(self.blocks) else -1

    def _lanes(self) -> np.ndarray:
        """Every lane as its two ends, (lane, end, xyz), in boustrophedon order over y-z."""
        size = self.knowledge.size
        spacing = self.notice_radius_m * math.sqrt(2.0)  # a square grid: corners within radius
        ys = _centres(size[1], spacing)
        zs = _centres(size[2], spacing)
        x0, x1 = self.knowledge.radius, size[0] - self.knowledge.radius
        lanes = [
            [[x0, y, z], [x1, y, z]]
            for iz, z in enumerate(zs)
            for y in (ys if iz % 2 == 0 else ys[::-1])
        ]
        return np.array(lanes, dtype=np.float64)

    def _plan(self, start: Vec) -> list[Vec]:
        points: list[Vec] = []
        left = list(range(len(self.blocks)))
        here = np.asarray(start, dtype=np.float64)
        nxt = self.block
        while left:
            if nxt < 0:  # the unswept block whose nearer end is nearest
                nxt = left[int(np.argmin([_entry_distance(here, self.blocks[b]) for b in left]))]
            left.remove(nxt)
            sweep = _sweep(self.blocks[nxt], here)
            points.extend(sweep)
            here, nxt = sweep[-1], -1
        return points

    def next_goal(self, p: Vec, t: float, history: SignalHistory) -> Vec:
        if not self.waypoints:
            self.waypoints = self._plan(p)
        q = self.waypoints[self.index % len(self.waypoints)]
        self.index += 1
        return q


def _centres(length: float, spacing: float) -> list[float]:
    n = max(1, math.ceil(length / spacing))
    return [(i + 0.5) * length / n for i in range(n)]


def _block_ends(block: np.ndarray) -> np.ndarray:
    """The four points a block may be entered at: both ends of its first and last lane."""
    return np.concatenate([block[0], block[-1]])


def _entry_distance(p: Vec, block: np.ndarray) -> float:
    return float(np.min(np.linalg.norm(_block_ends(block) - p, axis=1)))


def _sweep(block: np.ndarray, start: Vec) -> list[Vec]:
    """The lane ends of a block in sweep order, entered at its end nearest ``start``
    (reversed if that is the last lane) and each lane at the end its predecessor left."""
    entry = int(np.argmin(np.linalg.norm(_block_ends(block) - start, axis=1)))
    lanes = block if entry < 2 else block[::-1]
    points: list[Vec] = []
    here = _block_ends(block)[entry]
    for ends in lanes:
        near = int(np.argmin(np.linalg.norm(ends - here, axis=1)))
        points += [ends[near], ends[1 - near]]
        here = ends[1 - near]
    return points


def assign_blocks(starts: np.ndarray, blocks: list[np.ndarray]) -> np.ndarray:
    """The block of each robot (rows of ``starts``, roster order; -1 for none) that makes the
    total distance from launch points to the blocks' nearer ends least.

    Ties are broken by roster order: distances count in whole millimetres first, then the
    earlier robot takes the earlier block (sum i * (m - 1 - j) is least for that order).
    Integer costs keep the solution the same on every robot.
    """
    n, m = len(starts), len(blocks)
    mm = np.round([[_entry_distance(s, b) * 1000.0 for b in blocks] for s in starts])
    i, j = np.ogrid[:n, :m]
    cost = mm * (n * m * max(n, m)) + i * (m - 1 - j)  # the tie term totals below one mm
    rows, cols = linear_sum_assignment(cost)
    owned = np.full(n, -1)
    owned[rows] = cols
    return owned
