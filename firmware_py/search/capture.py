"""Cooperative capture (III-C): the alliance's robots as the bees of a colony.

A fitness value exists only where a robot has been and measured (Eq. 8). Each member
holds a food source (the best position it measured, its fitness and Limit counter) and
shares it in SHARE frames; one call of ``measured`` ends one iteration for this robot.
Candidates lie within the box one step reaches (Eq. 10) and inside the world; only a
textbook scout re-seeds anywhere in the capture box (where the notice puts the target).

The methods (``METHODS`` in the package names them):
- ``PaperABC`` (``iabc-paper``): the paper's I-ABC as written. An Eq. 10 random start
  point per member; members holding the top half of the alliance's sources (by fitness)
  are vanguard bees searching around their own by Eq. 11 (all three dimensions, k != i);
  the others are backup bees that choose a high-potential source by roulette (Eq. 12)
  and search around it, keeping their find when it beats the chosen source (the role
  exchange); greedy selection; the Limit rule: a vanguard source unimproved for
  ``limit`` iterations that is not the alliance's best is abandoned for a random point
  within one step of a backup robot's source. Fixed one-step box, no signal model.
- ``ImprovedABC`` (``iabc``): ours. As the paper, plus: the one-step box adapts to the
  reading (a fraction of the distance Eq. 1 implies); the signal-model pre-screen on
  (``prescreen``: ``abc_candidates`` draws, the one nearest where Eq. 1, inverted over
  the alliance's readings, puts the target), which ranks as many Eq. 10 draws of the
  whole box beside Eq. 11's (Eq. 11 moves a fraction of the gap between two sources: once
  the members' sources meet, it crawls); members start from where they arrived; a
  backup keeps the better of its own source and its find; sources that have met are
  split by a small random step.
- ``StandardABC`` (``abc``): Karaboga's ABC mapped onto robots. The first ceil(n/2)
  members by id are employed bees, one food source each (SN of them); the others are
  onlookers. An employed bee perturbs one dimension of its source against another
  source; an onlooker chooses a source by roulette on 1/(1+f) (f = -FIT) and improves
  *that* source: its find replaces the source if better, else the source's trial count
  grows, and it tells the owner in a SHARE naming the source. The source with the most
  trials above ``limit`` (SN * D by default) is re-seeded uniformly in the capture box.
- ``ParticleSwarm`` (``pso``): global-best PSO with constriction weights; a particle's
  personal best is its food source, the alliance's best is gbest, and its velocity is
  the move it actually made.
- ``Homing`` (``homing``): no optimiser: head for the signal-model estimate (random
  Eq. 10 points until the readings fix one). The ablation that shows what a bee colony
  adds to the pre-screen.
The pre-screen (``SearchParams.prescreen``) applies to every method with the same rule;
unset, only ``iabc`` (and ``homing``, which is nothing else) use it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from firmware_py.search import roulette
from firmware_py.search.knowledge import Knowledge
from firmware_py.search.surrogate import Readings
from firmware_py.search.types import SearchParams, SignalModel, Vec

DIMENSIONS = 3
ATTEMPTS = 8  # candidate draws tried before a random one, when obstacles block the way


@dataclass(frozen=True)
class Source:
    position: Vec
    fitness: float
    trials: int
    t: float  # when it was measured or received


class Capture:
    """Shared mechanics: the pool of sources, the one-step box, the pre-screen, counting."""

    prescreen_default = False
    adaptive_step = True  # size the one-step box to the reading
    split_met = True  # a step too small to measure anything new is replaced by a small one
    default_limit = 4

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
        self.members: tuple[int, ...] = (robot_id,)  # the alliance, as the brain knows it
        self.own: Source | None = None
        self.peers: dict[int, Source] = {}
        self.iteration = 0
        self.evaluations = 0
        self.role = "employed"
        self.step = params.abc_step_m
        self.prescreen = self.prescreen_default if params.prescreen is None else params.prescreen
        self._jump = False  # this candidate may leave the one-step box (a scout's re-seed)

    @property
    def limit(self) -> int:
        return self.default_limit if self.params.limit is None else self.params.limit

    def adapt_step(self, distance_m: float) -> None:
        """Size the one-step box to the distance the latest reading implies."""
        if not self.adaptive_step:
            return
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
        return centre + self.rng.uniform(-self.step, self.step, size=DIMENSIONS)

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
        """Where to measure next: the method's draws, pre-screened, reachable and clear."""
        for _ in range(ATTEMPTS):
            self._jump = False
            n = self.params.abc_candidates if self.prescreen else 1
            q = self._screen(p, self._propose(p, t, n), t)
            if self.split_met and np.linalg.norm(q - p) < self.params.arrive_m:
                # the sources have met: a step this small would measure nothing new
                q = self.within_step(p, p + self._jitter())
            if self.feasible(p, q):
                self._moved(p, q)
                return q
        q = self.within_step(p, self.box_random(p))
        self._moved(p, q)
        return q

    def _screen(self, p: Vec, draws: list[Vec], t: float) -> Vec:
        """The draw nearest the signal-model estimate (the first when there is none)."""
        reach = self.knowledge.clamp if self._jump else lambda q: self.within_step(p, q)
        moves = [reach(q) for q in draws]
        target = self.readings.locate(self.best(t)[1].position) if len(moves) > 1 else None
        if target is None:
            return moves[0]
        return min(moves, key=lambda q: float(np.linalg.norm(q - target)))

    def _jitter(self) -> Vec:
        v = self.rng.normal(size=DIMENSIONS)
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

    def _eq11(self, pool: list[tuple[int, Source]], base_id: int, base: Source) -> Vec:
        """Eq. 11 in every dimension against a partner k != base, drawn uniformly."""
        k = _partner(pool, base_id, self.rng)
        if k is None:
            return self.box_random(base.position)
        phi = self.rng.uniform(-1.0, 1.0, size=DIMENSIONS)
        return base.position + phi * (base.position - k.position)

    # --- what each method defines
    def _propose(self, p: Vec, t: float, n: int) -> list[Vec]:
        """``n`` candidate positions by the method's rule (the pre-screen picks one)."""
        raise NotImplementedError

    def _moved(self, p: Vec, q: Vec) -> None:
        """The candidate the robot now heads for (PSO keeps it as its velocity)."""

    def _update(self, q: Vec, fit: float, t: float) -> None:
        self.greedy(q, fit, t)


def _partner(
    pool: list[tuple[int, Source]], exclude: int, rng: np.random.Generator
) -> Source | None:
    """A source k != i chosen uniformly (Eq. 11), or None when the pool has no other."""
    others = [s for i, s in pool if i != exclude]
    return others[int(rng.integers(len(others)))] if others else None


class PaperABC(Capture):
    """The paper's I-ABC as written (see the module docstring)."""

    adaptive_step = False
    split_met = False

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self._chosen: Source | None = None  # the source a backup bee searches around
        self._random_start = True  # its first candidate is an Eq. 10 random point

    def _propose(self, p: Vec, t: float, n: int) -> list[Vec]:
        assert self.own is not None
        self._chosen = None
        if self._random_start:
            self.role = "start"  # the N random start points (Eq. 10)
            return [self.box_random(p) for _ in range(n)]
        pool = self.pool(t)
        high = pool[: math.ceil(len(pool) / 2)]
        best_id = pool[0][0]
        if self.own.trials >= self.limit and best_id != self.id:
            self.role = "scout"
            backups = [s for i, s in pool[len(high) :] if i != self.id]
            centre = backups[int(self.rng.integers(len(backups)))].position if backups else p
            return [self.box_random(centre) for _ in range(n)]
        if any(i == self.id for i, _ in high):
            self.role, base_id, base = "employed", self.id, self.own
        else:
            self.role = "onlooker"
            j = roulette.choose([s.fitness for _, s in high], self.rng)
            base_id, base = high[j]
            self._chosen = base
        return [self._eq11(pool, base_id, base) for _ in range(n)]

    def _update(self, q: Vec, fit: float, t: float) -> None:
        assert self.own is not None
        if self.role in ("start", "scout"):
            self.own = Source(q, fit, 0, t)  # a new source outright
            self._random_start = False
        elif self.role == "onlooker" and self._chosen is not None:
            # the backup bee's greedy test is against the source it chose
            if fit > self._chosen.fitness:
                self.own = Source(q, fit, 0, t)
            else:
                self.own = replace(self.own, trials=self.own.trials + 1)
        else:
            self.greedy(q, fit, t)


class ImprovedABC(PaperABC):
    """Ours: the paper's I-ABC with the additions the module docstring lists."""

    prescreen_default = True
    adaptive_step = True
    split_met = True

    def start(self, p: Vec, fit: float, t: float) -> None:
        super().start(p, fit, t)
        self._random_start = False  # it starts from where it arrived

    def _propose(self, p: Vec, t: float, n: int) -> list[Vec]:
        draws = super()._propose(p, t, n)
        if self.prescreen and self.role in ("employed", "onlooker") and len(self.pool(t)) > 1:
            # alone, Eq. 11 already falls back to Eq. 10 (no partner to move against)
            assert self.own is not None
            base = self._chosen if self._chosen is not None else self.own
            draws += [self.box_random(base.position) for _ in range(n)]
        return draws

    def _update(self, q: Vec, fit: float, t: float) -> None:
        if self.role == "scout":
            self.own = Source(q, fit, 0, t)
        else:
            self.greedy(q, fit, t)


def karaboga_fit(fitness: float) -> float:
    """Karaboga's selection fitness for a cost f = -FIT: 1/(1+f) if f >= 0 else 1 + |f|."""
    f = -fitness
    return 1.0 / (1.0 + f) if f >= 0 else 1.0 + abs(f)


class StandardABC(Capture):
    """Karaboga's ABC on robots (see the module docstring)."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self.sources: dict[int, Source] = {}  # employed robot id -> its food source
        self._target: int | None = None  # the source this robot's candidate works on

    @property
    def employed(self) -> tuple[int, ...]:
        ids = sorted(self.members)
        return tuple(ids[: math.ceil(len(ids) / 2)])

    @property
    def limit(self) -> int:
        if self.params.limit is not None:
            return self.params.limit
        return len(self.employed) * DIMENSIONS  # Karaboga's SN * D

    def start(self, p: Vec, fit: float, t: float) -> None:
        super().start(p, fit, t)
        if self.id in self.employed:
            self.sources.setdefault(self.id, self.own)  # type: ignore[arg-type]

    def pool(self, t: float) -> list[tuple[int, Source]]:
        """The employed robots' food sources, best first; the robot's own best measurement
        too while it knows no source (an onlooker that has heard nothing yet)."""
        assert self.own is not None
        live = set(self.employed)
        age = self.params.share_max_age_s
        entries = [
            (i, s)
            for i, s in self.sources.items()
            if i in live and (i == self.id or t - s.t <= age)
        ]
        return sorted(entries or [(self.id, self.own)], key=lambda e: (-e[1].fitness, e[0]))

    def on_share(
        self, src: int, position: Vec, fitness: float, trials: int, t: float, source: int = 0
    ) -> None:
        if src == self.id:
            return
        pos = np.asarray(position, dtype=np.float64)
        self.readings.add(pos, fitness)
        owner = source or src
        if owner not in self.employed:
            return  # an onlooker's own measurements are no food source
        held = self.sources.get(owner)
        if held is not None and fitness <= held.fitness and (source or owner == self.id):
            # an onlooker's failed try of a source: one more trial, the source unchanged
            self.sources[owner] = replace(held, trials=max(held.trials, trials), t=t)
        elif owner != self.id or held is not None:
            self.sources[owner] = Source(pos, fitness, 0 if source else trials, t)
        if owner == self.id and owner in self.sources:
            self.own = self.sources[owner]  # an onlooker improved (or tried) my source

    def shared(self) -> tuple[Source, int]:
        assert self.own is not None
        j = self._target
        if j is not None and j != self.id and j in self.sources:
            return self.sources[j], j  # an onlooker reports on the source it worked
        return self.sources.get(self.id, self.own), 0

    def _propose(self, p: Vec, t: float, n: int) -> list[Vec]:
        assert self.own is not None
        pool = self.pool(t)
        employed = self.employed
        self._target = None
        if self.id in employed:
            mine = self.sources.setdefault(self.id, self.own)
            most = max(pool, key=lambda e: (e[1].trials, -e[0]))
            if most[0] == self.id and mine.trials > self.limit:
                self.role, self._target, self._jump = "scout", self.id, True
                return [self._anywhere() for _ in range(n)]
            self.role, base_id, base = "employed", self.id, mine
        else:
            self.role = "onlooker"
            j = roulette.choose([karaboga_fit(s.fitness) for _, s in pool], self.rng)
            base_id, base = pool[j]
        self._target = base_id
        return [self._one_dimension(pool, base_id, base) for _ in range(n)]

    def _anywhere(self) -> Vec:
        """A scout's re-seed: uniform in the capture box (the notice radius around the
        notice position), within the world."""
        return self.knowledge.clamp(
            self.centre + self.rng.uniform(-self.reach_m, self.reach_m, size=DIMENSIONS)
        )

    def _one_dimension(self, pool: list[tuple[int, Source]], base_id: int, base: Source) -> Vec:
        k = _partner(pool, base_id, self.rng)
        if k is None:
            return self.box_random(base.position)  # a lone source: nothing to move against
        q = base.position.copy()
        d = int(self.rng.integers(DIMENSIONS))
        q[d] += self.rng.uniform(-1.0, 1.0) * (base.position[d] - k.position[d])
        return q

    def _update(self, q: Vec, fit: float, t: float) -> None:
        assert self.own is not None
        if fit > self.own.fitness:
            self.own = Source(q, fit, 0, t)  # this robot's best measurement, for the lock
        j = self._target
        if j is None:
            return
        old = self.sources.get(j)
        if self.role == "scout" or old is None or fit > old.fitness:
            self.sources[j] = Source(q, fit, 0, t)
        else:
            self.sources[j] = replace(old, trials=old.trials + 1, t=t)
        if j == self.id:
            self.own = self.sources[j]


class ParticleSwarm(Capture):
    """Global-best PSO with constriction weights (``pso_inertia``, ``pso_acceleration``).
    A particle's personal best is its food source; the alliance's best is gbest."""

    split_met = False  # a particle at gbest slows down by itself; no extra random steps

    def start(self, p: Vec, fit: float, t: float) -> None:
        super().start(p, fit, t)
        self.velocity = self.rng.uniform(-self.step, self.step, size=DIMENSIONS)

    def _propose(self, p: Vec, t: float, n: int) -> list[Vec]:
        assert self.own is not None
        _, gbest = self.best(t)
        w, c = self.params.pso_inertia, self.params.pso_acceleration
        out = []
        for _ in range(n):
            r1, r2 = self.rng.random(DIMENSIONS), self.rng.random(DIMENSIONS)
            v = w * self.velocity + c * r1 * (self.own.position - p) + c * r2 * (gbest.position - p)
            out.append(p + np.clip(v, -self.step, self.step))
        return out

    def _moved(self, p: Vec, q: Vec) -> None:
        self.velocity = q - p  # the move made, clipping and pre-screen included


class Homing(Capture):
    """Head for the signal-model estimate; random Eq. 10 points until there is one."""

    prescreen_default = True

    def _propose(self, p: Vec, t: float, n: int) -> list[Vec]:
        assert self.own is not None
        self.role = "homing"
        _, best = self.best(t)
        target = self.readings.locate(best.position)
        if target is None:
            return [self.box_random(best.position)]
        return [target]
