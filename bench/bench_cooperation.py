"""What cooperation buys on each modem: the brain against itself with its modem off.

For every modem profile at each extra frame loss (0% and 30% by default), I-ABC and
``solo`` (the same brain with the same parameters, its modem off) run on the same seeds,
every frame through the acoustic channel model in-process (as ``asr-swarm study`` does
when a scenario names a modem). Per row: the frames the brains offered (each once per
intended receiver) and the share delivered, the channel's utilisation (airtime on the
water over the time to lock all, summed over the robots: under TDMA at most 1), the
median time to lock all of both, and the cooperation gain (solo's median over I-ABC's,
paired by seed, with a percentile-bootstrap 95% interval). ``solo`` sends nothing, so it
is the same on every modem and runs once.

The "in range" columns split each median: when the last target first came within a
robot's notice radius (truth), which is what the search took, before the noticing, the
auction and the capture.

Run as ``python -m bench.bench_cooperation [--runs N] [--scenario FILE] [--family NAME]
[--tuned FILE] [--profiles A,B,...] [--losses P,P,...] [--jobs J] [--png FILE]
[--json FILE]``: ``--family``
places robots and targets anew per seed (``asr-swarm study --family``), ``--tuned`` gives
both I-ABC's parameters from a study's ``tuned.json``. Prints a Markdown table and
plots the gain against modem and loss (``docs/figures/cooperation_gain.png`` by default).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import msgspec
import numpy as np
from matplotlib.figure import Figure

from bench.args import losses as read_losses
from bench.args import names
from protocol.modems import modem_for
from protocol.scenario import MODEM_PROFILES, Acoustic, Scenario, load_scenario
from sim_bridge.study.engine import make_engine
from sim_bridge.study.family import FAMILIES
from sim_bridge.study.report import all_in_range
from sim_bridge.study.run import RunOptions, RunResult, run_one
from sim_bridge.study.stats import ratio_ci
from sim_bridge.study.tuning import read_tuned

ROOT = Path(__file__).resolve().parent.parent
METHOD = "iabc"  # the brain that solo is with its modem off


def _scenario(
    path: Path, family: str | None, seed: int, profile: str | None, loss: float
) -> Scenario:
    sc = load_scenario(path)
    if family:
        sc = FAMILIES[family](sc, seed)
    acoustic = None if profile is None else Acoustic(profile=profile, loss=loss or None)
    return msgspec.structs.replace(sc, acoustic=acoustic)


def _run(
    path: str, family: str | None, profile: str | None, loss: float, method: str, seed: int,
    tuned: dict,
) -> RunResult:  # fmt: skip
    sc = _scenario(Path(path), family, seed, profile, loss)
    params = msgspec.structs.replace(sc.search, **tuned) if tuned else None
    return run_one(sc, method, seed, RunOptions(params=params))


def _utilisation(sc: Scenario, runs: list[RunResult]) -> float:
    """Median over runs of the airtime the robots put on the water over the run's length."""
    spec = modem_for(sc.acoustic)
    n = len(sc.robots)
    shares = [
        (r.frames_sent * spec.preamble_s + 8.0 * r.bytes_sent_per_robot * n / spec.bitrate_bps)
        / r.time_to_all_locked_s
        for r in runs
    ]
    return float(np.median(shares))


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m bench.bench_cooperation")
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "corner-launch.toml")
    p.add_argument("--family", choices=sorted(FAMILIES))
    p.add_argument("--tuned", type=Path, help="a study's tuned.json: each method's parameters")
    p.add_argument("--profiles", default=",".join(MODEM_PROFILES), help="modem profiles")
    p.add_argument("--losses", default="0,0.3", help="extra frame losses, comma-separated")
    p.add_argument("--jobs", type=int, default=0)
    p.add_argument("--png", type=Path, default=ROOT / "docs" / "figures" / "cooperation_gain.png")
    p.add_argument("--json", type=Path)
    args = p.parse_args(argv)
    losses = read_losses(args.losses, "--losses")
    profiles = names(args.profiles, tuple(MODEM_PROFILES), "--profiles")
    tuned = read_tuned(args.tuned) if args.tuned else {}
    if args.tuned and METHOD not in tuned:
        p.error(f"--tuned {args.tuned}: no parameters for {METHOD}")
    params = tuned.get(METHOD, {})
    seeds = [1000 + i for i in range(args.runs)]
    rows = [(prof, loss) for prof in profiles for loss in losses]
    where = (str(args.scenario), args.family)
    tasks = [(*where, None, 0.0, "solo", s, params) for s in seeds]
    tasks += [(*where, prof, loss, METHOD, s, params) for prof, loss in rows for s in seeds]
    results = make_engine(None, args.jobs).map(_run, tasks)
    solo = {r.seed: r.time_to_all_locked_s for r in results[: len(seeds)]}
    solo_in_range = float(np.median([all_in_range(r) for r in results[: len(seeds)]]))
    out = []
    for k, (prof, loss) in enumerate(rows):
        runs = results[len(seeds) * (k + 1) : len(seeds) * (k + 2)]
        coop = {r.seed: r.time_to_all_locked_s for r in runs}
        offered = sum(r.frames_offered for r in runs)
        out.append({
            "profile": prof, "loss": loss,
            "frames_offered": offered,
            "delivered": sum(r.frames_delivered for r in runs) / offered if offered else None,
            "utilisation": _utilisation(_scenario(args.scenario, None, 0, prof, loss), runs),
            "success": float(np.mean([r.success for r in runs])),
            "median_s": float(np.median(list(coop.values()))),
            "solo_median_s": float(np.median(list(solo.values()))),
            "in_range_median_s": float(np.median([all_in_range(r) for r in runs])),
            "solo_in_range_median_s": solo_in_range,
            "gain": float(np.median(list(solo.values())) / np.median(list(coop.values()))),
            "gain_ci95": ratio_ci(coop, solo),
        })  # fmt: skip
    print(f"| modem | extra loss | frames offered | delivered | utilisation | success | "
          f"{METHOD} median (s) | solo median (s) | in range, {METHOD} / solo (s) | "
          f"gain [95% CI] |")  # fmt: skip
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---|")
    for r in out:
        lo, hi = r["gain_ci95"]
        in_range = f"{r['in_range_median_s']:.1f} / {r['solo_in_range_median_s']:.1f}"
        delivered = "–" if r["delivered"] is None else f"{r['delivered']:.1%}"
        print(f"| {r['profile']} | {r['loss']:.0%} | {r['frames_offered']} | {delivered} | "
              f"{r['utilisation']:.2f} | {r['success']:.0%} | {r['median_s']:.1f} | "
              f"{r['solo_median_s']:.1f} | {in_range} | "
              f"{r['gain']:.2f} [{lo:.2f}, {hi:.2f}] |")  # fmt: skip
    fig = Figure(figsize=(9, 4))
    ax = fig.subplots()
    width = 0.8 / len(losses)
    for j, loss in enumerate(losses):
        rs = {r["profile"]: r for r in out if r["loss"] == loss}
        xs = [i + width * (j - (len(losses) - 1) / 2) for i, n in enumerate(profiles) if n in rs]
        ys = [rs[n]["gain"] for n in profiles if n in rs]
        lo = [rs[n]["gain"] - rs[n]["gain_ci95"][0] for n in profiles if n in rs]
        hi = [rs[n]["gain_ci95"][1] - rs[n]["gain"] for n in profiles if n in rs]
        err = np.array([lo, hi])
        ax.bar(xs, ys, width, yerr=err, capsize=3, label=f"extra loss {loss:.0%}")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xticks(range(len(profiles)), profiles, rotation=20)
    where = f"{args.family} family" if args.family else args.scenario.stem
    title = f"{METHOD} against solo, {where}, {args.runs} paired runs"
    ax.set(ylabel="cooperation gain (solo / cooperative)", title=title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(args.png, dpi=110)
    print(f"\nplot: {args.png}; seeds {seeds[0]}..{seeds[-1]}")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
