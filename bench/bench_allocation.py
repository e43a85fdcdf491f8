"""Cost of the fast loop's control step: one ``allocate()`` and one ``Controller.update()``.

Run as ``python -m bench.bench_allocation``. Each case is one call repeated with the same
inputs (the previous command fed back, as the agent does at 50 Hz), so the solver's cache
is warm, as it is in flight: a new set of nozzle constraints costs one cache miss, a few
hundred microseconds, once. Prints a Markdown table of microseconds per call; the best of
RUNS runs counts, the one least disturbed by whatever else shares the machine.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from firmware_py.control import Controller, allocate, setpoints
from protocol.scenario import RobotModel
from protocol.thrusters import encode

RUNS = 3
RUN_SECONDS = 0.25  # 7 cases x RUNS x this is about 5 s
BATCH = 50  # calls between two looks at the clock

MODEL = RobotModel()
LIMIT = math.radians(MODEL.nozzle_yaw_limit_deg)


def allocation_case(force: tuple[float, ...], torque: tuple[float, ...]) -> Callable[[], object]:
    state = {"cmd": None}

    def call() -> object:
        state["cmd"] = allocate(force, torque, thrust_max=MODEL.thrust_max_n,
                                yaw_limit_rad=LIMIT, previous=state["cmd"])  # fmt: skip
        return state["cmd"]

    return call


def controller_case() -> Callable[[], object]:
    ctrl = Controller(MODEL)
    x, v, att, gyro = (10.0, 10.0, 10.0), (0.3, 0.1, 0.0), (0.01, -0.02, 0.3), (0.0, 0.0, 0.01)
    return lambda: ctrl.update(0.02, (30.0, 15.0, 12.0), 0.5, x, v, att, gyro)


def tick_case() -> Callable[[], object]:
    """The whole step: controller, allocation, the four CAN frames encoded."""
    ctrl = Controller(MODEL)
    state = {"cmd": None, "n": 0}
    x, v, att, gyro = (10.0, 10.0, 10.0), (0.3, 0.1, 0.0), (0.01, -0.02, 0.3), (0.0, 0.0, 0.01)

    def call() -> object:
        force, torque = ctrl.update(0.02, (30.0, 15.0, 12.0), 0.5, x, v, att, gyro)
        state["cmd"] = cmd = allocate(force, torque, thrust_max=MODEL.thrust_max_n,
                                      yaw_limit_rad=LIMIT, previous=state["cmd"])  # fmt: skip
        state["n"] += 1
        return [encode(r) for r in setpoints(cmd, state["n"], True)]

    return call


CASES: dict[str, Callable[[], Callable[[], object]]] = {
    "allocate, cruise (2.5 N ahead, yaw torque)": lambda: allocation_case(
        (2.5, 0.3, 0.1), (0.0, 0.0, 0.02)
    ),
    "allocate, station keeping (bias on)": lambda: allocation_case(
        (0.05, -0.03, 0.02), (0.0, 0.0, 0.001)
    ),
    "allocate, braking at the seam": lambda: allocation_case((-2.0, 0.05, 0.0), (0.0, 0.0, 0.03)),
    "allocate, saturated (priority scaling)": lambda: allocation_case(
        (5.0, 2.0, 3.0), (0.0, 0.0, 0.1)
    ),
    "allocate, zero wrench": lambda: allocation_case((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
    "Controller.update": controller_case,
    "tick: update + allocate + 4 CAN frames": tick_case,
}


def microseconds(make: Callable[[], Callable[[], object]]) -> float:
    """Microseconds per call: the best of RUNS runs of RUN_SECONDS each."""
    best = math.inf
    for _ in range(RUNS):
        call = make()
        call()  # warm the cache and the previous command
        done, start = 0, time.perf_counter()
        while (elapsed := time.perf_counter() - start) < RUN_SECONDS:
            for _ in range(BATCH):
                call()
            done += BATCH
        best = min(best, elapsed / done * 1e6)
    return best


def main() -> None:
    print("| case | us per call |")
    print("|---|---:|")
    for name, make in CASES.items():
        print(f"| {name} | {microseconds(make):.0f} |", flush=True)
    print("\nBudget at 50 Hz: 20000 us per tick.")


if __name__ == "__main__":
    main()
