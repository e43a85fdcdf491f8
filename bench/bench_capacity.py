"""How many robots this machine runs in real time: every agent's tasks within budget and
the sim keeping up with the wall clock.

Run as ``python -m bench.bench_capacity [--seconds S] [--robots 6,9,12,15,18,21]``: for
each N in turn, N robots spread over the paper's world (ids 1..N, at least 8 m apart,
the paper's signal and targets); the sim bridge in real time (``--speedup 1``, no
lockstep), the acoustic emulator and N agents (``--autostart --gcs none``), as
``bench_agents`` runs six. Once every agent reports (and 3 s more, so start-up is left
out), S seconds (default 40) are measured from the agents' AgentStatus and the sim's
SimStats. N holds if no task of any robot overran its budget in that window and the
sim's real-time factor, its own (since its start) and over the window, is at least
0.98. Stops after the first N that does not hold (``--all``: tries every N); prints a
table, with the overruns by task, and the answer. ``--baseline COMMIT``: before each N of
ours, that commit's own code measured by its own bench_capacity (``bench.baseline``; our
decoder may not read its messages), its rows printed after ours.
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bench.baseline import Tree, checkout
from bench.mission_procs import (
    Mesh,
    Procs,
    Vec3,
    exit_on_sigterm,
    process_cpu_s,
    scenario_text,
    start_swarm,
)
from protocol import messages as m
from protocol import topics as T
from protocol.mission_key import load_key, write_key
from sim_bridge.mission.procs import free_port

NS = (6, 9, 12, 15, 18, 21)
AIM = 20  # the issue's
RTF_MIN = 0.98
SETTLE_S = 3.0
MARGIN_M, MIN_GAP_M = 10.0, 8.0  # from the walls, between robots


def positions(n: int, size: float = 100.0, seed: int = 0) -> list[Vec3]:
    """n points in the box, MARGIN_M from the walls and MIN_GAP_M apart; the same seed
    gives the same first points for every n."""
    rng = np.random.default_rng(seed)
    out: list[Vec3] = []
    while len(out) < n:
        p = tuple(rng.uniform(MARGIN_M, size - MARGIN_M, 3).tolist())
        if all(math.dist(p, q) >= MIN_GAP_M for q in out):
            out.append(p)
    return out


@dataclass
class Snapshot:
    wall: float
    status: dict[int, m.AgentStatus]
    sim: tuple[float, m.SimStats]  # when it arrived, the sim's latest
    cpu_s: float  # every process's CPU seconds so far


def _cpu_s(procs: Procs) -> float:
    return sum(process_cpu_s(p.pid) or 0.0 for p in procs.procs)


def snapshot(mesh: Mesh, procs: Procs) -> Snapshot:
    return Snapshot(
        time.monotonic(), mesh.latest(T.AGENT_STATUS), mesh.arrivals(T.SIM_STATS)[-1], _cpu_s(procs)
    )


def wait_up(mesh: Mesh, n: int, timeout_s: float) -> int:
    """Wait until all n agents and the sim have reported; how many agents had."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if len(mesh.latest(T.AGENT_STATUS)) == n and mesh.arrivals(T.SIM_STATS):
            break
        time.sleep(0.5)
    return len(mesh.latest(T.AGENT_STATUS))


@dataclass
class Row:
    n: int
    up: int
    p99_ms: float = math.nan  # the fast loop's lateness, worst robot (last 2000 runs)
    max_ms: float = math.nan  # the same, since the agent started
    overruns: dict[str, int] = field(default_factory=dict)  # by task, all robots, window
    slips: int = 0
    rtf: float = math.nan  # the sim's own figure, since it started
    rtf_window: float = math.nan
    cores: float = math.nan  # CPU seconds of every process per wall second, in the window

    @property
    def holds(self) -> bool:
        return (
            self.up == self.n
            and not any(self.overruns.values())
            and self.rtf >= RTF_MIN
            and self.rtf_window >= RTF_MIN
        )


def _count(a: Snapshot, b: Snapshot, what: str) -> Counter[str]:
    """Overruns or slips between two snapshots, by task, summed over the robots."""
    out: Counter[str] = Counter()
    for rid, st in b.status.items():
        before = a.status[rid].loops
        for task, f in st.loops.items():
            out[task] += getattr(f, what) - (getattr(before[task], what) if task in before else 0)
    return out


def row(n: int, a: Snapshot, b: Snapshot) -> Row:
    fast = [s.loops["fast"] for s in b.status.values() if "fast" in s.loops]
    (wa, sa), (wb, sb) = a.sim, b.sim
    return Row(
        n,
        len(b.status),
        p99_ms=max(f.lateness_p99_ms for f in fast),
        max_ms=max(f.lateness_max_ms for f in fast),
        overruns=dict(_count(a, b, "overruns")),
        slips=sum(_count(a, b, "slips").values()),
        rtf=sb.real_time_factor,
        rtf_window=(sb.t - sa.t) / (wb - wa) if wb > wa else math.nan,
        cores=(b.cpu_s - a.cpu_s) / (b.wall - a.wall),
    )


def measure(n: int, seconds: float, tmp: Path) -> Row:
    """Run N robots in real time and measure ``seconds`` of it; every process stopped."""
    path = tmp / f"capacity{n}.toml"
    path.write_text(scenario_text(f"capacity{n}", positions(n)))
    key = tmp / "mission.key"
    write_key(key)
    ep = f"tls/127.0.0.1:{free_port()}"
    with Procs() as procs:
        start_swarm(procs, path, range(1, n + 1), ep, key)
        with Mesh(ep, (T.AGENT_STATUS, T.SIM_STATS), load_key(key)) as mesh:
            up = wait_up(mesh, n, timeout_s=30.0 + 3.0 * n)
            if up < n:
                return Row(n, up)
            time.sleep(SETTLE_S)
            a = snapshot(mesh, procs)
            time.sleep(seconds)
            b = snapshot(mesh, procs)
    return row(n, a, b)


def _f(x: float, spec: str) -> str:
    return "–" if math.isnan(x) else format(x, spec)


def _print(rows: list[Row], seconds: float) -> None:
    print("| robots | agents up | fast-loop lateness p99, worst robot (ms) | max (ms) "
          "| overruns | slips | sim RTF | sim RTF, window | cores busy | holds |")  # fmt: skip
    print("|---:|---:|---:|---:|---|---:|---:|---:|---:|---|")
    for r in rows:
        over = ", ".join(f"{k} {n}" for k, n in r.overruns.items() if n) or "0"
        cells = [str(r.n), str(r.up), _f(r.p99_ms, ".2f"), _f(r.max_ms, ".1f"), over,
                 str(r.slips), _f(r.rtf, ".3f"), _f(r.rtf_window, ".3f"), _f(r.cores, ".2f"),
                 "yes" if r.holds else "no"]  # fmt: skip
        print(f"| {' | '.join(cells)} |")
    print(f"\nThis machine holds {_answer(rows)} in real time (the aim is {AIM}); measured "
          f"over {seconds:g} s once every agent reported. Overruns and slips: every task of "
          "every robot in that window; lateness p99: the last 2000 runs; max: since the agent "
          "started; cores busy: CPU seconds of all the processes per wall second.")  # fmt: skip


def _answer(rows: list[Row]) -> str:
    """What the rows say, per N in the order tried: an N run more than once holds only if
    every run of it held (a mixed N is said as such)."""
    runs: dict[int, list[bool]] = {}
    for r in rows:
        runs.setdefault(r.n, []).append(r.holds)
    ns = list(runs)
    first = next((k for k, n in enumerate(ns) if not all(runs[n])), len(ns))
    if first == 0:
        answer = f"fewer than {ns[0]} robots"
    elif first == len(ns):
        answer = f"at least {ns[-1]} robots (the most tried)"
    else:
        answer = f"{ns[first - 1]} robots, not {ns[first]}"
    later = [n for n in ns[first + 1 :] if all(runs[n])]
    if later:
        answer += f" (though N = {', '.join(map(str, later))} held)"
    mixed = [
        f"N = {n} held in {sum(v)} of {len(v)} runs" for n, v in runs.items() if 0 < sum(v) < len(v)
    ]
    if mixed:
        answer += f"; {', '.join(mixed)}"
    return answer


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m bench.bench_capacity")
    p.add_argument("--seconds", type=float, default=40.0, help="measured, per N")
    p.add_argument("--robots", default=",".join(map(str, NS)), help="the N to try, in order")
    p.add_argument("--all", action="store_true", help="go on after an N that does not hold")
    p.add_argument("--baseline", metavar="COMMIT",
                   help="before each N of ours, the same N measured by COMMIT's own code and "
                   "its own bench_capacity (a worktree with its own environment)")  # fmt: skip
    args = p.parse_args(argv)
    exit_on_sigterm()
    base = checkout(args.baseline) if args.baseline else None
    rows: list[Row] = []
    base_tables: list[list[str]] = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in (int(x) for x in args.robots.split(",")):
            if base is not None:
                base_tables.append(_baseline_table(base, n, args.seconds))
            t0 = time.monotonic()
            rows.append(measure(n, args.seconds, Path(tmp)))
            print(f"N = {n}: {time.monotonic() - t0:.0f} s wall", file=sys.stderr)
            base_holds = bool(base_tables) and "| yes |" in "".join(base_tables[-1][2:])
            if not (rows[-1].holds or base_holds or args.all):
                break
    _print(rows, args.seconds)
    if base is not None:
        print(f"\n{base.label}, measured by its own bench_capacity, each N just before ours:\n")
        head = next((t[:2] for t in base_tables if len(t) > 2), [])
        print("\n".join(head + [line for t in base_tables for line in t[2:]]))


def _baseline_table(tree: Tree, n: int, seconds: float) -> list[str]:
    """N robots as ``tree``'s own bench_capacity measures them (its messages need not be
    ours to decode): the lines of the table it printed, its header first."""
    cmd = [str(tree.python), "-m", "bench.bench_capacity", "--robots", str(n),
           "--seconds", f"{seconds:g}"]  # fmt: skip
    out = subprocess.run(cmd, cwd=tree.root, capture_output=True, text=True).stdout
    table = [line for line in out.splitlines() if line.startswith("|")]
    return table if len(table) > 2 else ["", "", f"| {n} | its bench printed no table |"]


if __name__ == "__main__":
    main()
