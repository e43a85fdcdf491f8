"""What the water costs the search: I-ABC on the paper scenario over each modem profile,
and over the NanoModem with extra frame loss from 0 to 50%.

Run as ``python -m bench.bench_acoustic_study [--runs N]``: every frame goes through the
acoustic channel model in-process (``asr-swarm study`` does the same when a scenario
names a profile). Prints two Markdown tables and writes ``docs/figures/acoustic_study.png``.
"""

from __future__ import annotations

import argparse
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import msgspec
import numpy as np
from matplotlib.figure import Figure

from protocol.scenario import MODEM_PROFILES, Acoustic, load_scenario
from sim_bridge.study.run import run_one

ROOT = Path(__file__).resolve().parent.parent
LOSSES = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)
LOSS_PROFILE = "nanomodem"


def _run(args: tuple[str, float, int]) -> tuple[float, bool, int, int]:
    profile, loss, seed = args
    sc = load_scenario(ROOT / "scenarios" / "paper.toml")
    sc = msgspec.structs.replace(sc, acoustic=Acoustic(profile=profile, loss=loss))
    r = run_one(sc, "iabc", seed)
    return r.time_to_all_locked_s, r.success, r.frames_sent, r.capture_iterations


def _row(results: list[tuple[float, bool, int, int]]) -> tuple[float, float, float, float, float]:
    t = np.array([r[0] for r in results])
    return (
        float(np.median(t)),
        float(np.percentile(t, 90)),
        float(np.mean([r[1] for r in results])),
        float(np.median([r[3] for r in results])),
        float(np.median([r[2] for r in results])),
    )


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m bench.bench_acoustic_study")
    p.add_argument("--runs", type=int, default=20)
    args = p.parse_args(argv)
    seeds = [1000 + i for i in range(args.runs)]
    header = "| {} | time to lock all, median (s) | p90 (s) | success | iterations | frames |"
    with ProcessPoolExecutor(os.cpu_count()) as ex:
        by_profile = {
            prof: _row(list(ex.map(_run, [(prof, 0.0, s) for s in seeds])))
            for prof in MODEM_PROFILES
        }
        by_loss = {
            loss: _row(list(ex.map(_run, [(LOSS_PROFILE, loss, s) for s in seeds])))
            for loss in LOSSES
        }
    print(header.format("modem profile"))
    print("|---|---:|---:|---:|---:|---:|")
    for prof, (med, p90, ok, it, fr) in by_profile.items():
        print(f"| {prof} | {med:.1f} | {p90:.1f} | {ok:.0%} | {it:g} | {fr:g} |")
    print(f"\n{header.format(f'extra loss ({LOSS_PROFILE})')}")
    print("|---:|---:|---:|---:|---:|---:|")
    for loss, (med, p90, ok, it, fr) in by_loss.items():
        print(f"| {loss:.0%} | {med:.1f} | {p90:.1f} | {ok:.0%} | {it:g} | {fr:g} |")
    fig = Figure(figsize=(10, 4))
    a, b = fig.subplots(1, 2)
    names = list(by_profile)
    a.bar(names, [by_profile[n][0] for n in names], color="tab:blue")
    a.set(ylabel="time to lock all, median (s)", title="I-ABC per modem profile")
    a.tick_params(axis="x", rotation=30)
    b.plot([100 * x for x in LOSSES], [by_loss[x][0] for x in LOSSES], "o-", label="median")
    b.plot([100 * x for x in LOSSES], [by_loss[x][1] for x in LOSSES], "s--", label="p90")
    b.set(xlabel=f"extra frame loss (%), {LOSS_PROFILE}", ylabel="time to lock all (s)",
          title="I-ABC against frame loss")  # fmt: skip
    b.legend()
    fig.tight_layout()
    out = ROOT / "docs" / "figures" / "acoustic_study.png"
    fig.savefig(out, dpi=110)
    print(f"\nplot: {out.relative_to(ROOT)}; {args.runs} runs per row, seeds {seeds[0]}..")


if __name__ == "__main__":
    main()
