"""The mission launcher: every process of a mission for one scenario, and its report.

Starts the sim bridge (lockstep by default), the acoustic emulator, one agent per robot
(armed and searching from the start) and the ground station (headless, recording a
tlog) as separate processes on one loopback mesh; watches the mesh for the truth, the
agents' status, the link statistics and the LOCKED frames; stops every process when all
targets are locked or time runs out (or on Ctrl-C); and writes ``report.json``.

A target counts as locked when a robot broadcasts LOCKED within the lock radius (plus
half a metre) of it, judged against the truth: the launcher, unlike the robots, may know
where the targets are.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from protocol import messages as m
from protocol import topics as T
from protocol.acoustic import FrameError, Locked, decode
from protocol.mission_key import load_key, write_key
from protocol.scenario import Scenario, radius_for
from protocol.zenoh_config import make_config

STOP_GRACE_S = 10.0


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    """A port free on 127.0.0.1 now (TCP by default) for a process about to listen on it."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Watch:
    """What the launcher has seen on the mesh (filled by Zenoh's callback threads)."""

    sc: Scenario
    key: bytes
    t: float = 0.0
    truth: dict[int, m.Truth] = field(default_factory=dict)
    path_m: Counter[int] = field(default_factory=Counter)
    status: dict[int, m.AgentStatus] = field(default_factory=dict)
    ekf_sq: dict[int, list[float]] = field(default_factory=lambda: defaultdict(list))
    acoustic: m.AcousticStats | None = None
    locked_at: dict[int, tuple[float, int]] = field(default_factory=dict)  # target -> (t, by)

    def on_clock(self, c: m.Clock) -> None:
        self.t = max(self.t, c.t)

    def on_truth(self, tr: m.Truth) -> None:
        last = self.truth.get(tr.id)
        if last is not None:
            self.path_m[tr.id] += math.dist(last.position_m, tr.position_m)
        self.truth[tr.id] = tr

    def on_status(self, st: m.AgentStatus) -> None:
        self.status[st.id] = st
        tr = self.truth.get(st.id)
        if tr is not None and st.t > 5.0:
            self.ekf_sq[st.id].append(math.dist(tr.position_m, st.position_m) ** 2)

    def on_tx(self, tx: m.AcousticTx) -> None:
        try:
            frame = decode(tx.frame, self.key)
        except FrameError:
            return
        if not isinstance(frame, Locked):
            return
        reach = radius_for(self.sc.signal.lock, self.sc.signal) + 0.5
        for k, target in enumerate(self.sc.targets):
            if k not in self.locked_at and math.dist(frame.position, target.position_m) <= reach:
                self.locked_at[k] = (tx.t, frame.src)

    @property
    def all_locked(self) -> bool:
        return len(self.locked_at) == len(self.sc.targets)


def _subscribe(session: Any, watch: Watch) -> list[Any]:
    def sink(topic: T.Topic, fn: Any) -> Any:
        def take(sample: Any) -> None:
            # a bad frame is not ours to count: the processes count their own rejects
            with contextlib.suppress(T.MessageError):
                fn(topic.decode(sample.payload.to_bytes()))

        return take

    subs = [
        (T.CLOCK.key(), sink(T.CLOCK, watch.on_clock)),
        (T.TRUTH.wildcard(), sink(T.TRUTH, watch.on_truth)),
        (T.AGENT_STATUS.wildcard(), sink(T.AGENT_STATUS, watch.on_status)),
        (T.ACOUSTIC_TX.wildcard(), sink(T.ACOUSTIC_TX, watch.on_tx)),
        (T.ACOUSTIC_STATS.key(), sink(T.ACOUSTIC_STATS, lambda s: setattr(watch, "acoustic", s))),
    ]
    return [session.declare_subscriber(k, f) for k, f in subs]


class Mission:
    def __init__(
        self,
        scenario_path: Path,
        sc: Scenario,
        out: Path,
        *,
        lockstep: bool = True,
        speedup: str = "max",
        key_path: Path | None = None,
    ) -> None:
        self.path, self.sc, self.out = scenario_path, sc, out
        self.lockstep, self.speedup = lockstep, speedup
        out.mkdir(parents=True, exist_ok=True)
        (out / "logs").mkdir(exist_ok=True)
        if key_path is None:
            key_path = out / "mission.key"
            write_key(key_path)  # a fresh secret per mission
        self.key_path = key_path
        self.watch = Watch(sc, load_key(key_path))
        self.procs: dict[str, subprocess.Popen] = {}
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.mav_port = free_port(socket.SOCK_DGRAM)

    def _start(self, name: str, *args: str) -> None:
        log = open(self.out / "logs" / f"{name}.log", "w")  # noqa: SIM115 (lives with the process)
        self.procs[name] = subprocess.Popen(
            [sys.executable, "-m", "asr_swarm", *args],
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,  # Ctrl-C reaches the launcher, which stops them in order
        )

    def start(self) -> None:
        sc, ep, key = str(self.path), self.endpoint, str(self.key_path)
        sim = ["sim", "--scenario", sc, "--listen", ep, "--speedup", self.speedup]
        self._start("sim", *sim, *(["--lockstep"] if self.lockstep else []))
        self._start("gcs", "gcs", "--listen", f"udpin:127.0.0.1:{self.mav_port}", "--key", key,
                    "--headless", "--tlog", str(self.out / "mission.tlog"),
                    "--report", str(self.out / "gcs"))  # fmt: skip
        self._start("acoustic", "acoustic", "--scenario", sc, "--connect", ep)
        for r in self.sc.robots:
            self._start(f"agent{r.id}", "agent", "--scenario", sc, "--id", str(r.id),
                        "--connect", ep, "--key", key, "--autostart",
                        "--gcs", f"udpout:127.0.0.1:{self.mav_port}")  # fmt: skip

    def run(self, stop: threading.Event, progress: Any = None) -> dict[str, Any]:
        import zenoh

        wall0 = time.monotonic()
        session = zenoh.open(make_config(connect=[self.endpoint]))
        subs = _subscribe(session, self.watch)
        self.start()
        w = self.watch
        try:
            while not stop.is_set():
                if w.all_locked or w.t >= self.sc.limits.max_time_s - 1e-6:
                    break
                if self.procs["sim"].poll() is not None:
                    break
                if progress:
                    progress(w)
                stop.wait(0.5)
        finally:
            self.stop()
            for s in subs:
                s.undeclare()
            session.close()
        report = self.report(time.monotonic() - wall0)
        (self.out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
        return report

    def stop(self) -> None:
        """Agents first (they disable their thrusters), then the rest; none left behind."""
        order = [n for n in self.procs if n.startswith("agent")] + ["acoustic", "gcs", "sim"]
        for name in order:
            p = self.procs.get(name)
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + STOP_GRACE_S
        for p in self.procs.values():
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()

    def report(self, wall_s: float) -> dict[str, Any]:
        w = self.watch
        targets = []
        for k, tg in enumerate(self.sc.targets):
            at = w.locked_at.get(k)
            targets.append(
                {
                    "position_m": list(tg.position_m),
                    "locked": at is not None,
                    "locked_at_s": None if at is None else round(at[0], 3),
                    "locked_by": None if at is None else at[1],
                }
            )
        robots = {}
        for r in self.sc.robots:
            st = w.status.get(r.id)
            sq = w.ekf_sq.get(r.id, [])
            robots[str(r.id)] = {
                "loops": {
                    name: {
                        "rate_hz": f.rate_hz,
                        "lateness_p99_ms": round(f.lateness_p99_ms, 3),
                        "overruns": f.overruns,
                        "slips": f.slips,
                    }
                    for name, f in (st.loops.items() if st else ())
                },
                "ekf_error_rms_m": round(float(np.sqrt(np.mean(sq))), 3) if sq else None,
                "path_length_m": round(w.path_m[r.id], 1),
                "counters": dict(st.counters) if st else {},
                "exit_code": self.procs[f"agent{r.id}"].returncode,
            }
        acoustic: Counter[str] = Counter()
        for link in w.acoustic.links if w.acoustic else ():
            acoustic.update(link.outcomes)
        return {
            "scenario": self.sc.name,
            "all_locked": w.all_locked,
            "targets": targets,
            "sim_time_s": round(w.t, 3),
            "wall_time_s": round(wall_s, 3),
            "mode": "lockstep" if self.lockstep else f"speedup {self.speedup}",
            "robots": robots,
            "acoustic": {"outcomes": dict(acoustic)},
            "processes": {n: p.returncode for n, p in self.procs.items()},
        }
