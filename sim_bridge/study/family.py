"""A random family of scenarios: the base scenario's world, signal and limits, with
robots, targets and obstacles placed anew from a seed (the paper's assumption c:
"the positions of AUV, obstacles, and search targets are randomly generated")."""

from __future__ import annotations

import msgspec
import numpy as np

from protocol.scenario import Obstacle, Robot, Scenario, Target
from protocol.scenario.checks import check


def random_placement(
    base: Scenario,
    seed: int,
    obstacles: int = 5,
    obstacle_radius_m: tuple[float, float] = (3.0, 8.0),
    clearance_m: float = 2.0,
) -> Scenario:
    """``base`` with as many robots and targets as it has, and ``obstacles`` spheres, all
    placed uniformly at random, none inside an obstacle, robots apart, checked."""
    rng = np.random.default_rng(seed)
    size = np.asarray(base.world.size_m)
    margin = base.robot_model.radius_m + clearance_m
    obst: list[Obstacle] = []
    while len(obst) < obstacles:
        r = float(rng.uniform(*obstacle_radius_m))
        c = rng.uniform(r, size - r)
        obst.append(Obstacle(center_m=tuple(map(float, c)), radius_m=r))

    def free_point(taken: list[np.ndarray]) -> np.ndarray:
        while True:
            p = rng.uniform(margin, size - margin)
            if all(np.linalg.norm(p - o.center_m) > o.radius_m + margin for o in obst) and all(
                np.linalg.norm(p - q) > 2 * margin for q in taken
            ):
                return p

    placed: list[np.ndarray] = []
    robots = []
    for r in base.robots:
        p = free_point(placed)
        placed.append(p)
        robots.append(Robot(id=r.id, position_m=tuple(map(float, p))))
    targets = [Target(position_m=tuple(map(float, free_point([])))) for _ in base.targets]
    sc = msgspec.structs.replace(
        base,
        name=f"{base.name}-random-{seed}",
        seed=seed,
        robots=robots,
        targets=targets,
        obstacles=obst,
        faults=[],
    )
    check(sc)
    return sc
