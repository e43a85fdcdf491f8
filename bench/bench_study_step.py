"""CPU seconds per fast-time run: I-ABC on the paper scenario, a few seeds, one core.

Run as ``python -m bench.bench_study_step [--seeds N] [--repeats R] [OTHER_TREE]``. Each
repeat runs every seed once in a fresh process (``sim_bridge.study.run.run_one``, timed
with ``time.process_time`` so other load on the machine costs less than in wall time);
a seed's figure is its median over the repeats. Given the path of another checkout, the
two trees take turns, repeat by repeat, and the table shows both and their ratio (this
tree's time over the other's), and whether every run's result came out the same in both
(``RunResult`` but ``compute_s``; the table names any field that differs).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

# Run in the tree being timed (its directory first on the path): prints one JSON line,
# {seed: [cpu seconds, the run's result without compute_s]}.
WORKER = """
import dataclasses, json, sys, time
from protocol.scenario import load_scenario
from sim_bridge.study.run import run_one
sc = load_scenario("scenarios/paper.toml")
out = {}
for seed in json.loads(sys.argv[1]):
    t0 = time.process_time()
    r = run_one(sc, "iabc", seed)
    cpu = time.process_time() - t0
    res = dataclasses.asdict(r)
    res.pop("compute_s")
    out[seed] = [cpu, res]
print(json.dumps(out))
"""


def run_tree(tree: Path, seeds: list[int]) -> dict[int, tuple[float, dict]]:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    cmd = [sys.executable, "-c", WORKER, json.dumps(seeds)]
    done = subprocess.run(cmd, cwd=tree, env=env, check=True, capture_output=True, text=True)
    return {int(k): (v[0], v[1]) for k, v in json.loads(done.stdout).items()}


def differing(a: dict, b: dict) -> list[str]:
    """The fields both trees' RunResult have that differ (a newer one may have more)."""
    return sorted(k for k in a.keys() & b.keys() if a[k] != b[k])


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m bench.bench_study_step")
    p.add_argument("other", nargs="?", type=Path, help="another checkout to compare with")
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args(argv)
    seeds = list(range(args.seeds))
    trees = [ROOT] if args.other is None else [ROOT, args.other.resolve()]
    times: dict[Path, dict[int, list[float]]] = {t: {s: [] for s in seeds} for t in trees}
    results: dict[Path, dict[int, dict]] = {}
    load0 = os.getloadavg()[0]
    for _ in range(args.repeats):
        for tree in trees:  # taking turns: a busy spell on the machine hits both
            for seed, (cpu, res) in run_tree(tree, seeds).items():
                times[tree][seed].append(cpu)
                results.setdefault(tree, {})[seed] = res
    load1 = os.getloadavg()[0]
    print(f"I-ABC, scenarios/paper.toml, median CPU s per run over {args.repeats} repeats")
    print(f"(load average {load0:.1f} at the start, {load1:.1f} at the end)\n")
    med = {t: {s: statistics.median(v) for s, v in times[t].items()} for t in trees}
    if args.other is None:
        print("| seed | CPU s |")
        print("|---:|---:|")
        for s in seeds:
            print(f"| {s} | {med[ROOT][s]:.3f} |")
        print(f"| all | {statistics.mean(med[ROOT].values()):.3f} (mean) |")
        return
    other = trees[1]
    print(f"| seed | this tree | {other} | ratio | same result |")
    print("|---:|---:|---:|---:|:---:|")
    for s in seeds:
        ratio = med[ROOT][s] / med[other][s]
        diff = differing(results[ROOT][s], results[other][s])
        ok = f"**no**: {', '.join(diff)}" if diff else "yes"
        print(f"| {s} | {med[ROOT][s]:.3f} | {med[other][s]:.3f} | {ratio:.2f} | {ok} |")
    mine, theirs = statistics.mean(med[ROOT].values()), statistics.mean(med[other].values())
    print(f"| mean | {mine:.3f} | {theirs:.3f} | {mine / theirs:.2f} | |")


if __name__ == "__main__":
    main()
