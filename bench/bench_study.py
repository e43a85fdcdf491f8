"""The fast-time study as a benchmark: every method, paired seeds, on the paper scenario
and the random family (and optionally the other families), for the README.

Run as ``python -m bench.bench_study [--runs N] [--families paper,random] [--tune T]
[--versus TREE]``. Writes each study to ``out/bench_study/<family>`` and prints its table
and wall time. ``--versus TREE`` first times another checkout's five-method study
(``iabc,abc,pso,lawnmower,levy``, 100 runs by default) on the same machine, right before
this tree's all-method study, so the two wall times are measured side by side.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
METHODS = "iabc-paper,iabc,abc,pso,homing,bayes,lawnmower,levy,solo"
OLD_METHODS = "iabc,abc,pso,lawnmower,levy"


def study(tree: Path, out: Path, methods: str, runs: int, *extra: str) -> float:
    """Wall seconds of one ``asr-swarm study`` run in ``tree`` (its own code)."""
    cmd = [sys.executable, "-m", "asr_swarm", "study", "--scenario", "scenarios/paper.toml"]
    cmd += ["--methods", methods, "--runs", str(runs), "--out", str(out), *extra]
    env = {**os.environ, "PYTHONPATH": str(tree)}
    t0 = time.monotonic()
    subprocess.run(cmd, cwd=tree, env=env, check=True, stdout=subprocess.DEVNULL)
    return time.monotonic() - t0


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m bench.bench_study")
    p.add_argument("--runs", type=int, default=100)
    p.add_argument("--families", default="paper,random")
    p.add_argument("--methods", default=METHODS)
    p.add_argument("--tune", type=int, default=0, help="Optuna trials per method (0: none)")
    p.add_argument("--tune-runs", type=int, default=8)
    p.add_argument("--versus", type=Path, help="another checkout, timed first")
    args = p.parse_args(argv)
    out = ROOT / "out" / "bench_study"
    if args.versus:
        wall = study(args.versus, out / "versus", OLD_METHODS, args.runs)
        print(f"### {args.versus}: {OLD_METHODS}, {args.runs} runs each, {wall:.0f} s wall\n")
    for family in args.families.split(","):
        extra = ["--family", family]
        if args.tune:
            extra += ["--tune", str(args.tune), "--tune-runs", str(args.tune_runs)]
        wall = study(ROOT, out / family, args.methods, args.runs, *extra)
        print(f"### {family}: {args.methods}, {args.runs} runs each, {wall:.0f} s wall\n")
        print((out / family / "table.md").read_text())


if __name__ == "__main__":
    main()
