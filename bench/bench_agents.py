"""Six agents, the sim bridge and the acoustic emulator in real time on this machine.

Run as ``python -m bench.bench_agents [--seconds S]``: every process of a mission on the
paper scenario (agents started with ``--autostart``, no ground station), for 60 s of real
time. Prints, per task, the figures the agents report (rate, lateness p99 and max,
overruns, slips, CPU time per run) and each robot's EKF position error against truth.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from bench.mission_procs import PAPER, Mesh, Procs, exit_on_sigterm, start_swarm
from protocol import messages as m
from protocol import topics as T
from sim_bridge.mission.procs import free_port


def _at(truth: list[m.Truth], times: np.ndarray, t: float) -> tuple[float, float, float]:
    """The truth position nearest time t."""
    return truth[int(np.argmin(np.abs(times - t)))].position_m


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m bench.bench_agents")
    p.add_argument("--seconds", type=float, default=60.0)
    args = p.parse_args(argv)
    exit_on_sigterm()
    ep = f"tls/127.0.0.1:{free_port()}"
    with Procs() as procs:
        start_swarm(procs, PAPER, range(1, 7), ep)
        with Mesh(ep, (T.AGENT_STATUS, T.TRUTH)) as mesh:
            time.sleep(args.seconds)
    status, truth = mesh.by_robot(T.AGENT_STATUS), mesh.by_robot(T.TRUTH)
    last = {rid: s[-1] for rid, s in status.items() if s}
    print(f"{len(last)} agents reporting after {args.seconds:.0f} s of real time\n")
    print("| task | rate (Hz) | lateness p99 (ms), worst robot | max (ms) | overruns | slips "
          "| CPU per run, mean (ms) | max (ms) |")  # fmt: skip
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for task in (
        "fast", "modem_rx", "stage", "modem_tx", "heartbeat", "telemetry", "failsafe", "status",
    ):  # fmt: skip
        f = [s.loops[task] for s in last.values() if task in s.loops]
        if not f:
            continue
        print(
            f"| {task} | {np.median([x.rate_hz for x in f]):.1f} "
            f"| {max(x.lateness_p99_ms for x in f):.2f} | {max(x.lateness_max_ms for x in f):.1f} "
            f"| {sum(x.overruns for x in f)} | {sum(x.slips for x in f)} "
            f"| {np.mean([x.run_mean_ms for x in f]):.2f} | {max(x.run_max_ms for x in f):.1f} |"
        )
    print("\n| robot | EKF position error RMS (m) | max (m) | samples |")
    print("|---:|---:|---:|---:|")
    for rid in sorted(status):
        tr = truth.get(rid)
        if not tr:
            continue
        tt = np.array([x.t for x in tr])
        err = [
            float(np.linalg.norm(np.subtract(s.position_m, _at(tr, tt, s.t))))
            for s in status[rid]
            if s.t > 5.0
        ]
        if err:
            rms = float(np.sqrt(np.mean(np.square(err))))
            print(f"| {rid} | {rms:.2f} | {max(err):.2f} | {len(err)} |")


if __name__ == "__main__":
    main()
