"""Cruise strategies: where a robot goes next while no target is known (III-A).

``ImprovedRandomWalk`` is the paper's; ``LevyWalk`` and ``Lawnmower`` are baselines with
the same interface. Each returns the next goal from the robot's own knowledge.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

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

    def reset(self) -> None:
        """A new cruise begins (at the start, or after an alliance dissolves)."""

    def _clear(self, p: Vec, q: Vec) -> bool:
        return not self.knowledge.path_blocked(p, q, self.knowledge.radius + 0.5)


@dataclass(eq=False)
class ImprovedRandomWalk(_Cruise):
    """Random direction and step (Eq. 4), skipping remembered cells, Boltzmann acceptance."""

    proposed: int = 0
    rejected: int = 0

    def __post_init__(self) -> None:
        prm = self.params
        self.schedule = TemperatureSchedule(prm.t0, prm.t_decay, prm.t_min)

    def reset(self) -> None:
        self.schedule.reset()

    def next_goal(self, p: Vec, t: float, history: SignalHistory) -> Vec:
        prm = self.params
        e_here = evaluation(p, t, history, self.knowledge, prm)
        for _ in range(prm.proposals):
            step = self.rng.uniform(prm.step_min_m, prm.step_max_m)
            q = self.knowledge.clamp(p + random_direction(self.rng) * step)
            if q in self.memory or not self._clear(p, q):
                continue  # the memory list: never step to a remembered cell
            self.proposed += 1
            d_e = evaluation(q, t, history, self.knowledge, prm) - e_here
            if accept(d_e, self.schedule.temperature, self.rng.random()):
                self.schedule.cool()
                return q
            self.rejected += 1  # p stays p (Eq. 7): draw again
        # Every draw was remembered, blocked or refused: head for the nearest new cell.
        if self.memory.full:
            self.memory.clear()  # the whole box is covered: start a fresh sweep
        peers = self.knowledge.peer_positions(t, prm.peer_memory_s)
        target = self.memory.nearest_unvisited(p, peers)
        assert target is not None
        return self.knowledge.clamp(target)


def mantegna_step(beta: float, rng: np.random.Generator) -> float:
    """A Levy-stable step length by Mantegna's algorithm (heavy tail of index ``beta``)."""
    sigma = (
        math.gamma(1 + beta)
        * math.sin(math.pi * beta / 2)
        / (math.gamma((1 + beta) / 2) * beta * 2 ** ((beta - 1) / 2))
    ) ** (1 / beta)
    return abs(rng.normal(0.0, sigma)) / abs(rng.normal()) ** (1 / beta)


@dataclass(eq=False)
class LevyWalk(_Cruise):
    """Levy-flight cruise: uniform direction, heavy-tailed step; no memory, no acceptance."""

    beta = 1.5

    def next_goal(self, p: Vec, t: float, history: SignalHistory) -> Vec:
        prm = self.params
        longest = float(np.linalg.norm(self.knowledge.size))
        q = p
        for _ in range(prm.proposals):
            step = min(prm.step_min_m * mantegna_step(self.beta, self.rng), longest)
            step = max(step, prm.step_min_m)
            q = self.knowledge.clamp(p + random_direction(self.rng) * step)
            if self._clear(p, q):
                break
        return q


@dataclass(eq=False)
class Lawnmower(_Cruise):
    """Boustrophedon lanes along x, spaced so the notice spheres tile the y-z section,
    split into contiguous blocks among the roster; a robot then sweeps the others' lanes."""

    robot_id: int = field(kw_only=True)
    roster: tuple[int, ...] = field(kw_only=True)
    notice_radius_m: float = field(kw_only=True)

    def __post_init__(self) -> None:
        self.waypoints = self._plan(self.robot_id, self.roster, self.notice_radius_m)
        self.index = 0

    def _plan(self, robot_id: int, roster: tuple[int, ...], radius: float) -> list[Vec]:
        size = self.knowledge.size
        spacing = radius * math.sqrt(2.0)  # a square grid of lanes: corners within radius
        ys = _centres(size[1], spacing)
        zs = _centres(size[2], spacing)
        lanes: list[tuple[float, float]] = []
        for iz, z in enumerate(zs):
            for y in ys if iz % 2 == 0 else ys[::-1]:
                lanes.append((y, z))
        x0, x1 = self.knowledge.radius, size[0] - self.knowledge.radius
        ranked = sorted(roster)
        blocks = np.array_split(np.arange(len(lanes)), len(ranked))
        mine = blocks[ranked.index(robot_id)]
        start = int(mine[0]) if len(mine) else 0
        order = [*range(start, len(lanes)), *range(start)]
        points: list[Vec] = []
        for n, lane in enumerate(order):
            y, z = lanes[lane]
            ends = (x0, x1) if n % 2 == 0 else (x1, x0)
            points.extend(np.array([x, y, z]) for x in ends)
        return points

    def next_goal(self, p: Vec, t: float, history: SignalHistory) -> Vec:
        q = self.waypoints[self.index % len(self.waypoints)]
        self.index += 1
        return q


def _centres(length: float, spacing: float) -> list[float]:
    n = max(1, math.ceil(length / spacing))
    return [(i + 0.5) * length / n for i in range(n)]
