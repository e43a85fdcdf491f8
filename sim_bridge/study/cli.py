"""``asr-swarm study``: compare search methods in fast time over many seeded runs.

Every (method, run index) runs with seed = base * 1000 + index, the same seeds for every
method: a seed fixes the placement (in a family) and the noise stream, so runs are paired.
Runs execute on an engine (local worker processes, or a Dask cluster with --cluster); the
outputs (DESIGN.md §7) depend only on the scenario, the flags and the seeds, never on the
engine, --jobs or the order the runs finish in.

--tune gives every method the same tuning budget (Optuna, the same trials and seeds) on
tuning seeds disjoint from the reported ones, then reports the tuned methods.
--noise-sweep runs the whole study at each fading level, one directory each.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from collections.abc import Callable
from pathlib import Path

import msgspec
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from firmware_py.search import METHODS, MODEM_OFF, VARIANTS, parse_method
from protocol.errors import InputError
from protocol.scenario import Scenario, SearchParams, load_scenario
from protocol.scenario.checks import check
from protocol.scenario.errors import ScenarioError
from sim_bridge.study import plots, report, tuning
from sim_bridge.study.engine import Engine, make_engine
from sim_bridge.study.family import FAMILIES
from sim_bridge.study.run import RunOptions, RunResult, run_one

TRACE_EVERY_S = 5.0  # the first run of every method keeps its paths for the plots
TUNING_SEED_OFFSET = 10**9  # tuning seeds: this + base * 1000 + index, never a reported one

# numeric flag -> (conversion, valid value?, what a valid value is)
_NUMBERS: dict[str, tuple[Callable[[str], float], Callable[[float], bool], str]] = {
    "runs": (int, lambda v: v >= 1, "an integer >= 1"),
    "jobs": (int, lambda v: v >= 1, "an integer >= 1"),
    "seed": (int, lambda v: 0 <= v < TUNING_SEED_OFFSET // 1000, "an integer in [0, 1e6)"),
    "delay": (float, lambda v: 0.0 <= v < math.inf, "a number of seconds >= 0"),
    "loss": (float, lambda v: 0.0 <= v < 1.0, "a probability in [0, 1)"),
    "dt": (float, lambda v: 0.0 < v < math.inf, "a number of seconds > 0"),
    "fading": (float, lambda v: 0.0 <= v < 60.0, "a number of dB in [0, 60)"),
    "tune": (int, lambda v: v >= 1, "an integer >= 1 (trials per method)"),
    "tune_runs": (int, lambda v: v >= 1, "an integer >= 1 (seeds per trial)"),
}


@dataclasses.dataclass(frozen=True)
class Study:
    """Everything a study's runs depend on."""

    sc: Scenario
    family: str
    methods: list[str]
    seeds: list[int]
    opts: RunOptions
    params: dict[str, SearchParams]  # per method: the scenario's [search], or tuned


def configure(parser: argparse.ArgumentParser) -> None:
    """Declare the command's arguments (numbers are checked in run, one line per error)."""
    defaults = RunOptions()
    names = ", ".join(METHODS)
    a = parser.add_argument
    a("--scenario", required=True, metavar="FILE", help="scenario file (TOML)")
    a(
        "--methods",
        required=True,
        metavar="LIST",
        help=f"comma-separated, of {names}; each may end in {' or '.join(VARIANTS)}, "
        f"then in {MODEM_OFF} (its modem off)",
    )
    a("--runs", required=True, metavar="N", help="runs per method (>= 1)")
    a("--out", required=True, metavar="DIR", type=Path, help="output directory (created)")
    a("--jobs", metavar="J", help="local worker processes (default: the CPU count)")
    a("--cluster", metavar="ADDRESS", help="run on this Dask scheduler (tcp://HOST:PORT)")
    a("--seed", metavar="S", help="base seed (default: the scenario's); run i: S * 1000 + i")
    a("--delay", metavar="S", default=defaults.delay_s, help="channel delay in s (default 0)")
    a("--loss", metavar="P", default=defaults.loss, help="frame loss in [0, 1) (default 0)")
    a("--dt", metavar="S", default=defaults.dt_s, help=f"time step in s (default {defaults.dt_s})")
    a(
        "--family",
        default="paper",
        choices=sorted(FAMILIES),
        help="paper: the scenario as written; the others place everything anew per seed",
    )
    a("--random-placements", action="store_true", help="the same as --family random")
    a("--fading", metavar="DB", help="intensity fading in dB (default: the scenario's)")
    a(
        "--noise-sweep",
        metavar="LEVELS",
        help="comma-separated fading levels in dB: the whole study at each, one directory each",
    )
    a("--tune", metavar="TRIALS", help="tune every method with this many trials first")
    a("--tune-runs", metavar="K", default="10", help="tuning seeds per trial (default 10)")
    a("--tuned", metavar="FILE", type=Path, help="use the tuned parameters of a tuned.json")


def run(args: argparse.Namespace) -> int:
    """Run the study (or the sweep) and write its files; 0 on success."""
    methods = _methods(args.methods)
    n = {flag: _number(getattr(args, flag), flag) for flag in _NUMBERS}
    levels = _levels(args.noise_sweep)
    sc = load_scenario(args.scenario)
    if n["fading"] is not None:
        sc = _with_fading(sc, n["fading"])
    family = "random" if args.random_placements else args.family
    tuned = _read_tuned(args.tuned, methods, sc) if args.tuned else {}
    _mkdir(args.out)
    runs, base = int(n["runs"]), int(sc.seed if n["seed"] is None else n["seed"])
    opts = RunOptions(dt_s=n["dt"], delay_s=n["delay"], loss=n["loss"])
    seeds = [base * 1000 + i for i in range(runs)]
    with make_engine(args.cluster, int(n["jobs"] or 0)) as engine:
        if n["tune"] is not None:
            tune_seeds = [TUNING_SEED_OFFSET + base * 1000 + i for i in range(int(n["tune_runs"]))]
            tuned = _tune(sc, family, methods, tune_seeds, int(n["tune"]), engine, args.out)
        params = {m: _params(sc.search, tuned.get(m)) for m in methods}
        study = Study(sc, family, methods, seeds, opts, params)
        notes = _tuning_notes(tuned, args)
        if levels is None:
            _report(study, engine, args.out, args.scenario, notes)
            return 0
        sweep = {}
        for level in levels:
            at = dataclasses.replace(study, sc=_with_fading(sc, level))
            sweep[level] = _report(
                at, engine, args.out / f"fading-{level:g}dB", args.scenario, notes
            )
    doc = {
        "fading_db": levels,
        "methods": methods,
        "levels": {f"{lv:g}": sweep[lv] for lv in levels},
    }
    _write(args.out / "sweep.json", json.dumps(doc, indent=2) + "\n")
    pngs = plots.noise_sweep(levels, {lv: sweep[lv]["methods"] for lv in levels}, args.out)
    print(f"sweep    {args.out / 'sweep.json'} and {len(pngs)} PNG files")
    return 0


def _report(study: Study, engine: Engine, out: Path, scenario_file: Path, notes: list[str]) -> dict:
    """Run one study and write results.json, table.md and plots in ``out``; its blocks."""
    _mkdir(out)
    t0 = time.monotonic()
    results = _run_all(study, engine)
    wall_s = time.monotonic() - t0
    groups = report.by_method(results)
    blocks = {m: report.method_block(groups[m]) for m in study.methods}
    paired = report.paired(groups)
    gain = report.cooperation_gain(groups)
    doc = {
        "scenario": {"name": study.sc.name, "file": str(scenario_file), "family": study.family},
        "seeds": {"rule": "base * 1000 + run index", "per_run": study.seeds},
        "options": {
            "methods": study.methods,
            "runs": len(study.seeds),
            "dt_s": study.opts.dt_s,
            "delay_s": study.opts.delay_s,
            "loss": study.opts.loss,
            "fading_db": study.sc.sensors.intensity.fading_db,
            "trace_every_s_first_run": TRACE_EVERY_S,
        },
        "params": {m: msgspec.to_builtins(p) for m, p in study.params.items()},
        "methods": blocks,
        "paired": paired,
        "wall_time_s": round(wall_s, 1),
    }
    if gain:
        doc["cooperation_gain"] = gain
    fitness = {m: report.median_fitness(groups[m]) for m in study.methods}
    traced = {m: groups[m][0] for m in study.methods}  # the lowest seed: run index 0
    table = report.markdown_table(
        blocks, fitness, study.sc.name, study.sc.limits.max_time_s, paired=paired, notes=notes
    )
    _write(out / "results.json", json.dumps(doc, indent=2) + "\n")
    _write(out / "table.md", table)
    shown = FAMILIES[study.family](study.sc, study.seeds[0])  # the traced runs' scenario
    try:
        pngs = plots.write_all(shown, traced, results, out)
    except OSError as exc:
        raise InputError(f"--out {out}: {exc.strerror or exc}") from None
    for m, b in blocks.items():
        t = b["time_to_all_locked_s"]
        print(
            f"{m:<18} success {b['success_rate']:>4.0%}  time to lock all median "
            f"{t['median']:7.1f} s [{t['ci95'][0]:.0f}, {t['ci95'][1]:.0f}], p90 {t['p90']:7.1f} s"
            f"  compute {b['compute_s_per_run']:.2f} s/run"
        )
    print(f"{len(results)} runs on {engine.describe()} in {wall_s:.1f} s wall time")
    print(f"results  {out / 'results.json'}")
    print(f"table    {out / 'table.md'}")
    print(f"plots    {len(pngs)} PNG files in {out}")
    return {"methods": blocks, "paired": paired}


def _methods(text: str) -> list[str]:
    names = list(dict.fromkeys(m.strip() for m in text.split(",") if m.strip()))
    if not names:
        raise InputError("--methods: name at least one method")
    for m in names:
        try:
            parse_method(m)
        except ValueError as exc:
            raise InputError(f"--methods: {exc}") from None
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
        raise InputError(f"--{flag.replace('_', '-')} must be {want}, got {raw}")
    return value


def _levels(text: str | None) -> list[float] | None:
    if text is None:
        return None
    try:
        levels = [_number(item.strip(), "fading") for item in text.split(",")]
    except InputError:
        levels = [None]
    if any(v is None for v in levels):
        raise InputError(f"--noise-sweep must list fading levels in dB in [0, 60), got {text!r}")
    return sorted(set(levels))


def _with_fading(sc: Scenario, level_db: float) -> Scenario:
    sensors = sc.sensors
    intensity = msgspec.structs.replace(sensors.intensity, fading_db=level_db)
    return msgspec.structs.replace(
        sc, sensors=msgspec.structs.replace(sensors, intensity=intensity)
    )


def _params(base: SearchParams, tuned: dict | None) -> SearchParams:
    """``base`` with the tuned values (msgspec checks each key and type)."""
    if not tuned:
        return base
    return msgspec.convert({**msgspec.to_builtins(base), **tuned}, SearchParams)


def _read_tuned(path: Path, methods: list[str], sc: Scenario) -> dict[str, dict]:
    try:
        tuned = tuning.read_tuned(path)
    except (OSError, ValueError) as exc:
        raise InputError(f"--tuned {path}: {exc}") from None
    for m in methods:  # a method with its modem off runs on the method's own parameters
        if m.endswith(MODEM_OFF) and m not in tuned and m.removesuffix(MODEM_OFF) in tuned:
            tuned[m] = tuned[m.removesuffix(MODEM_OFF)]
    missing = [m for m in methods if m not in tuned]
    if missing:
        raise InputError(f"--tuned {path}: no parameters for {', '.join(missing)}")
    for m in methods:
        try:
            check(msgspec.structs.replace(sc, search=_params(sc.search, tuned[m])))
        except (msgspec.ValidationError, ScenarioError) as exc:
            raise InputError(f"--tuned {path}: {m}: {exc}") from None
    return tuned


def _tune(
    sc: Scenario,
    family: str,
    methods: list[str],
    seeds: list[int],
    trials: int,
    engine: Engine,
    out: Path,
) -> dict[str, dict]:
    """The same budget for every method: ``trials`` Optuna trials over ``seeds``."""
    t0 = time.monotonic()
    results = tuning.tune_all(sc, methods, seeds, trials, engine, base=sc.search, family=family)
    for m, r in results.items():
        print(f"tuned {m:<18} median {r.value:7.1f} s over {len(seeds)} tuning seeds: {r.params}")
    print(
        f"tuning: {trials} trials × {len(seeds)} seeds per method in {time.monotonic() - t0:.0f} s"
    )
    tuning.write_tuned(out / "tuned.json", results)
    return {m: r.params for m, r in results.items()}


def _tuning_notes(tuned: dict[str, dict], args: argparse.Namespace) -> list[str]:
    if not tuned:
        return ["Parameters: the scenario's [search] for every method (untuned)."]
    how = f"{args.tune} trials × {args.tune_runs} seeds each" if args.tune else str(args.tuned)
    return [
        f"Parameters: tuned per method with the same budget ({how}) on seeds disjoint "
        f"from the reported ones (from {TUNING_SEED_OFFSET:.0e} on)."
    ]


def _run_task(sc: Scenario, family: str, method: str, seed: int, opts: RunOptions) -> RunResult:
    return run_one(FAMILIES[family](sc, seed), method, seed, opts)


def _run_all(study: Study, engine: Engine) -> list[RunResult]:
    """Every (method, seed) on the engine, with a progress bar on a terminal."""
    tasks = []
    for m in study.methods:
        opts = dataclasses.replace(study.opts, params=study.params[m])
        for i, seed in enumerate(study.seeds):
            traced = dataclasses.replace(opts, trace_every_s=TRACE_EVERY_S) if i == 0 else opts
            tasks.append((study.sc, study.family, m, seed, traced))
    console = Console(stderr=True)
    columns = (TextColumn("study"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=console, disable=not console.is_terminal) as bar:
        job = bar.add_task("runs", total=len(tasks))
        return engine.map(_run_task, tasks, progress=lambda: bar.advance(job))


def _mkdir(out: Path) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--out {out}: {exc.strerror or exc}") from None


def _write(path: Path, text: str) -> None:
    try:
        path.write_text(text)
    except OSError as exc:
        raise InputError(f"--out {path.parent}: {exc.strerror or exc}") from None
