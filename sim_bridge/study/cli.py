"""``asr-swarm study``: compare search methods in fast time over many seeded runs.

Every (method, run index) runs with seed = base * 1000 + index, the same seeds for every
method, spread over worker processes; the outputs (DESIGN.md §7) depend only on the
scenario, the flags and the seeds, never on --jobs or the order the runs finish in.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import multiprocessing
import os
import signal
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from firmware_py.search import METHODS
from protocol.errors import InputError
from protocol.scenario import Scenario, load_scenario
from sim_bridge.study import plots, report
from sim_bridge.study.family import random_placement
from sim_bridge.study.run import RunOptions, RunResult, run_one

TRACE_EVERY_S = 5.0  # the first run of every method keeps its paths for the plots

# numeric flag -> (conversion, valid value?, what a valid value is)
_NUMBERS: dict[str, tuple[Callable[[str], float], Callable[[float], bool], str]] = {
    "runs": (int, lambda v: v >= 1, "an integer >= 1"),
    "jobs": (int, lambda v: v >= 1, "an integer >= 1"),
    "seed": (int, lambda v: v >= 0, "an integer >= 0"),
    "delay": (float, lambda v: 0.0 <= v < math.inf, "a number of seconds >= 0"),
    "loss": (float, lambda v: 0.0 <= v < 1.0, "a probability in [0, 1)"),
    "dt": (float, lambda v: 0.0 < v < math.inf, "a number of seconds > 0"),
}


def configure(parser: argparse.ArgumentParser) -> None:
    """Declare the command's arguments (numbers are checked in run, one line per error)."""
    defaults = RunOptions()
    a = parser.add_argument
    a("--scenario", required=True, metavar="FILE", help="scenario file (TOML)")
    a("--methods", required=True, metavar="LIST", help=f"comma-separated: {','.join(METHODS)}")
    a("--runs", required=True, metavar="N", help="runs per method (>= 1)")
    a("--out", required=True, metavar="DIR", type=Path, help="output directory (created)")
    a("--jobs", metavar="J", help="worker processes (default: the CPU count)")
    a("--seed", metavar="S", help="base seed (default: the scenario's); run i: S * 1000 + i")
    a(
        "--delay",
        metavar="S",
        default=defaults.delay_s,
        help=f"channel delay in s (default {defaults.delay_s:g})",
    )
    a(
        "--loss",
        metavar="P",
        default=defaults.loss,
        help=f"frame loss in [0, 1) (default {defaults.loss:g})",
    )
    a(
        "--random-placements",
        action="store_true",
        help="each run places the robots, targets and 5 obstacles anew from its seed",
    )
    a(
        "--dt",
        metavar="S",
        default=defaults.dt_s,
        help=f"time step in s (default {defaults.dt_s:g})",
    )


def run(args: argparse.Namespace) -> int:
    """Run the study and write its files; 0 on success."""
    methods = _methods(args.methods)
    n = {flag: _number(getattr(args, flag), flag) for flag in _NUMBERS}
    sc = load_scenario(args.scenario)
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--out {args.out}: {exc.strerror or exc}") from None
    runs, base = int(n["runs"]), int(sc.seed if n["seed"] is None else n["seed"])
    jobs = int(n["jobs"] or os.cpu_count() or 1)
    opts = RunOptions(dt_s=n["dt"], delay_s=n["delay"], loss=n["loss"])
    seeds = [base * 1000 + i for i in range(runs)]

    t0 = time.monotonic()
    results = _run_all(sc, methods, seeds, opts, jobs, args.random_placements)
    wall_s = time.monotonic() - t0

    groups = report.by_method(results)
    blocks = {m: report.method_block(groups[m]) for m in methods}
    doc = {
        "scenario": {"name": sc.name, "file": str(args.scenario)},
        "seeds": {"base": base, "rule": "base * 1000 + run index", "per_run": seeds},
        "options": {
            "methods": methods,
            "runs": runs,
            "dt_s": opts.dt_s,
            "delay_s": opts.delay_s,
            "loss": opts.loss,
            "random_placements": args.random_placements,
            "trace_every_s_first_run": TRACE_EVERY_S,
        },
        "methods": blocks,
    }
    fitness = {m: report.median_fitness(groups[m]) for m in methods}
    traced = {m: groups[m][0] for m in methods}  # the lowest seed: run index 0
    try:
        (args.out / "results.json").write_text(json.dumps(doc, indent=2) + "\n")
        table = report.markdown_table(blocks, fitness, sc.name, sc.limits.max_time_s)
        (args.out / "table.md").write_text(table)
        shown = _scenario_for(sc, seeds[0], args.random_placements)  # the traced runs'
        pngs = plots.write_all(shown, traced, results, args.out)
    except OSError as exc:
        raise InputError(f"--out {args.out}: {exc.strerror or exc}") from None

    for m, b in blocks.items():
        t = b["time_to_all_locked_s"]
        print(
            f"{m:<10} success {b['success_rate']:>4.0%}  time to lock all median "
            f"{t['median']:7.1f} s, p90 {t['p90']:7.1f} s  iterations "
            f"{b['capture_iterations']['median']:g}  compute {b['compute_s_per_run']:.2f} s/run"
        )
    print(f"{len(results)} runs on {min(jobs, len(results))} workers in {wall_s:.1f} s wall time")
    print(f"results  {args.out / 'results.json'}")
    print(f"table    {args.out / 'table.md'}")
    print(f"plots    {len(pngs)} PNG files in {args.out}")
    return 0


def _methods(text: str) -> list[str]:
    names = list(dict.fromkeys(m.strip() for m in text.split(",") if m.strip()))
    if not names:
        raise InputError("--methods: name at least one method")
    for m in names:
        if m not in METHODS:
            raise InputError(f"--methods: unknown method {m!r}; one of {', '.join(METHODS)}")
    return names


def _number(raw: str | float | None, flag: str) -> float | None:
    if raw is None:
        return None
    conv, valid, want = _NUMBERS[flag]
    try:
        value = conv(raw)
    except ValueError:
        value = None
    if value is None or not valid(value):
        raise InputError(f"--{flag} must be {want}, got {raw}")
    return value


def _scenario_for(sc: Scenario, seed: int, random: bool) -> Scenario:
    return random_placement(sc, seed) if random else sc


def _run_task(sc: Scenario, method: str, seed: int, opts: RunOptions, random: bool) -> RunResult:
    return run_one(_scenario_for(sc, seed, random), method, seed, opts)


def _run_all(
    sc: Scenario,
    methods: list[str],
    seeds: list[int],
    opts: RunOptions,
    jobs: int,
    random: bool,
) -> list[RunResult]:
    """Every (method, seed) over a process pool, with a progress bar on a terminal."""
    traced = dataclasses.replace(opts, trace_every_s=TRACE_EVERY_S)
    tasks = [(m, s, traced if i == 0 else opts) for m in methods for i, s in enumerate(seeds)]
    console = Console(stderr=True)
    # spawn: no fork of a process that may hold threads; workers leave Ctrl-C to us
    pool = ProcessPoolExecutor(
        max_workers=min(jobs, len(tasks)),
        mp_context=multiprocessing.get_context("spawn"),
        initializer=signal.signal,
        initargs=(signal.SIGINT, signal.SIG_IGN),
    )
    try:
        futures = [pool.submit(_run_task, sc, *task, random) for task in tasks]
        columns = (TextColumn("study"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
        with Progress(*columns, console=console, disable=not console.is_terminal) as bar:
            job = bar.add_task("runs", total=len(tasks))
            for fut in as_completed(futures):
                fut.result()  # a failed run raises here, before the rest are waited for
                bar.advance(job)
    finally:
        pool.shutdown(cancel_futures=True)
    return [fut.result() for fut in futures]
