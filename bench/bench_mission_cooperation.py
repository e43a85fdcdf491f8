"""Whole missions, cooperative brain against its modem off, on real modems.

Run as ``python -m bench.bench_mission_cooperation [--runs N] [--profiles A,B]
[--losses P,P] [--method NAME] [--tuned FILE]``: the paper scenario (six robots, two
targets) through ``asr-swarm mission`` in lockstep, every process running, on each
profile (ideal, micromodem-rate0 and s2c by default) at each extra loss (0% and 30%),
with ``--method`` (I-ABC) and once with ``solo`` (``--method solo``: nothing sent, so the
same on every modem). Seeds 1..N. ``--tuned`` writes the method's parameters from a
study's ``tuned.json`` into the scenario's ``[search]``, for ``solo`` too: the same brain
with the same parameters, its modem off. Prints one row per mission
(all locked, time to lock all, the emulator's frames delivered of those handed to it, wall
time) and the cooperation gain per profile and loss: solo's median time to lock all over
the method's.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from bench.args import losses as read_losses
from bench.args import names
from bench.bench_mission_loss import lost_by_cause
from bench.mission_procs import PAPER, exit_on_sigterm, run_mission, scenario_text
from protocol.scenario import MODEM_PROFILES, load_scenario
from sim_bridge.study.tuning import read_tuned

PROFILES = ("ideal", "micromodem-rate0", "s2c")
LOSSES = (0.0, 0.3)


def _mission(
    work: Path, method: str, profile: str | None, loss: float, seed: int, search: dict
) -> dict:
    """One whole mission; its report's figures."""
    sc = load_scenario(PAPER)
    acoustic = {"profile": profile, "loss": loss} if profile else None
    text = scenario_text(
        "mission-cooperation", [r.position_m for r in sc.robots], seed=seed,
        acoustic=acoustic, search=search,
    )  # fmt: skip
    name = f"{method}-{profile or 'none'}-{loss:g}-{seed}"
    path = work / f"{name}.toml"
    path.write_text(text)
    rep = run_mission(path, work / name, "--lockstep", "--method", method).report
    outcomes = rep["acoustic"]["outcomes"]
    handed = sum(outcomes.values())
    return {
        "method": method, "profile": profile or "-", "loss": loss, "seed": seed,
        "all_locked": rep["all_locked"],
        "time_s": max(t["locked_at_s"] for t in rep["targets"]) if rep["all_locked"]
        else rep["sim_time_s"],
        "delivered": outcomes.get("delivered", 0) / handed if handed else None,
        "lost": lost_by_cause(outcomes), "wall_s": rep["wall_time_s"],
    }  # fmt: skip


def main(argv: list[str] | None = None) -> None:
    exit_on_sigterm()
    p = argparse.ArgumentParser(prog="python -m bench.bench_mission_cooperation")
    p.add_argument("--runs", type=int, default=1)
    p.add_argument("--profiles", default=",".join(PROFILES))
    p.add_argument("--losses", default=",".join(f"{x:g}" for x in LOSSES))
    p.add_argument("--method", default="iabc")
    p.add_argument("--tuned", type=Path, help="a study's tuned.json: each method's parameters")
    args = p.parse_args(argv)
    if args.runs < 1:
        p.error(f"--runs must be at least 1, got {args.runs}")
    profiles = names(args.profiles, MODEM_PROFILES, "--profiles")
    losses = read_losses(args.losses, "--losses")
    tuned = read_tuned(args.tuned) if args.tuned else {}
    if args.tuned and args.method not in tuned:
        p.error(f"--tuned {args.tuned}: no parameters for {args.method}")
    search = tuned.get(args.method, {})
    seeds = range(1, args.runs + 1)
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_mission_coop_") as tmp:
        work = Path(tmp)
        for seed in seeds:
            rows.append(_mission(work, "solo", None, 0.0, seed, search))
            for prof in profiles:
                for loss in losses:
                    rows.append(_mission(work, args.method, prof, loss, seed, search))
    print("| method | modem | extra loss | seed | all locked | time to lock all (sim s) "
          "| delivered | lost, by cause | wall (s) |")  # fmt: skip
    print("|---|---|---:|---:|---|---:|---:|---|---:|")
    for r in rows:
        got = "–" if r["delivered"] is None else f"{r['delivered']:.1%}"
        print(f"| {r['method']} | {r['profile']} | {r['loss']:.0%} | {r['seed']} | "
              f"{'yes' if r['all_locked'] else 'no'} | {r['time_s']:.1f} | {got} | {r['lost']} "
              f"| {r['wall_s']:.0f} |")  # fmt: skip
    solo = float(np.median([r["time_s"] for r in rows if r["method"] == "solo"]))
    print(f"\n| modem | extra loss | {args.method} median (s) | solo median (s) | gain |")
    print("|---|---:|---:|---:|---:|")
    for prof in profiles:
        for loss in losses:
            t = [r["time_s"] for r in rows if r["profile"] == prof and r["loss"] == loss]
            med = float(np.median(t))
            print(f"| {prof} | {loss:.0%} | {med:.1f} | {solo:.1f} | {solo / med:.2f} |")


if __name__ == "__main__":
    main()
