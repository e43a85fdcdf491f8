"""``asr-swarm mission``: every process of one scenario's mission, and its report."""

from __future__ import annotations

import argparse
import sys
import threading
from collections import Counter
from pathlib import Path
from typing import TYPE_CHECKING

from protocol.acoustic import Stage
from protocol.errors import InputError
from protocol.mission_key import load_key
from protocol.scenario import load_scenario
from protocol.shutdown import stop_on_signals

if TYPE_CHECKING:
    from sim_bridge.mission.watch import Watch


def configure(parser: argparse.ArgumentParser) -> None:
    """Declare the command's arguments."""
    a = parser.add_argument
    a("--scenario", required=True, metavar="FILE", help="scenario file (TOML)")
    a("--out", required=True, type=Path, metavar="DIR", help="report, tlog and logs go here")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--lockstep", action="store_true", help="lockstep, unpaced (the default)")
    mode.add_argument("--speedup", metavar="K", help="real time scaled by K, no lockstep")
    a("--key", type=Path, metavar="FILE", help="mission key (default: a fresh one in DIR)")
    a("--method", default="iabc", metavar="NAME",
      help="every agent's search method (default iabc; solo: the modem off)")  # fmt: skip


def _progress(w: Watch) -> None:
    stages = Counter(Stage(s.stage).name.lower() for s in w.status.values())
    text = " ".join(f"{n} {k}" for n, k in sorted(stages.items()))
    rtf = f"  rtf {w.sim.real_time_factor:4.1f}" if w.sim else ""
    locked = f"locked {len(w.locked_at)}/{len(w.sc.targets)}"
    print(f"\rt={w.t:7.1f} s{rtf}  {locked}  robots: {text:<48}", end="", file=sys.stderr)


def _positive(text: str) -> bool:
    try:
        return float(text) > 0
    except ValueError:
        return False


def run(args: argparse.Namespace) -> int:
    """Run the mission; 0 when every target was locked, 1 when not."""
    sc = load_scenario(args.scenario)
    if args.key:
        load_key(args.key)
    from firmware_py.search import parse_method

    try:
        parse_method(args.method)
    except ValueError as exc:
        raise InputError(f"--method: {exc}") from None
    if args.speedup is not None and not _positive(args.speedup):
        raise InputError(f"--speedup must be a positive number, got {args.speedup}")
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--out {args.out}: cannot make the directory ({exc.strerror})") from None
    from sim_bridge.mission.launcher import Mission, MissionError

    stop = threading.Event()
    stop_on_signals(stop)
    lockstep = args.speedup is None
    mission = Mission(
        Path(args.scenario),
        sc,
        args.out,
        lockstep=lockstep,
        speedup="max" if lockstep else str(args.speedup),
        key_path=args.key,
        method=args.method,
    )
    try:
        report = mission.run(stop, _progress if sys.stderr.isatty() else None)
    except MissionError as exc:
        print(f"\nerror: {exc}", file=sys.stderr)
        return 1
    print(file=sys.stderr)
    for t in report["targets"]:
        where = ", ".join(f"{v:g}" for v in t["position_m"])
        state = (
            f"locked at {t['locked_at_s']} s by robot {t['locked_by']}"
            if t["locked"]
            else "not locked"
        )
        print(f"target ({where}): {state}")
    wall, where = report["wall_time_s"], args.out / "report.json"
    print(f"sim {report['sim_time_s']} s in {wall} s wall; report {where}")
    return 0 if report["all_locked"] else 1
