"""Chaos soak (issue 16): one long lockstep mission under random faults of every kind and
garbage on the mesh; what crashed, what was lost that should not have been, and how each
process's memory went over the run.

Run as ``python -m bench.bench_soak [--sim-minutes 30] [--seed 1] [--out DIR]``. The world
is wide (600 x 600 x 100 m) with six robots and two far targets, so the search outlasts
the run and every fault falls inside it. The faults are drawn from the seed: each kind of
``FAULT_KINDS`` ``--per-kind`` times (3 by default) at random times, robots and
parameters, each checked as a scenario's are (``mesh_corrupt`` garbles a robot's sensor
and modem topics, ``mesh_forge`` forges modem frames). Besides, the soak joins the
mission's mesh as the launcher (the one role that may say anything) and puts random
garbage on every key of every topic, ``--garbage-hz`` of it. Prints:

- crashes: each process's exit statuses (0, or -9 for an agent a fault killed) and any
  Traceback in the logs (should be none);
- the garbage sent, and what the processes refused of it (agents, sim, emulator);
- CAN frames lost per robot: sent by the agent and never reached the sim (the
  ``can_loss`` faults drop theirs after it: counted apart). At a time limit the sim ends
  first, so the agents' last round, 4 frames, has nobody to take it. An agent SIGKILLed
  by a fault counted its frames only up to its last status (1 Hz), so the ESC took more
  than it said it sent (about 200 a second of lag): such a row says so;
- memory: each process's resident size after the first 2 minutes of wall time and when
  the sim ended, and the slope of a line fitted in between (flat is what is wanted), and
  over each half of it (filling falls off, a leak keeps its slope), and the anonymous
  part's slope over the second half (heaps, stacks, buffers: what a leak grows; the rest
  is library pages read in as first used); then the peak while the launcher and the
  ground station write their reports and plots.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from bench.mission_procs import MissionRun, run_mission, scenario_text
from protocol import topics as T
from protocol.mission_key import load_key, write_key
from protocol.scenario import FAULT_KINDS, check_fault, parse_scenario
from protocol.transport.mesh_auth import MeshAuth
from protocol.transport.zenoh_config import make_config

WORLD = (600.0, 600.0, 100.0)
ROBOTS = [(280.0 + 10 * i, 300.0, 20.0) for i in range(6)]
TARGETS = [(40.0, 40.0, 60.0), (560.0, 560.0, 80.0)]
KILLED_NOTE = "SIGKILLed: the frames after its last 1 Hz status were never counted by it"
SETTLE_S = 120.0  # wall seconds before memory is judged: start-up, imports, caches


def _fault(kind: str, rng: np.random.Generator, limit_s: float) -> dict[str, object]:
    """One fault of ``kind`` with random time, robot and parameters (TOML table keys)."""
    at = round(float(rng.uniform(30.0, limit_s - 90.0)), 1)
    dur = round(float(rng.uniform(5.0, 40.0)), 1)
    robot = int(rng.integers(1, len(ROBOTS) + 1))
    p = round(float(rng.uniform(0.1, 0.9)), 2)
    f: dict[str, object] = {"kind": kind, "at_s": at}
    match kind:
        case "kill_agent" | "restart_agent":
            f["robot"] = robot
        case "acoustic_loss" | "acoustic_duplicate":
            f |= {"duration_s": dur, "rate": p}
        case "acoustic_partition":
            f |= {"duration_s": dur, "groups": [[1, 2, 3], [4, 5, 6]]}
        case "acoustic_burst":
            f |= {"duration_s": dur, "p_gb": p, "p_bg": round(1 - p, 2)}
        case "acoustic_delay":
            f |= {"duration_s": dur, "delay_s": round(p * 3, 2), "jitter_s": 0.5}
        case "acoustic_reorder":
            f |= {"duration_s": dur, "rate": p, "delay_s": 2.0}
        case "acoustic_corrupt":
            f |= {"duration_s": dur, "rate": p, "bits": int(rng.integers(1, 9))}
        case "can_loss":
            f |= {"duration_s": round(dur / 10, 1), "rate": p, "robot": robot}
        case "sensor_dropout":
            sensor = str(rng.choice(["imu", "depth", "intensity", "sonar", "fix"]))
            f |= {"duration_s": round(dur / 5, 1), "robot": robot, "sensor": sensor}
        case "gcs_loss":
            f["duration_s"] = dur
        case "mesh_corrupt" | "mesh_forge":
            f |= {"duration_s": dur, "robot": robot}
        case _:
            raise ValueError(f"the soak does not know fault kind {kind!r}")
    return f


def _toml(f: dict[str, object]) -> str:
    return "[[faults]]\n" + "".join(f"{k} = {json.dumps(v)}\n" for k, v in f.items())


def soak_scenario(minutes: float, seed: int, per_kind: int) -> str:
    limit = minutes * 60.0
    rng = np.random.default_rng(seed)
    faults = [_fault(k, rng, limit) for k in FAULT_KINDS for _ in range(per_kind)]
    text = scenario_text("soak", ROBOTS, TARGETS, seed=seed, max_time_s=limit, world_size_m=WORLD)
    text += "\n" + "\n".join(_toml(f) for f in sorted(faults, key=lambda f: f["at_s"]))
    sc = parse_scenario(text, "soak")  # a ScenarioError here is the benchmark's bug
    for f in sc.faults:
        check_fault(f, [r.id for r in sc.robots])
    return text


class Garbage:
    """Random bytes on every key of every topic, round-robin, from a launcher session on
    the mission's mesh (found in the launcher's log once the mission is up)."""

    def __init__(self, launcher_log: Path, key: bytes, hz: float) -> None:
        self.log, self.key, self.hz = launcher_log, key, hz
        self.sent = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        ids = range(1, len(ROBOTS) + 1)
        self.keys = [k for t in T.TOPICS for k in ([t.key(i) for i in ids] if t.per_robot
                                                  else [t.key()])]  # fmt: skip

    def _endpoint(self) -> str | None:
        while not self.stop.is_set():
            text = self.log.read_text(errors="replace") if self.log.exists() else ""
            if m := re.search(r"^mesh (tls/\S+),", text, re.M):
                return m.group(1)
            time.sleep(0.5)
        return None

    def _run(self) -> None:
        import zenoh

        ep = self._endpoint()
        if ep is None:
            return
        auth = MeshAuth(self.key, "launcher", tuple(range(1, len(ROBOTS) + 1)))
        rng = np.random.default_rng(4242)
        with zenoh.open(make_config(connect=[ep], listen=[], auth=auth)) as session:
            while not self.stop.wait(1.0 / self.hz):
                payload = os.urandom(int(rng.integers(0, 64)))
                session.put(self.keys[self.sent % len(self.keys)], payload)
                self.sent += 1


def _tracebacks(out: Path) -> dict[str, int]:
    return {p.name: n for p in sorted((out / "logs").glob("*.log"))
            if (n := p.read_text(errors="replace").count("Traceback"))}  # fmt: skip


def _slope(t: np.ndarray, mb: np.ndarray) -> float:
    """MB per 10 min of a line fitted to the samples."""
    return float(np.polyfit(t - t[0], mb, 1)[0]) * 600.0


def _memory(run: MissionRun) -> list[tuple[str, float, float, float, float, float, float, float]]:
    """(process, MB after SETTLE_S, MB when the sim ended, MB per 10 min fitted in between,
    the same over its first and its second half, the anonymous part's over the second
    half, MB at the peak after) per pid. A slope that falls from the first half to the
    second is start-up filling, not a leak; so is a file-backed part that grows while the
    anonymous part stays flat (library pages read in as first used, bounded by the files).
    The mission ends with the sim; after it the launcher and the ground station import
    matplotlib and draw their plots, a one-off step."""
    sim = [s for pid, s in run.cpu.rss.items() if run.cpu.names[pid] == "sim"]
    end = sim[0][-1][0] if sim else float("inf")
    rows = []
    for pid, series in run.cpu.rss.items():
        t0 = series[0][0]
        late = [row for row in series if row[0] - t0 >= SETTLE_S and row[0] <= end]
        if len(late) < 3:
            continue  # a short-lived process (a restarted agent's first life, say)
        t, mb, anon = np.array(late).T
        first, second = slice(None, len(t) // 2), slice(len(t) // 2, None)
        slopes = [_slope(t[k], mb[k]) for k in (slice(None), first, second)]
        after = max((row[1] for row in series if row[0] > end), default=float("nan"))
        rows.append((run.cpu.names[pid], float(mb[0]), float(mb[-1]), *slopes,
                     _slope(t[second], anon[second]), after))  # fmt: skip
    return sorted(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sim-minutes", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--per-kind", type=int, default=3, help="faults of each kind (default 3)")
    ap.add_argument("--garbage-hz", type=float, default=20.0, help="garbage messages a second")
    ap.add_argument("--out", type=Path, help="keep the mission's output here")
    args = ap.parse_args()
    text = soak_scenario(args.sim_minutes, args.seed, args.per_kind)
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp) / "soak"
        out.mkdir(parents=True, exist_ok=True)
        (out / "soak.toml").write_text(text)
        key = out / "mission.key"
        write_key(key)
        garbage = Garbage(out / "run" / "launcher.log", load_key(key), args.garbage_hz)
        garbage.thread.start()
        try:
            run = run_mission(out / "soak.toml", out / "run", "--lockstep", "--key", str(key))
        finally:
            garbage.stop.set()
            garbage.thread.join()
        rep = run.report
        faults = len(parse_scenario(text).faults)
        print(
            f"soak: {rep['sim_time_s']:.0f} sim s in {run.wall_s:.0f} wall s, lockstep, "
            f"{faults} faults ({len(FAULT_KINDS)} kinds); stop: {rep['stop_reason']}"
        )
        print("\n| process | exits |\n|---|---|")
        for name, codes in sorted(rep["processes"].items()):
            print(f"| {name} | {codes} |")
        print(f"\nTracebacks in the logs: {_tracebacks(out / 'run') or 0}")
        agents = sum(sum(r["mesh"]["rejected"].values()) for r in rep["robots"].values())
        emu_log = (out / "run" / "logs" / "acoustic.log").read_text(errors="replace")
        emulator = sum(int(n) for n in re.findall(r"rejected_\w+\s+(\d+)", emu_log))
        print(f"garbage: {garbage.sent} messages on {len(garbage.keys)} keys; refused by the "
              f"agents {agents}, the sim {rep['mesh']['rejected_by_sim']}, the emulator "
              f"{emulator} (the launcher's own watch refuses the rest)")  # fmt: skip
        # taken: what reached the sim, the can_loss faults' drops among it
        print("\n| robot | CAN sent by agent | taken by ESC | of those, dropped by faults | lost |")
        print("|---|---:|---:|---:|---:|")
        for rid, r in sorted(rep["robots"].items(), key=lambda kv: int(kv[0])):
            can = r["can"]
            lost = f"{can['sent_by_agent'] - can['taken_by_esc']}"
            if -9 in r["process"]["exit_codes"]:  # its count stops at its last status
                lost += f" ({KILLED_NOTE})"
            print(f"| {rid} | {can['sent_by_agent']} | {can['taken_by_esc']} | "
                  f"{sum(can['drops'].values())} | {lost} |")  # fmt: skip
        print(
            f"\n| process | RSS after {SETTLE_S:.0f} s (MB) | when the sim ended (MB) | "
            "MB / 10 min | first half | second half | anonymous, second half | "
            "peak after, writing the report (MB) |"
        )
        print("|---|---:|---:|---:|---:|---:|---:|---:|")
        for name, first, last, slope, early, later, anon, after in _memory(run):
            print(f"| {name} | {first:.1f} | {last:.1f} | {slope:+.2f} | {early:+.2f} | "
                  f"{later:+.2f} | {anon:+.2f} | {after:.1f} |")  # fmt: skip


if __name__ == "__main__":
    main()
