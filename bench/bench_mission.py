"""The paper mission through the real launcher, in lockstep: its real-time factor, and
the CPU time each process spends per sim second, which is what bounds it on this machine.

Run as ``python -m bench.bench_mission [--runs N] [--out DIR] [--baseline COMMIT]``:
``asr-swarm mission --scenario scenarios/paper.toml`` (lockstep, unpaced: every process
of the mission, the ground station too), N times one after the other. Prints, per run,
sim and wall time, the real-time factor and who locked what when; then each process's
CPU time, sampled from /proc while the mission runs. The steady state is the span
between the sim's first and last 1 Hz status lines in DIR/logs/sim.log, so process
start-up and shut-down are left out of the per-sim-second figures and the steady
real-time factor. With ``--baseline COMMIT`` the same runs of that commit's code
(``bench.baseline``) are taken in turn with ours, and the ratios of the two come last.
"""

from __future__ import annotations

import argparse
import os
import re
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bench.baseline import HERE, Tree, checkout
from bench.mission_procs import PAPER, ROOT, MissionRun, exit_on_sigterm, run_mission

# "2026-12-13 20:46:46,446 INFO asr.sim: t=97.0 s tick=4850 rtf=2.94 ..."
SIM_STATUS = re.compile(r"^(\S+ \S+),(\d{3}) INFO asr\.sim: t=([\d.]+) s tick=")


def sim_progress(log: Path) -> list[tuple[float, float]]:
    """(wall clock, sim time) of each of the sim's status lines."""
    out = []
    for line in log.read_text(errors="replace").splitlines():
        if m := SIM_STATUS.match(line):
            wall = time.mktime(time.strptime(m[1], "%Y-%m-%d %H:%M:%S")) + int(m[2]) / 1e3
            out.append((wall, float(m[3])))
    return out


@dataclass
class Steady:
    """The sim's steady span of one run: sim and wall seconds, CPU seconds per process."""

    sim_s: float
    wall_s: float
    cpu_s: dict[str, float]


def steady(run: MissionRun) -> Steady | None:
    """The span between the sim's first and last status lines; None if fewer than two."""
    prog = sim_progress(run.out / "logs" / "sim.log")
    if len(prog) < 2:
        return None
    (w0, t0), (w1, t1) = prog[0], prog[-1]
    cpu: dict[str, float] = defaultdict(float)
    for pid, series in run.cpu.series.items():
        wall, used = np.array(series).T
        cpu[run.cpu.names[pid]] += float(np.interp(w1, wall, used) - np.interp(w0, wall, used))
    return Steady(t1 - t0, w1 - w0, dict(cpu))


def _targets(report: dict) -> str:
    def one(t: dict) -> str:
        where = f"({', '.join(f'{v:g}' for v in t['position_m'])})"
        if not t["locked"]:
            return f"{where} not locked"
        return f"{where} by robot {t['locked_by']} at {t['locked_at_s']:.1f} s"

    return "; ".join(one(t) for t in report["targets"])


def _runs_table(runs: list[MissionRun], spans: list[Steady | None]) -> None:
    print("| run | sim s | wall s | real-time factor | steady RTF | targets locked "
          "| by whom, when (sim s) |")  # fmt: skip
    print("|---:|---:|---:|---:|---:|---:|---|")
    for k, (r, st) in enumerate(zip(runs, spans, strict=True), 1):
        rep = r.report
        locked = sum(t["locked"] for t in rep["targets"])
        rtf = f"{st.sim_s / st.wall_s:.2f}" if st else "–"
        print(f"| {k} | {rep['sim_time_s']:.1f} | {rep['wall_time_s']:.1f} "
              f"| {rep['real_time_factor']:.2f} | {rtf} | {locked}/{len(rep['targets'])} "
              f"| {_targets(rep)} |")  # fmt: skip


def _order(name: str) -> tuple[int, str]:
    kinds = ("sim", "acoustic", "agent", "gcs", "launcher")
    kind = next((i for i, k in enumerate(kinds) if name.startswith(k)), len(kinds))
    return kind, name.removeprefix("agent").zfill(4)


def _cpu_table(runs: list[MissionRun], spans: list[Steady]) -> None:
    """Mean CPU seconds per process over the runs: whole run, and per steady sim second."""
    whole = [r.cpu.last() for r in runs]
    names = sorted({n for w in whole for n in w}, key=_order)
    rate = {n: float(np.mean([s.cpu_s.get(n, 0.0) / s.sim_s for s in spans])) for n in names}
    total = sum(rate.values())
    print("\n| process | CPU s, whole run | CPU s per sim s, steady | share |")
    print("|---|---:|---:|---:|")
    for n in names:
        cpu = np.mean([w.get(n, 0.0) for w in whole])
        print(f"| {n} | {cpu:.1f} | {rate[n]:.3f} | {rate[n] / total:.0%} |")
    print(f"| all, sampled | {np.mean([sum(w.values()) for w in whole]):.1f} | {total:.3f} | |")
    waited = np.mean([r.cpu_total_s for r in runs])
    print(f"| all, getrusage (the launcher and what it waited for) | {waited:.1f} | | |")


def _explain(spans: list[Steady]) -> None:
    cores = os.cpu_count() or 1
    need = float(np.mean([sum(s.cpu_s.values()) / s.sim_s for s in spans]))
    rtf = float(np.mean([s.sim_s / s.wall_s for s in spans]))
    busy = float(np.mean([sum(s.cpu_s.values()) / s.wall_s for s in spans]))
    print(f"\nSteady state: {need:.2f} CPU s per sim s in all, so {cores} cores could run "
          f"the mission at {cores / need:.2f}x real time at most; it ran at {rtf:.2f}x, "
          f"keeping {busy:.2f} of the {cores} cores busy on average.")  # fmt: skip


def _report(runs: list[MissionRun], spans: list[Steady | None]) -> None:
    _runs_table(runs, spans)
    found = [s for s in spans if s]
    if found:
        _cpu_table(runs, found)
        _explain(found)


def _ratios(base: list[Steady | None], here: list[Steady | None], label: str) -> None:
    def mean(spans: list[Steady | None], f: Callable[[Steady], float]) -> float:
        return float(np.mean([f(s) for s in spans if s]))

    def rtf(s: Steady) -> float:
        return s.sim_s / s.wall_s

    def cpu(s: Steady) -> float:
        return sum(s.cpu_s.values()) / s.sim_s

    print(f"\n**This tree against {label}, runs taken in turn:** steady real-time factor "
          f"{mean(here, rtf):.2f} against {mean(base, rtf):.2f} "
          f"(x{mean(here, rtf) / mean(base, rtf):.2f}); CPU s per sim s, all processes, "
          f"{mean(here, cpu):.3f} against {mean(base, cpu):.3f} "
          f"(x{mean(here, cpu) / mean(base, cpu):.2f}).")  # fmt: skip


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m bench.bench_mission")
    p.add_argument("--runs", type=int, default=1)
    p.add_argument("--scenario", type=Path, default=PAPER, help="default: the paper's")
    p.add_argument("--out", type=Path, help="keep each run's mission directory here")
    p.add_argument("--baseline", metavar="COMMIT",
                   help="also run COMMIT's own code (a worktree with its own environment), "
                   "its runs and ours taken in turn")  # fmt: skip
    args = p.parse_args(argv)
    if args.runs < 1:
        p.error("--runs must be at least 1")
    exit_on_sigterm()
    trees = [HERE] if args.baseline is None else [checkout(args.baseline), HERE]
    runs: dict[Tree, list[MissionRun]] = {t: [] for t in trees}
    spans: dict[Tree, list[Steady | None]] = {t: [] for t in trees}
    with tempfile.TemporaryDirectory() as tmp:
        base = args.out or Path(tmp)
        for k in range(1, args.runs + 1):
            for tree in trees:
                # a tree runs its own paper scenario; any other file is given to both
                own = tree.root / PAPER.relative_to(ROOT)
                sc = own if args.scenario == PAPER else args.scenario.resolve()
                out = base / f"{tree.label.replace(' ', '-')}-{args.scenario.stem}-{k}"
                run = run_mission(sc, out, tree=tree)
                runs[tree].append(run)
                spans[tree].append(steady(run))  # from the sim's log, before it is deleted
    for tree in trees:
        if len(trees) > 1:
            print(f"\n### {tree.label}\n")
        _report(runs[tree], spans[tree])
    if len(trees) > 1:
        _ratios(spans[trees[0]], spans[HERE], trees[0].label)
    wall = sum(r.wall_s for rs in runs.values() for r in rs)
    sc = args.scenario.resolve()
    sc = sc.relative_to(ROOT) if sc.is_relative_to(ROOT) else sc
    print(f"\n`asr-swarm mission --scenario {sc}` (lockstep), {args.runs} run(s) per tree, "
          f"{wall:.0f} s wall in all, {os.cpu_count()} cores; CPU sampled every 0.2 s from "
          "/proc (the last 0.2 s of each process is missed: compare getrusage).")  # fmt: skip


if __name__ == "__main__":
    main()
