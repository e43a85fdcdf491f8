"""Seeded families of scenarios: a base scenario's signal, sensors and limits, with a world,
robots, targets and obstacles made anew from each run's seed (the paper's assumption c:
"the positions of AUV, obstacles, and search targets are randomly generated").

``FAMILIES`` names them for ``asr-swarm study --family``:
- ``paper``: the base scenario as written; runs differ only in their noise and choices;
- ``random``: the base world, robots, targets and 5 obstacles placed uniformly;
- ``wide-shallow``: twice as wide and long, a fifth as deep (at least 20 m), twice the
  robots, one target more;
- ``cluttered``: the base world with 25 obstacles;
- ``clustered``: the robots launched together near one surface corner (as a real
  deployment from one boat does), the targets at least half the world away from there.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import msgspec
import numpy as np

from protocol.scenario import Obstacle, Robot, Scenario, Target
from protocol.scenario.checks import check


@dataclass(frozen=True)
class Layout:
    """How a family member is drawn from the base scenario."""

    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)  # of the world's size
    min_depth_m: float = 0.0
    robots_factor: int = 1
    extra_targets: int = 0
    obstacles: int = 5
    obstacle_radius_m: tuple[float, float] = (3.0, 8.0)
    clustered_launch: bool = False


LAYOUTS = {
    "random": Layout(),
    "wide-shallow": Layout(
        scale=(2.0, 2.0, 0.2), min_depth_m=20.0, robots_factor=2, extra_targets=1
    ),
    "cluttered": Layout(obstacles=25),
    "clustered": Layout(clustered_launch=True),
}
LAUNCH_SPREAD_M = 4.0  # a clustered launch: within this of the launch point, each axis
CLEARANCE_M = 2.0


def place(base: Scenario, seed: int, layout: Layout, name: str) -> Scenario:
    """A member of a family: ``base`` with the world, robots, targets and obstacles drawn
    from ``seed`` by ``layout``, none inside an obstacle, robots apart, checked."""
    rng = np.random.default_rng(seed)
    size = np.asarray(base.world.size_m) * layout.scale
    size[2] = max(size[2], min(layout.min_depth_m, base.world.size_m[2]))
    margin = base.robot_model.radius_m + CLEARANCE_M
    lo_r, hi_r = layout.obstacle_radius_m
    hi_r = min(hi_r, float(size.min()) / 4)
    obst: list[Obstacle] = []
    while len(obst) < layout.obstacles:
        r = float(rng.uniform(min(lo_r, hi_r), hi_r))
        c = rng.uniform(r, size - r)
        obst.append(Obstacle(center_m=tuple(map(float, c)), radius_m=r))

    def free(p: np.ndarray, taken: list[np.ndarray]) -> bool:
        return all(np.linalg.norm(p - o.center_m) > o.radius_m + margin for o in obst) and all(
            np.linalg.norm(p - q) > 2 * margin for q in taken
        )

    def draw(lo: np.ndarray, hi: np.ndarray, taken: list[np.ndarray]) -> np.ndarray:
        while True:
            p = rng.uniform(lo, hi)
            if free(p, taken):
                return p

    everywhere = (np.full(3, margin), size - margin)
    launch = np.array([margin, margin, margin])
    near = (launch, launch + 2 * LAUNCH_SPREAD_M)
    ids = [r.id for r in base.robots]
    ids += [max(ids) + 1 + i for i in range(len(ids) * (layout.robots_factor - 1))]
    placed: list[np.ndarray] = []
    robots = []
    for rid in ids:
        p = draw(*(near if layout.clustered_launch else everywhere), placed)
        placed.append(p)
        robots.append(Robot(id=rid, position_m=tuple(map(float, p))))
    targets = []
    far = 0.5 * float(np.linalg.norm(size)) if layout.clustered_launch else 0.0
    while len(targets) < len(base.targets) + layout.extra_targets:
        p = draw(*everywhere, [])
        if np.linalg.norm(p - launch) >= far:
            targets.append(Target(position_m=tuple(map(float, p))))
    sc = msgspec.structs.replace(
        base,
        name=f"{base.name}-{name}-{seed}",
        seed=seed,
        world=msgspec.structs.replace(base.world, size_m=tuple(map(float, size))),
        robots=robots,
        targets=targets,
        obstacles=obst,
        faults=[],
    )
    check(sc)
    return sc


def random_placement(base: Scenario, seed: int) -> Scenario:
    """The ``random`` family: the base world, everything placed anew."""
    return place(base, seed, LAYOUTS["random"], "random")


def _family(name: str) -> Callable[[Scenario, int], Scenario]:
    layout = LAYOUTS[name]
    return lambda base, seed: place(base, seed, layout, name)


FAMILIES: dict[str, Callable[[Scenario, int], Scenario]] = {
    "paper": lambda base, seed: base,
    **{name: _family(name) for name in LAYOUTS},
}
