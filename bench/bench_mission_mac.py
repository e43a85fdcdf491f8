"""Whole missions per modem and MAC: what reaches the other robots, and the time to lock.

Run as ``python -m bench.bench_mission_mac [--profiles A,B] [--macs A,B] [--runs N]``:
the mission of ``bench_mission_loss`` (three robots, one target, lockstep, every process)
with no extra loss, on each modem profile with each MAC of the scenario's ``[acoustic]
mac`` (the profiles' own is ``aloha``). Prints one table: locked, time to lock, and the
emulator's outcome per (frame, receiver) pair, delivered or lost and why.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from bench.args import names
from bench.bench_mission_loss import FIRST_SEED, Outcome, lost_by_cause, mission
from bench.mission_procs import exit_on_sigterm
from protocol.scenario import MACS, MODEM_PROFILES

PROFILES = ("micromodem-rate0", "nanomodem", "s2c")


def _row(profile: str, mac: str, o: Outcome) -> str:
    total = sum(o.outcomes.values())
    when = f"{o.time_s:.1f}" if o.time_s is not None else "–"
    delivered = o.outcomes.get("delivered", 0)
    return (
        f"| {profile} | {mac} | {o.seed} | {f'yes, robot {o.by}' if o.locked else 'no'} "
        f"| {when} | {o.wall_s:.1f} | {delivered} of {total} ({delivered / max(1, total):.0%}) "
        f"| {lost_by_cause(o.outcomes)} |"
    )


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m bench.bench_mission_mac")
    p.add_argument("--profiles", default=",".join(PROFILES), help="comma-separated profiles")
    p.add_argument("--macs", default=",".join(MACS), help="comma-separated MACs")
    p.add_argument("--runs", type=int, default=1, help="missions per point")
    args = p.parse_args(argv)
    profiles = names(args.profiles, MODEM_PROFILES, "--profiles")
    macs = names(args.macs, MACS, "--macs")
    exit_on_sigterm()
    print("| modem | MAC | seed | locked | time to lock (sim s) | wall s | delivered "
          "| lost, by cause |")  # fmt: skip
    print("|---|---|---:|---|---:|---:|---:|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for profile in profiles:
            for mac in macs:
                for k in range(args.runs):
                    seed = FIRST_SEED + k
                    out = Path(tmp) / f"{profile}-{mac}-{seed}"
                    print(_row(profile, mac, mission(profile, 0.0, seed, out, mac)), flush=True)


if __name__ == "__main__":
    main()
