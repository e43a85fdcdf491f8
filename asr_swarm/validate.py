"""``asr-swarm validate FILE``: check a scenario and summarise it."""

from __future__ import annotations

import argparse

from protocol.scenario import Scenario, load_scenario, radius_for


def configure(parser: argparse.ArgumentParser) -> None:
    """Declare the command's arguments."""
    parser.add_argument("scenario", metavar="FILE", help="scenario file (TOML)")


def summary(sc: Scenario) -> str:
    """A short human summary of a checked scenario."""
    s = sc.signal
    w = sc.world.size_m
    lines = [
        f"scenario  {sc.name} (seed {sc.seed})",
        f"world     {w[0]:g} x {w[1]:g} x {w[2]:g} m, time limit {sc.limits.max_time_s:g} s",
        f"robots    {len(sc.robots)}: ids {', '.join(str(r.id) for r in sc.robots)}",
        f"targets   {len(sc.targets)}",
        f"obstacles {len(sc.obstacles)}",
        f"notice    S > {s.notice:g} within {radius_for(s.notice, s):.2f} m of a target "
        f"(i_max/notice = {s.i_max / s.notice:.2f} m)",
        f"lock      S >= {s.lock:g} within {radius_for(s.lock, s):.2f} m "
        f"(i_max/lock = {s.i_max / s.lock:.2f} m)",
        f"acoustic  {sc.acoustic.profile if sc.acoustic else 'ideal (no [acoustic] table)'}",
        f"faults    {len(sc.faults)}"
        + (
            ": " + ", ".join(f"{f.__struct_config__.tag}@{f.at_s:g}s" for f in sc.faults)
            if sc.faults
            else ""
        ),
    ]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Print the summary and return 0."""
    print(summary(load_scenario(args.scenario)))
    return 0
