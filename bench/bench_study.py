"""The fast-time study as a benchmark: the paper scenario, 100 runs per method, and a
random family of 50 placements with obstacles, all five methods.

Run as ``python -m bench.bench_study [--runs N] [--family N]``. Writes the studies to
``out/bench_study/{paper,family}`` (results.json, table.md, plots) and prints both tables
and the wall time of each study, for the README.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
METHODS = "iabc,abc,pso,lawnmower,levy"


def study(out: Path, runs: int, *extra: str) -> float:
    cmd = [sys.executable, "-m", "asr_swarm", "study", "--scenario", "scenarios/paper.toml"]
    cmd += ["--methods", METHODS, "--runs", str(runs), "--out", str(out), *extra]
    t0 = time.monotonic()
    subprocess.run(cmd, cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
    return time.monotonic() - t0


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m bench.bench_study")
    p.add_argument("--runs", type=int, default=100)
    p.add_argument("--family", type=int, default=50)
    args = p.parse_args(argv)
    out = ROOT / "out" / "bench_study"
    for name, runs, extra in (
        ("paper", args.runs, ()),
        ("family", args.family, ("--random-placements",)),
    ):
        wall = study(out / name, runs, *extra)
        print(f"### {name}: {runs} runs per method, {wall:.0f} s wall time\n")
        print((out / name / "table.md").read_text())


if __name__ == "__main__":
    main()
