"""Fair tuning: every method gets the same budget, trials times seeds, to find its knobs.

Optuna's TPE sampler, seeded, proposes a method's ``[search]`` values from the method's
own space (``SPACES``); a trial's objective is the median time to lock all targets over
the tuning seeds (a failed run counts as the scenario's ``max_time_s``, as ``run_one``
reports it). Optuna runs here, in the study's process; each trial's runs go out through
the engine, all seeds of all methods in one batch per round. Every method's study sees
only its own trials, so what ``tune_all`` finds for a method is what ``tune`` finds for it
alone. The tuning seeds should not be the seeds the study then reports on.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import statistics
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import msgspec

from firmware_py.search import split_name
from protocol.errors import InputError
from protocol.scenario import Scenario, SearchParams
from sim_bridge.study.engine import Engine
from sim_bridge.study.family import FAMILIES
from sim_bridge.study.run import RunOptions, run_one

Kind = Literal["float", "int"]
Dim = tuple[str, Kind, float, float]  # a SearchParams field, its kind and its bounds, inclusive


_CAPTURE: list[Dim] = [  # what every capture method has
    ("abc_step_m", "float", 2.0, 12.0),
    ("abc_step_fraction", "float", 0.2, 1.0),  # the adaptive step's share of the distance
    ("alliance_size", "int", 1, 5),  # 1: the noticer captures alone, the others cruise on
    ("bid_reach_m", "float", 5.0, 150.0),  # V: who is near enough to be worth recruiting
]
_LIMIT: list[Dim] = [("limit", "int", 2, 20)]
_CANDIDATES: list[Dim] = [("abc_candidates", "int", 2, 16)]  # the pre-screen's draws
_PSO: list[Dim] = [("pso_inertia", "float", 0.4, 0.9), ("pso_acceleration", "float", 1.0, 2.0)]
_IABC: list[Dim] = [*_CAPTURE, *_LIMIT, *_CANDIDATES]
_STEP, _ALLIANCE, _REACH = _CAPTURE[0], _CAPTURE[2], _CAPTURE[3]

# method (without a VARIANTS suffix) -> the fields tuned for it; a method not named gets
# SHARED. Each lists what its capture reads: the pre-screen's draws only where it is on
# by default (iabc's capture and homing), the Limit where a rule uses it, the adaptive
# step's fraction except for iabc-paper, whose one-step box is fixed.
SPACES: dict[str, list[Dim]] = {
    "iabc": _IABC,
    "iabc-paper": [_STEP, _ALLIANCE, _REACH, *_LIMIT],
    "abc": [*_CAPTURE, *_LIMIT],
    "pso": [*_CAPTURE, *_PSO],
    "homing": [*_CAPTURE, *_CANDIDATES],
    "bayes": [_STEP, _ALLIANCE, _REACH],  # its own knobs join when they exist
    # iabc's capture under another cruise, or without the modem; the lawnmower's lanes
    # have no step to tune, the Levy walk's steps scale with step_min_m
    "lawnmower": _IABC,
    "levy": [*_IABC, ("step_min_m", "float", 2.0, 14.0)],
    "solo": _IABC,
}
SHARED: list[Dim] = _CAPTURE


def space_for(method: str) -> list[Dim]:
    """The dimensions tuned for ``method``, with its VARIANTS suffix, if any, applied (the
    modem off changes none: the same brain, the same knobs)."""
    name, prescreen, _ = split_name(method)
    dims = list(SPACES.get(name, SHARED))
    has_draws = any(d[0] == "abc_candidates" for d in dims)
    if prescreen is True and not has_draws:
        dims += _CANDIDATES
    if prescreen is False:
        dims = [d for d in dims if d[0] != "abc_candidates"]
    return dims


@dataclass
class TuneResult:
    method: str
    params: dict[str, float | int]  # the tuned fields at their best values
    value: float  # their objective: median time to lock all over the seeds, s
    trials: int
    seeds: list[int]
    sampler_seed: int = 0
    values: list[float] = field(default_factory=list)  # every trial's objective, in order


def tune(
    sc: Scenario,
    method: str,
    seeds: list[int],
    trials: int,
    engine: Engine,
    *,
    base: SearchParams,
    sampler_seed: int = 0,
    opts: RunOptions | None = None,
    family: str | None = None,
    progress: Callable[[], None] | None = None,
) -> TuneResult:
    """Tune one method: ``trials`` TPE trials, each run on every seed of ``seeds``, from
    ``base`` (the scenario's ``[search]``); ``opts`` gives the runs' time step and channel
    (its ``params`` is replaced by each candidate); ``family`` names a family of
    sim_bridge.study.family (each seed's scenario placed anew; None: ``sc`` as written);
    ``progress`` is called once per run."""
    return tune_all(
        sc,
        [method],
        seeds,
        trials,
        engine,
        base=base,
        sampler_seed=sampler_seed,
        opts=opts,
        family=family,
        progress=progress,
    )[method]


def tune_all(
    sc: Scenario,
    methods: list[str],
    seeds: list[int],
    trials: int,
    engine: Engine,
    *,
    base: SearchParams,
    sampler_seed: int = 0,
    opts: RunOptions | None = None,
    family: str | None = None,
    progress: Callable[[], None] | None = None,
) -> dict[str, TuneResult]:
    """``tune`` for every method with the same budget and sampler seed, the methods'
    trials of one round evaluated in a single batch: len(methods) * len(seeds) runs."""
    import optuna  # here: a worker that only runs run_one never needs it

    if trials < 1 or not seeds:
        raise ValueError("tuning needs at least one trial and one seed")
    if len(set(methods)) != len(methods):
        raise ValueError(f"a method named twice in {methods}")
    opts = opts or RunOptions()
    place = _family(family)
    scenarios = {s: sc if place is None else place(sc, s) for s in seeds}  # made here, once
    verbosity = optuna.logging.get_verbosity()
    optuna.logging.set_verbosity(optuna.logging.WARNING)  # not a line per trial
    try:
        studies = {
            m: optuna.create_study(
                direction="minimize", sampler=optuna.samplers.TPESampler(seed=sampler_seed)
            )
            for m in methods
        }
        for _ in range(trials):
            asked = {m: studies[m].ask() for m in methods}
            tasks = []
            for m in methods:
                values = {d[0]: _suggest(asked[m], d, base) for d in space_for(m)}
                run_opts = dataclasses.replace(opts, params=msgspec.structs.replace(base, **values))
                tasks += [(scenarios[s], m, s, run_opts) for s in seeds]
            results = engine.map(run_one, tasks, progress)
            for i, m in enumerate(methods):
                mine = results[i * len(seeds) : (i + 1) * len(seeds)]
                studies[m].tell(asked[m], statistics.median(r.time_to_all_locked_s for r in mine))
    finally:
        optuna.logging.set_verbosity(verbosity)
    out = {}
    for m, study in studies.items():
        best = study.best_trial
        out[m] = TuneResult(
            method=m,
            params=dict(best.params),
            value=float(best.value),
            trials=len(study.trials),
            seeds=list(seeds),
            sampler_seed=sampler_seed,
            values=[float(t.value) for t in study.trials],
        )
    return out


def _family(name: str | None) -> Callable[[Scenario, int], Scenario] | None:
    """The placement a family name stands for (run here, in the parent, once per seed)."""
    if name is None:
        return None
    if name not in FAMILIES:
        raise ValueError(f"unknown family {name!r}; one of {', '.join(FAMILIES)}")
    return FAMILIES[name]


def _suggest(trial: Any, dim: Dim, base: SearchParams) -> float | int:
    name, kind, low, high = dim
    # within what the scenario checks allow beside base's other values (checks.py)
    if name == "step_min_m":
        high = min(high, base.step_max_m)
    if name == "abc_step_m":
        low = max(low, base.abc_step_min_m)
    if low > high:
        raise ValueError(f"{name}: no room between {low:g} and {high:g} with these [search]")
    if kind == "int":
        return trial.suggest_int(name, int(low), int(high))
    return trial.suggest_float(name, float(low), float(high))


def write_tuned(path: str | os.PathLike[str], results: dict[str, TuneResult]) -> None:
    """``tuned.json``: per method its best values, their objective and the budget."""
    doc = {
        "objective": "median time_to_all_locked_s over the seeds (a failed run: max_time_s)",
        "sampler": "optuna TPESampler, seeded",
        "methods": {m: dataclasses.asdict(r) for m, r in results.items()},
    }
    Path(path).write_text(json.dumps(doc, indent=2) + "\n")


def read_tuned(path: str | os.PathLike[str]) -> dict[str, dict]:
    """Method -> the tuned ``[search]`` values of a ``write_tuned`` file, each checked
    against SearchParams (apply with ``msgspec.structs.replace(sc.search, **values)``).
    A file that cannot be used raises InputError saying why; the caller names the file."""
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(f"cannot read tuned parameters ({exc.strerror or exc})") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"not a tuned-parameters JSON file ({exc})") from None
    methods = doc.get("methods") if isinstance(doc, dict) else None
    if not isinstance(methods, dict):
        raise InputError('no "methods" table of tuned parameters')
    out: dict[str, dict] = {}
    for m, entry in methods.items():
        params = entry.get("params") if isinstance(entry, dict) else None
        if not isinstance(params, dict):
            raise InputError(f'method {m!r} has no "params" table')
        try:
            msgspec.convert(params, SearchParams)  # names and types, as the scenario's
        except msgspec.ValidationError as exc:
            raise InputError(f"method {m!r}: {exc}") from None
        if any(isinstance(v, float) and not math.isfinite(v) for v in params.values()):
            raise InputError(f"method {m!r}: a value is not a finite number")
        out[m] = dict(params)
    return out
