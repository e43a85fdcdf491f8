"""The study's figures of merit: runs in, results.json blocks and the Markdown table out.

Pure functions; the order of the runs does not matter, only their methods and values.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np

from sim_bridge.study.run import RunResult

# The paper's names (Table I); the cruise baselines keep the I-ABC capture.
DISPLAY_NAMES = {
    "iabc": "I-ABC",
    "abc": "ABC",
    "pso": "PSO",
    "lawnmower": "Lawnmower + I-ABC",
    "levy": "Lévy walk + I-ABC",
}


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
    return {
        "runs": len(runs),
        "success_rate": round(sum(r.success for r in runs) / len(runs), 4),
        "time_to_all_locked_s": {
            "median": _median(times, 1),
            "p90": round(float(np.percentile(times, 90)), 1),
        },
        "capture_iterations": {"median": _median([r.capture_iterations for r in runs], 1)},
        "path_length_m": {"median": _median([r.path_length_m for r in runs], 1)},
        "bytes_sent_per_robot": {"median": _median([r.bytes_sent_per_robot for r in runs], 1)},
        "collisions": {"median": _median(collisions, 1), "total": int(sum(collisions))},
        "compute_s_per_run": round(float(np.mean([r.compute_s for r in runs])), 4),
        "evaluations": {"median": _median([r.evaluations for r in runs], 1)},
    }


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
) -> str:
    """The paper's Table I (Method, Fitness, Iterations, Cost time) plus our columns."""
    header = [
        "Method",
        "Fitness",
        "Iterations",
        "Cost time (CPU s/run)",
        "Success",
        "Time to lock all, median (s)",
        "p90 (s)",
        "Path (m)",
        "Bytes/robot",
        "Collisions (median / total)",
        "Evaluations",
    ]
    rows = []
    for method, b in blocks.items():
        f = fitness.get(method)
        t = b["time_to_all_locked_s"]
        c = b["collisions"]
        rows.append(
            [
                DISPLAY_NAMES.get(method, method),
                "–" if f is None else f"{f:.2f}",
                f"{b['capture_iterations']['median']:g}",
                f"{b['compute_s_per_run']:.2f}",
                f"{b['success_rate']:.0%}",
                f"{t['median']:.1f}",
                f"{t['p90']:.1f}",
                f"{b['path_length_m']['median']:.0f}",
                f"{b['bytes_sent_per_robot']['median']:.0f}",
                f"{c['median']:g} / {c['total']}",
                f"{b['evaluations']['median']:g}",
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
        "- Iterations: ABC cycles of the alliances that locked, summed over the targets "
        "locked, median over runs (a failed run counts only the targets it locked).",
        "- Cost time: mean process CPU seconds per run (the study's compute s/run).",
        f"- Time to lock all: sim seconds; a failed run counts as the limit, {max_time_s:g} s.",
        "- Path: whole swarm. Bytes/robot: acoustic payload sent. Evaluations: fitness "
        "measurements of the alliances that locked, median.",
        "",
    ]
    return "\n".join(lines)


def _median(values: Iterable[float], digits: int) -> float:
    return round(float(np.median(list(values))), digits)
