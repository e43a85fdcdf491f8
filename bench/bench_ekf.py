"""Cost and accuracy of the navigation EKF (``firmware_py.estimation.NavEkf``).

Run as ``python -m bench.bench_ekf``. Uses the truth simulator of ``tests/test_ekf.py``
(a circle at 0.4 m/s in 3D; the scenario's default sensor noise), so the figures are
those the tests assert on. Prints:

- predict: microseconds per ``predict`` call (one 100 Hz IMU reading), with the filter
  propagating every 20 ms (the agent's 50 Hz fast loop) and at every reading (100 Hz),
  and the share of one CPU that costs;
- a late fix: one ``update_fix`` that rewinds to its measurement time and replays the
  steps since, for several delays;
- the position error of a 300 s run (fixes 0.1 s late) and of the same run with 2 s.

The best of RUNS repetitions counts, the one least disturbed by the rest of the machine.
"""

from __future__ import annotations

import copy
import importlib.util
import time
from pathlib import Path

from firmware_py.estimation import NavEkf
from protocol.messages import Fix, Imu

RUNS = 5
_spec = importlib.util.spec_from_file_location(
    "test_ekf", Path(__file__).resolve().parent.parent / "tests" / "test_ekf.py"
)
sim = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(sim)


def predict_cost(rate_hz: float, imus: list) -> float:
    """Microseconds per predict() call, best of RUNS."""
    best = float("inf")
    for _ in range(RUNS):
        ekf = sim.start(predict_rate_hz=rate_hz)
        t0 = time.perf_counter()
        for m in imus:
            ekf.predict(m)
        best = min(best, time.perf_counter() - t0)
    return best / len(imus) * 1e6


def late_fix_cost(warm: NavEkf, delay: float) -> float:
    """Microseconds for one fix measured ``delay`` seconds before now, best of RUNS."""
    t = warm.t - delay
    fix = Fix(warm.t, t, tuple(sim.truth_position(t)[0]), 0.5)
    best = float("inf")
    for _ in range(RUNS):
        ekf = copy.deepcopy(warm)
        t0 = time.perf_counter()
        ekf.update_fix(fix)
        best = min(best, time.perf_counter() - t0)
        assert ekf.accepted["fix"] == warm.accepted["fix"] + 1
    return best * 1e6


def main() -> None:
    msgs = sim.simulate(60.0)
    imus = [m for m in msgs if isinstance(m, Imu)]
    print("| predict (100 Hz IMU) | us per reading | CPU share |")
    print("|---|---|---|")
    for rate in (50.0, 100.0):
        us = predict_cost(rate, imus)
        print(f"| propagate at {rate:.0f} Hz | {us:.1f} | {us * 100 / 1e4:.2f} % |")

    warm = sim.start()
    for m in msgs:
        sim.feed(warm, m)
    print("\n| fix late by | update_fix, us | steps replayed |")
    print("|---|---|---|")
    for delay in (0.0, 0.1, 2.0, 5.0, 9.5):
        print(f"| {delay:.1f} s | {late_fix_cost(warm, delay):.0f} | {round(delay * 50)} |")

    print(
        "\n| 300 s run, fixes late by | position RMS, last 100 s | max error after 60 s | wall s |"
    )
    print("|---|---|---|---|")
    for delay in (0.1, 2.0):
        t0 = time.perf_counter()
        rows = sim.run(sim.start(), sim.simulate(300.0, delay=delay))
        wall = time.perf_counter() - t0
        late = rows[rows[:, 0] >= 60.0, 1].max()
        print(f"| {delay:.1f} s | {sim.rms(rows, 200.0):.2f} m | {late:.2f} m | {wall:.1f} |")


if __name__ == "__main__":
    main()
