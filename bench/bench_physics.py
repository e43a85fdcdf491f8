"""Step rate of the rigid-body physics (``sim_bridge.world.physics``), in one thread.

Run as ``python -m bench.bench_physics``. Two ways of driving it:

- steps only: the jets set once (every nozzle tangential, so each robot spins in place
  and touches nothing), then ``advance`` tick after tick: the cost of ``step`` alone.
- as the bridge: every 20 ms (its 50 Hz tick) every robot gets a new jet command, thrust
  and nozzle yaw swinging so that the nozzles slew all the time (each change re-evaluates
  ``protocol.vehicle.wrench``), then the tick's whole steps (eight at 400 Hz).

Cases: the paper's six robots and fifty robots among the obstacles of ``obstacles.toml``,
free in the water, and the six held against a wall (the contact path on every step).
Prints a Markdown table; the best of RUNS runs counts, the one least disturbed by
whatever else shares the machine.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import msgspec
import numpy as np

from protocol.scenario import Robot, Scenario, load_scenario
from protocol.vehicle import JET_AZIMUTH_RAD
from sim_bridge.world.physics import Physics

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
RATE_HZ = 400.0
TICK_S = 0.02
RUNS = 3
RUN_SECONDS = 0.8  # wall time per run: 3 cases x 2 drives x RUNS x this is about 15 s
MAX_SIM_S = 60.0  # the meandering robots wander less than 4 m in this time


def fifty() -> Scenario:
    """obstacles.toml with 50 robots on a 10 x 5 grid at 90 m depth, clear of everything."""
    sc = load_scenario(SCENARIOS / "obstacles.toml")
    robots = [
        Robot(id=i + 1, position_m=(5.0 + 10.0 * (i % 10), 5.0 + 10.0 * (i // 10), 90.0))
        for i in range(50)
    ]
    return msgspec.structs.replace(sc, robots=robots)


def at_wall(sc: Scenario) -> Scenario:
    """The robots of ``sc`` moved to the -x wall, facing it (yaw 180): thrust pushes in."""
    r = sc.robot_model.radius_m
    robots = [msgspec.structs.replace(rb, position_m=(r, 5.0 + 3.0 * i, 10.0), yaw_deg=180.0)
              for i, rb in enumerate(sc.robots)]  # fmt: skip
    return msgspec.structs.replace(sc, robots=robots)


def steps_only(ph: Physics) -> Callable[[], int]:
    for i in range(ph.n):
        ph.command(i, [0.5] * 4, JET_AZIMUTH_RAD + np.pi / 2, [0.0] * 4)
    return lambda: ph.advance(TICK_S)


def as_bridge(ph: Physics) -> Callable[[], int]:
    phase = np.arange(ph.n)[:, None] + np.arange(4)[None, :]
    pitch = np.zeros((ph.n, 4))

    def tick() -> int:
        thrust = 0.5 + 0.5 * np.sin(0.2 * ph.t + phase)
        yaw = 2.5 * np.sin(0.3 * ph.t + phase)
        for i in range(ph.n):
            ph.command(i, thrust[i], yaw[i], pitch[i])
        return ph.advance(TICK_S)

    return tick


def rate(sc: Scenario, drive: Callable[[Physics], Callable[[], int]], free: bool) -> float:
    """Best steps per wall second over RUNS fresh runs."""
    best = 0.0
    for _ in range(RUNS):
        ph = Physics(sc, RATE_HZ)
        tick = drive(ph)
        steps, start = 0, time.perf_counter()
        while (elapsed := time.perf_counter() - start) < RUN_SECONDS and ph.t < MAX_SIM_S:
            steps += tick()
        best = max(best, steps / elapsed)
        assert not free or ph.collision_count.sum() == 0, "a free robot touched something"
    return best


def main() -> None:
    paper = load_scenario(SCENARIOS / "paper.toml")
    print(
        "| robots | case | physics rate | steps only: steps/s | us/step | real-time factor "
        "| as the bridge: steps/s | us/step | real-time factor |"
    )
    print("|---:|---|---:|---:|---:|---:|---:|---:|---:|")
    for label, sc in (("free", paper), ("free", fifty()), ("on a wall", at_wall(paper))):
        cells = [f"{len(sc.robots)}", label, f"{RATE_HZ:.0f} Hz"]
        for drive in (steps_only, as_bridge):
            r = rate(sc, drive, label == "free")
            cells += [f"{r:,.0f}", f"{1e6 / r:.1f}", f"{r / RATE_HZ:.0f}x"]
        print("| " + " | ".join(cells) + " |")
    print(f"\n(one Python thread; the best of {RUNS} runs of {RUN_SECONDS:g} s wall time each)")


if __name__ == "__main__":
    main()
