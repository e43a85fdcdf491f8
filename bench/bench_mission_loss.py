"""Whole missions against acoustic loss and modem profile: locked or not, and how soon.

Run as ``python -m bench.bench_mission_loss [--runs N] [--quick] [--out DIR]``: the real
launcher (``asr-swarm mission``, lockstep) on three robots and one target in the paper's
world, with the WHOI Micro-Modem at rate 0 and extra frame loss from 0 to 50%, then with
10% loss on each modem profile. Every process runs (sim, emulator, agents, ground
station), so a point takes about a minute of wall time. Prints a table per sweep (the
emulator's outcome per (frame, receiver) pair: delivered, or lost and why) and writes
``docs/figures/mission_vs_loss.png``. ``--quick``: losses 0 and 50%, two profiles.
"""

from __future__ import annotations

import argparse
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from bench.mission_procs import ROOT, exit_on_sigterm, run_mission, scenario_text
from protocol.scenario import MODEM_PROFILES

ROBOTS = ((30.0, 45.0, 15.0), (55.0, 60.0, 12.0), (45.0, 35.0, 20.0))
TARGET = (42.0, 53.0, 10.0)
MAX_TIME_S = 400.0
LOSSES = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)
LOSS_PROFILE = "micromodem-rate0"
PROFILE_LOSS = 0.1
QUICK_LOSSES = (0.0, 0.5)
QUICK_PROFILES = ("ideal", "micromodem-rate0")
FIRST_SEED = 1  # the paper's; run k of a point has seed FIRST_SEED + k
PLOT = ROOT / "docs" / "figures" / "mission_vs_loss.png"


@dataclass(frozen=True)
class Outcome:
    profile: str
    loss: float
    seed: int
    locked: bool
    by: int | None  # the robot that locked it
    time_s: float | None  # sim time the target was locked
    sim_s: float
    wall_s: float
    outcomes: dict[str, int]  # the emulator's, per (frame, receiver)


def mission(profile: str, loss: float, seed: int, out: Path, mac: str | None = None) -> Outcome:
    """One mission on the three-robot scenario with this modem, loss, seed (and MAC)."""
    acoustic = {"profile": profile, "loss": loss} | ({"mac": mac} if mac else {})
    text = scenario_text(
        "mission-loss", ROBOTS, [TARGET], seed=seed, max_time_s=MAX_TIME_S, acoustic=acoustic
    )
    out.mkdir(parents=True)
    path = out / "scenario.toml"
    path.write_text(text)
    rep = run_mission(path, out / "mission").report
    (target,) = rep["targets"]
    return Outcome(
        profile,
        loss,
        seed,
        target["locked"],
        target["locked_by"],
        target["locked_at_s"],
        rep["sim_time_s"],
        rep["wall_time_s"],
        rep["acoustic"]["outcomes"],
    )


def lost_by_cause(outcomes: dict[str, int]) -> str:
    """'cause n, ...' of the frames not delivered, most first; 'none' if all were."""
    lost = sorted(((n, k) for k, n in outcomes.items() if k != "delivered"), reverse=True)
    return ", ".join(f"{k} {n}" for n, k in lost) or "none"


def _table(title: str, rows: list[tuple[str, Outcome]]) -> None:
    print(
        f"| {title} | seed | locked | time to lock (sim s) | sim s | wall s | delivered "
        "| lost, by cause |"
    )
    print("|---|---:|---|---:|---:|---:|---:|---|")
    for x, o in rows:
        when = f"{o.time_s:.1f}" if o.time_s is not None else f"– (limit {MAX_TIME_S:g})"
        print(
            f"| {x} | {o.seed} | {f'yes, robot {o.by}' if o.locked else 'no'} | {when} "
            f"| {o.sim_s:.1f} "
            f"| {o.wall_s:.1f} | {o.outcomes.get('delivered', 0)} | {lost_by_cause(o.outcomes)} |"
        )


def _delivered(point: list[Outcome]) -> float:
    n = [sum(o.outcomes.values()) for o in point]
    return sum(o.outcomes.get("delivered", 0) for o in point) / max(1, sum(n))


def _panel(ax: Axes, names: list[str], runs: list[list[Outcome]], line: bool) -> None:
    """Each run's time to lock over its point's name and share of frames delivered;
    failures as red crosses on the limit; the medians, joined by a line if ``line``."""
    xs = list(range(len(names)))
    for x, point in zip(xs, runs, strict=True):
        ok = [o.time_s for o in point if o.locked]
        failed = sum(not o.locked for o in point)
        ax.plot([x] * len(ok), ok, "o", color="tab:blue", alpha=0.7)
        if failed:
            ax.plot([x] * failed, [MAX_TIME_S] * failed, "x", color="tab:red", ms=10, mew=2)
    med = [
        np.median([o.time_s for o in p if o.locked]) if any(o.locked for o in p) else np.nan
        for p in runs
    ]
    style = "-" if line else "_"
    ax.plot(xs, med, style, color="tab:blue", alpha=0.5, ms=16, label="median of the locked runs")
    ax.axhline(MAX_TIME_S, color="tab:red", lw=0.8, ls=":", label="limit (x: not locked)")
    labels = [f"{n}\n{_delivered(p):.0%}\ndelivered" for n, p in zip(names, runs, strict=True)]
    ax.set_xticks(xs, labels, fontsize="small")
    ax.set_ylim(0, MAX_TIME_S * 1.08)
    ax.set_ylabel("time to lock (sim s)")
    ax.legend(loc="best", fontsize="small")


def plot(
    by_loss: dict[float, list[Outcome]],
    by_profile: dict[str, list[Outcome]],
    path: Path,
    loss_profile: str = LOSS_PROFILE,
) -> None:
    fig = Figure(figsize=(13, 4.6))
    a, b = fig.subplots(1, 2, width_ratios=(1, 1.4))
    _panel(a, [f"{x:.0%}" for x in by_loss], list(by_loss.values()), line=True)
    a.set(xlabel=f"extra frame loss, {loss_profile}", title="Whole mission against frame loss")
    _panel(b, list(by_profile), list(by_profile.values()), line=False)
    b.set(title=f"Per modem profile, {PROFILE_LOSS:.0%} extra loss")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m bench.bench_mission_loss")
    p.add_argument("--runs", type=int, default=1, help="missions per point")
    p.add_argument("--quick", action="store_true", help="losses 0 and 0.5, two profiles")
    p.add_argument("--loss-profile", default=LOSS_PROFILE, choices=MODEM_PROFILES,
                   help=f"the modem of the loss sweep (default {LOSS_PROFILE})")  # fmt: skip
    p.add_argument("--out", type=Path, help="keep every mission's directory here")
    p.add_argument("--plot", type=Path, help=f"default {PLOT.relative_to(ROOT)} (none if --quick)")
    args = p.parse_args(argv)
    exit_on_sigterm()
    losses = QUICK_LOSSES if args.quick else LOSSES
    profiles = QUICK_PROFILES if args.quick else MODEM_PROFILES
    lp = args.loss_profile
    points = [(lp, x) for x in losses] + [(prof, PROFILE_LOSS) for prof in profiles]
    seeds = [FIRST_SEED + k for k in range(args.runs)]
    done: dict[tuple[str, float], list[Outcome]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        base = args.out or Path(tmp)
        for prof, loss in dict.fromkeys(points):  # a point in both sweeps runs once
            done[prof, loss] = [
                mission(prof, loss, s, base / f"{prof}-loss{loss:g}-seed{s}") for s in seeds
            ]
    by_loss = {x: done[lp, x] for x in losses}
    by_profile = {prof: done[prof, PROFILE_LOSS] for prof in profiles}
    _table(f"extra loss ({lp})", [(f"{x:.0%}", o) for x, r in by_loss.items() for o in r])
    print()
    _table(
        f"modem profile ({PROFILE_LOSS:.0%} loss)",
        [(prof, o) for prof, r in by_profile.items() for o in r],
    )
    wall = sum(o.wall_s for r in done.values() for o in r)
    print(
        f"\n{len(done) * args.runs} missions (lockstep, 3 robots, 1 target, limit "
        f"{MAX_TIME_S:g} s), seeds {seeds[0]}..{seeds[-1]}, {wall:.0f} s of mission wall time"
    )
    out = args.plot or (None if args.quick else PLOT)
    if out is not None:
        plot(by_loss, by_profile, out, lp)
        out = out.resolve()
        print(f"plot: {out.relative_to(ROOT) if out.is_relative_to(ROOT) else out}")


if __name__ == "__main__":
    main()
