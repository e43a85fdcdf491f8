"""Cooperative capture (III-C): the alliance's robots as the bees of a colony.

Each member holds one food source: the best position it has measured, with its fitness
(Eq. 8) and Limit counter. Members share their sources in SHARE frames; one call of
``measured`` ends one iteration (one ABC cycle) for this robot. Candidates are always
within the box one step can reach (Eq. 10) and inside the world.

``ImprovedABC`` is the paper's method, as we read it:
- roles follow fitness: every iteration the alliance's sources are ranked; members
  holding the top half (the high-potential positions) search around their own source
  as employed ("vanguard") bees, the others act as onlookers ("backup" bees) and choose
  a high-potential source by roulette (Eq. 12);
- neighbourhood search by Eq. 11 in all three dimensions, with k != i;
- self-adaptive location selection (the paper names it without defining it; this is
  our reading): a bee draws ``abc_candidates`` positions by Eq. 11 and goes to the one
  the alliance's own readings rate best, the one nearest the point where Eq. 1,
  inverted, puts the target (``surrogate.py``); with too few readings it takes the
  first draw, which is plain Eq. 11. The one-step box itself adapts to the reading
  (``adapt_step``) in every method;
- greedy selection against the robot's remembered source;
- the Limit rule: a source unimproved for ``limit`` iterations that is not the
  alliance's best is abandoned for a random position within one step of a backup
  robot's source (the paper's "random search from a spare AUV").

``StandardABC`` (Karaboga) and ``ParticleSwarm`` differ only where the issue names.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from firmware_py.search import roulette
from firmware_py.search.knowledge import Knowledge
from firmware_py.search.surrogate import Readings
from firmware_py.search.types import SearchParams, SignalModel, Vec


@dataclass(frozen=True)
class Source:
    position: Vec
    fitness: float
    trials: int
    t: float  # when it was measured or received


class Capture:
    """Shared mechanics: the pool of sources, the one-step box, iteration counting."""

    def __init__(
        self,
        robot_id: int,
        knowledge: Knowledge,
        params: SearchParams,
        rng: np.random.Generator,
        signal: SignalModel,
        centre: Vec,
        reach_m: float,
    ) -> None:
        self.id = robot_id
        self.signal = signal
        self.readings = Readings(signal)
        self.knowledge, self.params, self.rng = knowledge, params, rng
        # The capture box: the target lies within reach_m (the notice radius) of centre,
        # where the alliance's target was noticed.
        self.centre = np.array(centre, dtype=np.float64)
        self.reach_m = reach_m
        self.own: Source | None = None
        self.peers: dict[int, Source] = {}
        self.iteration = 0
        self.evaluations = 0
        self.role = "employed"
        self.step = params.abc_step_m

    def adapt_step(self, distance_m: float) -> None:
        """Size the one-step box to the distance the latest reading implies."""
        prm = self.params
        self.step = min(max(prm.abc_step_fraction * distance_m, prm.abc_step_min_m), prm.abc_step_m)

    # --- the pool
    def start(self, p: Vec, fit: float, t: float) -> None:
        self.own = Source(np.array(p, dtype=np.float64), fit, 0, t)
        self.evaluations += 1

    def observe(self, p: Vec, s: float) -> None:
        """A reading taken on the way (every step, not only at candidates)."""
        self.readings.add(p, s)

    def shared(self) -> tuple[Source, int]:
        """What this robot's SHARE carries: a source, and whose it is (0: its own)."""
        assert self.own is not None
        return self.own, 0

    def on_share(
        self, src: int, position: Vec, fitness: float, trials: int, t: float, source: int = 0
    ) -> None:
        if src != self.id:
            pos = np.asarray(position, dtype=np.float64)
            self.peers[src] = Source(pos, fitness, trials, t)
            self.readings.add(pos, fitness)

    def pool(self, t: float) -> list[tuple[int, Source]]:
        """Own source and the peers' fresh ones, best first (ties: lower id)."""
        assert self.own is not None
        fresh = [(i, s) for i, s in self.peers.items() if t - s.t <= self.params.share_max_age_s]
        return sorted([(self.id, self.own), *fresh], key=lambda e: (-e[1].fitness, e[0]))

    def best(self, t: float) -> tuple[int, Source]:
        return self.pool(t)[0]

    # --- candidates
    def box_random(self, centre: Vec) -> Vec:
        """Eq. 10: a uniform point of the box one step reaches from ``centre``."""
        return centre + self.rng.uniform(-self.step, self.step, size=3)

    def within_step(self, p: Vec, q: Vec) -> Vec:
        """Shorten the move p -> q, keeping its direction, to fit the one-step box."""
        d = q - p
        longest = float(np.max(np.abs(d)))
        if longest > self.step:
            d *= self.step / longest
        return self.knowledge.clamp(p + d)

    def feasible(self, p: Vec, q: Vec) -> bool:
        return not self.knowledge.path_blocked(p, q, self.knowledge.radius + 0.5)

    def next_candidate(self, p: Vec, t: float) -> Vec:
        for _ in range(8):
            q = self.within_step(p, self._propose(p, t))
            if np.linalg.norm(q - p) < self.params.arrive_m:
                # the sources have met: a step this small would measure nothing new
                q = self.within_step(p, p + self._jitter())
            if self.feasible(p, q):
                return q
        return self.within_step(p, self.box_random(p))

    def _jitter(self) -> Vec:
        v = self.rng.normal(size=3)
        return v / np.linalg.norm(v) * 2 * self.params.arrive_m

    def measured(self, q: Vec, fit: float, t: float) -> None:
        """The robot reached its candidate and measured FIT there: one iteration."""
        assert self.own is not None
        self.evaluations += 1
        self.iteration += 1
        self._update(np.array(q, dtype=np.float64), fit, t)

    def greedy(self, q: Vec, fit: float, t: float) -> None:
        """Keep the better of the remembered source and the new position."""
        assert self.own is not None
        if fit > self.own.fitness:
            self.own = Source(q, fit, 0, t)
        else:
            self.own = replace(self.own, trials=self.own.trials + 1)

    # --- what each algorithm defines
    def _propose(self, p: Vec, t: float) -> Vec:
        raise NotImplementedError

    def _update(self, q: Vec, fit: float, t: float) -> None:
        self.greedy(q, fit, t)


def _partner(
    pool: list[tuple[int, Source]], exclude: int, rng: np.random.Generator
) -> Source | None:
    """A source k != i chosen uniformly (Eq. 11), or None when the pool has no other."""
    others = [s for i, s in pool if i != exclude]
    return others[int(rng.integers(len(others)))] if others else None


class ImprovedABC(Capture):
    def _propose(self, p: Vec, t: float) -> Vec:
        assert self.own is not None
        pool = self.pool(t)
        high = pool[: math.ceil(len(pool) / 2)]
        best_id = pool[0][0]
        if self.own.trials >= (self.params.limit or 4) and best_id != self.id:
            self.role = "scout"
            backups = [s for i, s in pool[len(high) :] if i != self.id]
            centre = backups[int(self.rng.integers(len(backups)))].position if backups else p
            return self.box_random(centre)
        if any(i == self.id for i, _ in high):
            self.role, base_id, base = "employed", self.id, self.own
        else:
            self.role = "onlooker"
            j = roulette.choose([s.fitness for _, s in high], self.rng)
            base_id, base = high[j]
        draws = [self._eq11(pool, base_id, base) for _ in range(self.params.abc_candidates)]
        target = self.readings.locate(self.best(t)[1].position) if len(draws) > 1 else None
        if target is None:
            return draws[0]
        return min(draws, key=lambda q: float(np.linalg.norm(self.within_step(p, q) - target)))

    def _eq11(self, pool: list[tuple[int, Source]], base_id: int, base: Source) -> Vec:
        k = _partner(pool, base_id, self.rng)
        if k is None:
            return self.box_random(base.position)
        phi = self.rng.uniform(-1.0, 1.0, size=3)
        return base.position + phi * (base.position - k.position)

    def _update(self, q: Vec, fit: float, t: float) -> None:
        if self.role == "scout":
            self.own = Source(q, fit, 0, t)  # the abandoned source is replaced outright
        else:
            self.greedy(q, fit, t)


def karaboga_fit(fitness: float) -> float:
    """Karaboga's selection fitness for a cost f = -FIT: 1/(1+f) if f >= 0 else 1 + |f|."""
    f = -fitness
    return 1.0 / (1.0 + f) if f >= 0 else 1.0 + abs(f)


class StandardABC(Capture):
    """Karaboga's ABC: fixed roles (first half of the alliance by id employed), one
    dimension perturbed per candidate, roulette on 1/(1+f), at most one scout a cycle."""

    def _propose(self, p: Vec, t: float) -> Vec:
        assert self.own is not None
        pool = self.pool(t)
        members = sorted(i for i, _ in pool)
        employed = set(members[: math.ceil(len(members) / 2)])
        worst = max(pool, key=lambda e: (e[1].trials, -e[0]))
        if worst[0] == self.id and self.own.trials > (self.params.limit or 4):
            self.role = "scout"
            return self.box_random(p)
        if self.id in employed:
            self.role, base_id, base = "employed", self.id, self.own
        else:
            self.role = "onlooker"
            sources = [(i, s) for i, s in pool if i in employed] or pool
            j = roulette.choose([karaboga_fit(s.fitness) for _, s in sources], self.rng)
            base_id, base = sources[j]
        k = _partner(pool, base_id, self.rng)
        if k is None:
            return self.box_random(base.position)
        q = base.position.copy()
        d = int(self.rng.integers(3))
        q[d] += self.rng.uniform(-1.0, 1.0) * (base.position[d] - k.position[d])
        return q

    def _update(self, q: Vec, fit: float, t: float) -> None:
        if self.role == "scout":
            self.own = Source(q, fit, 0, t)
        else:
            self.greedy(q, fit, t)


class ParticleSwarm(Capture):
    """Global-best PSO with constriction weights: w = 0.7298, c1 = c2 = 1.4962.
    A particle's personal best is its food source; the alliance's best is gbest."""

    w, c1, c2 = 0.7298, 1.4962, 1.4962

    def start(self, p: Vec, fit: float, t: float) -> None:
        super().start(p, fit, t)
        self.velocity = self.rng.uniform(-self.step, self.step, size=3)

    def _propose(self, p: Vec, t: float) -> Vec:
        assert self.own is not None
        _, gbest = self.best(t)
        r1, r2 = self.rng.random(3), self.rng.random(3)
        v = (
            self.w * self.velocity
            + self.c1 * r1 * (self.own.position - p)
            + self.c2 * r2 * (gbest.position - p)
        )
        self.velocity = np.clip(v, -self.step, self.step)
        return p + self.velocity
