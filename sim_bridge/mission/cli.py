"""``asr-swarm mission``: every process of one scenario's mission, and its report.

Exit status: 0 every target locked; 1 not (the time limit, or the sim ended), or the
mission could not start; 2 bad input; 130 interrupted (SIGINT or SIGTERM), with the
report of what ran. Progress goes to stderr: one line redrawn on a terminal, else a line
every ``LINE_EVERY_S`` wall seconds (a log, a CI job, a VM's console).
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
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


INTERRUPTED = 130  # the shell's 128 + SIGINT
LINE_EVERY_S = 10.0


def _status_line(w: Watch) -> str:
    if not w.clock_heard:
        return "starting the sim, the emulator and the agents"
    stages = Counter(Stage(s.stage).name.lower() for s in w.status.values())
    text = " ".join(f"{n} {k}" for n, k in sorted(stages.items()))
    rtf = f"  rtf {w.sim.real_time_factor:4.1f}" if w.sim else ""
    locked = f"locked {len(w.locked_at)}/{len(w.sc.targets)}"
    return f"t={w.t:7.1f} s{rtf}  {locked}  robots: {text}"


class Progress:
    """The status line: redrawn in place on a terminal, else a plain line now and then."""

    def __init__(self, tty: bool) -> None:
        self.tty = tty
        self._next = 0.0

    def __call__(self, w: Watch) -> None:
        if self.tty:
            print(f"\r{_status_line(w):<80}", end="", file=sys.stderr, flush=True)
        elif (now := time.monotonic()) >= self._next:
            self._next = now + LINE_EVERY_S
            print(_status_line(w), file=sys.stderr, flush=True)


def _say_stopping(stop: threading.Event) -> None:
    """Say so the moment a signal comes: stopping the processes takes seconds."""
    stop.wait()
    print("\nstopping: ending every process and writing the report", file=sys.stderr, flush=True)


def _positive(text: str) -> bool:
    try:
        return float(text) > 0
    except ValueError:
        return False


def run(args: argparse.Namespace) -> int:
    """Run the mission; its exit status as the module's text says."""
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
    threading.Thread(target=_say_stopping, args=(stop,), name="say-stopping", daemon=True).start()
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
    # where a tool may join (with the mission key: asr-swarm credentials, or bus kwargs)
    print(f"mesh {mission.endpoint}, key {mission.key_path}", file=sys.stderr, flush=True)
    try:
        report = mission.run(stop, Progress(sys.stderr.isatty()))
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
    print(f"stopped: {report['stop_reason']}; sim {report['sim_time_s']} s in {wall} s wall; "
          f"report {where}")  # fmt: skip
    if report["stop_reason"] == "interrupted":
        return INTERRUPTED
    return 0 if report["all_locked"] else 1
