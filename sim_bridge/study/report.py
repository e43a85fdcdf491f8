"""The study's figures of merit: runs in, results.json blocks and the Markdown table out.

Pure functions; the order of the runs does not matter, only their methods and values.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping, Sequence

import numpy as np

from firmware_py.search import MODEM_OFF, split_name
from sim_bridge.study import stats
from sim_bridge.study.run import RunResult

# The paper's names (Table I) beside ours; the cruise baselines keep the I-ABC capture.
DISPLAY_NAMES = {
    "iabc-paper": "I-ABC (paper)",
    "iabc": "I-ABC (ours)",
    "abc": "ABC (Karaboga)",
    "pso": "PSO (constriction)",
    "homing": "Homing (signal model)",
    "bayes": "Bayesian (particle filter)",
    "lawnmower": "Lawnmower + I-ABC",
    "levy": "Lévy walk + I-ABC",
    "solo": "Solo (modem off)",
}
# a method switched to the signal-model pre-screen or off it (VARIANTS: abc+prescreen)
SHOWN = {True: " + pre-screen", False: " without pre-screen"}


def display_name(method: str) -> str:
    """The name a table or figure shows for a method."""
    base, prescreen, modem_off = split_name(method)
    shown = DISPLAY_NAMES.get(base, base) + ("" if prescreen is None else SHOWN[prescreen])
    return shown + (" (modem off)" if modem_off else "")


def by_method(results: Iterable[RunResult]) -> dict[str, list[RunResult]]:
    """Runs grouped by method, methods in order of first appearance, runs by seed."""
    groups: dict[str, list[RunResult]] = {}
    for r in results:
        groups.setdefault(r.method, []).append(r)
    return {m: sorted(rs, key=lambda r: r.seed) for m, rs in groups.items()}


def method_block(runs: list[RunResult]) -> dict[str, object]:
    """One method's block of results.json (DESIGN.md §7)."""
    times = [r.time_to_all_locked_s for r in runs]  # failed runs count as max_time_s
    collisions = [r.collisions for r in runs]
    efficiency = [r.capture_efficiency for r in runs if r.capture_efficiency is not None]
    return {
        "runs": len(runs),
        "success_rate": round(sum(r.success for r in runs) / len(runs), 4),
        "time_to_all_locked_s": {
            "median": _median(times, 1),
            "p90": round(float(np.percentile(times, 90)), 1),
            "ci95": [round(x, 1) for x in stats.bootstrap_median_ci(times)],
        },
        "time_to_all_in_range_s": {"median": _median([all_in_range(r) for r in runs], 1)},
        "capture_iterations": {"median": _median([r.capture_iterations for r in runs], 1)},
        "path_length_m": {"median": _median([r.path_length_m for r in runs], 1)},
        "bytes_sent_per_robot": {"median": _median([r.bytes_sent_per_robot for r in runs], 1)},
        "collisions": {"median": _median(collisions, 1), "total": int(sum(collisions))},
        "compute_s_per_run": round(float(np.mean([r.compute_s for r in runs])), 4),
        "evaluations": {"median": _median([r.evaluations for r in runs], 1)},
        "frames_offered": int(sum(r.frames_offered for r in runs)),
        "frames_delivered": int(sum(r.frames_delivered for r in runs)),
        "alliances": {"total": int(sum(r.alliances for r in runs))},
        "give_ups": {"total": int(sum(r.give_ups for r in runs))},
        "false_locks": {"total": int(sum(r.false_locks for r in runs))},
        "capture_efficiency": {"median": _median(efficiency, 3) if efficiency else None},
        "runs_detail": [_run_record(r) for r in sorted(runs, key=lambda r: r.seed)],
    }


def best_method(groups: Mapping[str, list[RunResult]]) -> str:
    """The lowest median time to lock all; ties by the higher success rate, then the name."""

    def rank(m: str) -> tuple[float, float, str]:
        runs = groups[m]
        success = sum(r.success for r in runs) / len(runs)
        return float(np.median([r.time_to_all_locked_s for r in runs])), -success, m

    return min(groups, key=rank)


def paired(groups: Mapping[str, list[RunResult]], best: str | None = None) -> list[dict]:
    """The best method against every other one, seed by seed (results.json's ``paired``).

    ratio = median(against) / median(method) of the time to lock all over the seeds both
    ran: above 1, the other method is slower.
    """
    best = best or best_method(groups)
    out = []
    for other in groups:
        if other == best:
            continue
        res = stats.paired_test(_times(groups[best]), _times(groups[other]))
        out.append(
            {
                "method": best,
                "against": other,
                "ratio": round(res.ratio, 3),
                "p_value": float(f"{res.p_value:.3g}"),  # significant digits: p may be tiny
                "significant": res.significant,
                "pairs": res.pairs,
            }
        )
    return out


def cooperation_gain(
    groups: Mapping[str, list[RunResult]], solo: str = "solo"
) -> dict[str, dict[str, object]]:
    """Per method, the median time to lock all of the same method with its modem off over
    the method's, seed by seed, with its bootstrap interval (DESIGN.md §3). The modem-off
    run is the method's own ``+solo`` where that ran, else ``solo`` (I-ABC's); methods
    with neither, and the modem-off runs themselves, have none."""
    gains = {}
    for m, runs in groups.items():
        if m == solo or m.endswith(MODEM_OFF):
            continue
        against = m + MODEM_OFF if m + MODEM_OFF in groups else solo
        if against not in groups:
            continue
        alone = _times(groups[against])
        ci = stats.ratio_ci(_times(runs), alone)
        gains[m] = {
            "gain": round(stats.median_ratio(_times(runs), alone), 3),
            "ci95": [round(x, 3) for x in ci],
            "against": against,
        }
    return gains


def run_fitness(r: RunResult) -> float | None:
    """The best fitness a run's capture reached: the highest last best value over its
    alliances' fitness curves (None when no alliance searched)."""
    finals = [curve[-1][1] for curve in r.fitness_curves.values() if curve]
    return max(finals) if finals else None


def median_fitness(runs: list[RunResult]) -> float | None:
    """Median over runs of run_fitness, over the runs that have one."""
    values = [f for f in map(run_fitness, runs) if f is not None]
    return _median(values, 2) if values else None


def markdown_table(
    blocks: Mapping[str, Mapping[str, object]],
    fitness: Mapping[str, float | None],
    scenario_name: str,
    max_time_s: float,
    *,
    paired: Sequence[Mapping[str, object]] = (),
    notes: Sequence[str] = (),
) -> str:
    """The paper's Table I (Method, Fitness, Iterations, Cost time) plus our columns.

    paired: paired()'s records, for the "vs best" column; notes: extra legend lines (how the
    methods were tuned, say).
    """
    header = [
        "Method",
        "Fitness",
        "Iterations",
        "Cost time (CPU s/run)",
        "Success",
        "Time to lock all, median (s)",
        "95% CI (s)",
        "p90 (s)",
        "vs best",
        "Path (m)",
        "Bytes/robot",
        "Collisions (median / total)",
        "Evaluations",
        "Alliances / give-ups",
        "False locks",
        "Capture efficiency",
        "Frames delivered/offered",
    ]
    against = {str(p["against"]): p for p in paired}
    best = {str(p["method"]) for p in paired}
    rows = []
    for method, b in blocks.items():
        f = fitness.get(method)
        t = b["time_to_all_locked_s"]
        c = b["collisions"]
        eff = b["capture_efficiency"]["median"]
        rows.append(
            [
                display_name(method),
                "–" if f is None else f"{f:.2f}",
                f"{b['capture_iterations']['median']:g}",
                f"{b['compute_s_per_run']:.2f}",
                f"{b['success_rate']:.0%}",
                f"{t['median']:.1f}",
                "{:.1f}–{:.1f}".format(*t["ci95"]),
                f"{t['p90']:.1f}",
                "best" if method in best else _versus(against.get(method)),
                f"{b['path_length_m']['median']:.0f}",
                f"{b['bytes_sent_per_robot']['median']:.0f}",
                f"{c['median']:g} / {c['total']}",
                f"{b['evaluations']['median']:g}",
                f"{b['alliances']['total']} / {b['give_ups']['total']}",
                f"{b['false_locks']['total']}",
                "–" if eff is None else f"{eff:.2f}",
                f"{b['frames_delivered']} / {b['frames_offered']}",
            ]
        )
    runs = sorted({int(b["runs"]) for b in blocks.values()})
    lines = [
        f"# Study: {scenario_name}, {'/'.join(map(str, runs))} runs per method",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "|".join("---" if i == 0 else "---:" for i in range(len(header))) + "|",
        *("| " + " | ".join(row) + " |" for row in rows),
        "",
        "- Fitness: per run, the highest last best value over the fitness curves of its "
        "alliances (measured intensity minus crash cost, Eq. 8), then the median over runs; "
        "– where no alliance searched.",
        "- Iterations: alliance-wide rounds (ABC cycles) summed over every alliance of a run, "
        "locked or not, median over runs.",
        "- Cost time: mean process CPU seconds per run (the study's compute s/run).",
        f"- Time to lock all: sim seconds; a failed run counts as the limit, {max_time_s:g} s. "
        "95% CI: percentile bootstrap of the median over runs (10 000 resamples).",
        "- Pairing: run i of every method has the same seed, so the same placement and the "
        "same noise stream; methods are compared seed by seed.",
        "- vs best: median time to lock all of this method over that of the best one (the "
        "lowest median; ties by success rate, then name), over the seeds both ran; p from the "
        "Wilcoxon signed-rank test, two-sided, on the paired differences (zero differences "
        f"split between the signs); * marks p < {stats.ALPHA:g}. With fewer than "
        f"{stats.MIN_PAIRS} pairs the test cannot reach {stats.ALPHA:g}.",
        "- Path: whole swarm. Bytes/robot: acoustic payload sent. Evaluations: fitness "
        "measurements of every member of every alliance, median over runs.",
        "- Alliances / give-ups: totals over runs of the alliances formed, locked or not, and "
        "of those that reached the iteration limit without a lock.",
        "- False locks: total over runs of locks claimed where no target was within the lock "
        "radius (judged from truth); a robot that believes one goes on with that target "
        "explained away.",
        "- Capture efficiency: the locking robot's path from its alliance's start to the "
        "lock, over the straight distance from where it was then to the target (1 is "
        "straight there); per run the median over its locked targets, then the median over "
        "the runs that locked any; – where none did.",
        "- Frames delivered/offered: totals over runs of (frame, intended receiver) pairs the "
        "modem delivered and the brains handed it.",
        *(f"- {note}" for note in notes),
        "",
    ]
    return "\n".join(lines)


def _versus(p: Mapping[str, object] | None) -> str:
    if p is None:
        return "–"
    mark = "*" if p["significant"] else ""
    return f"{p['ratio']:.2f}× (p {p['p_value']:.2g}){mark}"


def all_in_range(r: RunResult) -> float:
    """When the last target came within a robot's notice radius; max_time_s (the failed
    run's time to lock all) if one never did."""
    if None in r.in_range_at_s:
        return r.time_to_all_locked_s
    return max(t for t in r.in_range_at_s if t is not None)


def _times(runs: list[RunResult]) -> dict[int, float]:
    return {r.seed: r.time_to_all_locked_s for r in runs}


# a run's record in results.json: every figure of it, not its trace and fitness curves
_NOT_RECORDED = ("method", "trace", "fitness_curves")


def _run_record(r: RunResult) -> dict[str, object]:
    d = dataclasses.asdict(r)
    return {k: v for k, v in d.items() if k not in _NOT_RECORDED}


def _median(values: Iterable[float], digits: int) -> float:
    return round(float(np.median(list(values))), digits)
