"""The mission launcher: every process of a mission for one scenario, and its report.

Starts the sim bridge (lockstep by default), the acoustic emulator, one agent per robot
(armed and searching from the start, recording its CAN bus) and the ground station
(headless, recording a tlog) as separate processes on one loopback mesh; carries out the
scenario's launcher faults on sim time (``mission_faults``); stops every process when
all targets are locked or time runs out (or on Ctrl-C); and writes ``report.json``,
``trace.json`` and the plots. What it sees on the mesh is kept by ``mission_watch``; the
report is built by ``mission_report``.
"""

from __future__ import annotations

import gzip
import json
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import msgspec
import zenoh

from protocol import messages as m
from protocol import topics as T
from protocol.mission_key import load_key, write_passphrase_key
from protocol.scenario import LAUNCHER_FAULTS, Scenario
from protocol.transport.mesh_auth import MeshAuth
from protocol.transport.zenoh_config import make_config, open_session
from sim_bridge.mission.faults import Action, Injector, schedule
from sim_bridge.mission.procs import free_port, stop_processes
from sim_bridge.mission.report import RobotFacts, RunFacts, report, trace
from sim_bridge.mission.watch import Watch

PROCESS_START_S = 60.0  # wall seconds for the sim's clock, or the emulator, to be heard
# the ground station draws its plots as it stops: on a loaded machine that took over 10 s
GCS_STOP_GRACE_S = 60.0
RETRY_SOON = "#retry_period_init_ms=50;retry_period_max_ms=200"  # Zenoh endpoint options
POLL_S = 0.1  # wall seconds between looks at the mission (and launcher faults)


class MissionError(RuntimeError):
    """The mission could not run (a process did not start); the message says which."""


def _subscribe(session: Any, watch: Watch) -> list[Any]:
    # a bad message is not ours to count (no ``rejected``): the processes count their own
    return [
        T.CLOCK.subscribe(session, watch.on_clock),
        T.TRUTH.subscribe(session, watch.on_truth),
        T.AGENT_STATUS.subscribe(session, watch.on_status),
        T.ACOUSTIC_TX.subscribe(session, watch.on_tx),
        T.ACOUSTIC_STATS.subscribe(session, watch.on_acoustic),
        T.SIM_STATS.subscribe(session, watch.on_sim),
    ]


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
        method: str = "iabc",
    ) -> None:
        self.path, self.sc, self.out = scenario_path, sc, out
        self.method = method
        self.lockstep, self.speedup = lockstep, speedup
        for sub in ("logs", "can", "params"):
            (out / sub).mkdir(parents=True, exist_ok=True)
        if key_path is None:
            key_path = out / "mission.key"
            # a fresh secret per mission, made from a passphrase a MAVProxy user can type
            write_passphrase_key(key_path)
        self.key_path = key_path
        self.watch = Watch(sc, load_key(key_path))
        self.procs: dict[str, subprocess.Popen] = {}
        self.robots = {r.id: RobotFacts() for r in sc.robots}
        self.endpoint = f"tls/127.0.0.1:{free_port()}"
        self.mav_port = free_port(socket.SOCK_DGRAM)
        self.actions = schedule(sc.faults)
        self.faults: list[dict[str, Any]] = []  # what was done, for the report
        self.injected: list[tuple[dict[str, Any], Injector]] = []  # mesh faults, their records
        self.stop_reason = ""  # set when the run ends: "all locked", "time limit", ...

    # ------------------------------------------------------------------ processes
    def _start(self, name: str, *args: str) -> None:
        log = open(self.out / "logs" / f"{name}.log", "a")  # noqa: SIM115 (lives with the process)
        self.procs[name] = subprocess.Popen(
            [sys.executable, "-m", "asr_swarm", *args],
            stdin=subprocess.DEVNULL,
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,  # Ctrl-C reaches the launcher, which stops them in order
        )

    def _start_agent(self, rid: int) -> None:
        starts = len(self.robots[rid].exit_codes)
        suffix = "" if starts == 0 else f"-{starts + 1}"
        self._start(f"agent{rid}", "agent", "--scenario", str(self.path), "--id", str(rid),
                    "--connect", self.endpoint, "--key", str(self.key_path), "--autostart",
                    "--method", self.method,
                    "--gcs", f"udpout:127.0.0.1:{self.mav_port}",
                    # what the ground station sets lives on through a restart, as on a robot
                    "--params", str(self.out / "params" / f"robot{rid}.parm"),
                    "--can-log", str(self.out / "can" / f"robot{rid}{suffix}.log"))  # fmt: skip
        self.robots[rid].exit_codes.append(None)

    def start(self, stop: threading.Event) -> None:
        """The sim; once its clock reaches the launcher (so that the launcher sees the
        mission from its first tick and times its faults right), the ground station and
        the acoustic emulator; once the emulator is up (so that it hears the agents' first
        frames: the lockstep sim waits for the agents, not for it), the agents."""
        sc, ep, key = str(self.path), self.endpoint, str(self.key_path)
        sim = ["sim", "--scenario", sc, "--listen", ep, "--speedup", self.speedup, "--key", key]
        self._start("sim", *sim, *(["--lockstep"] if self.lockstep else []))
        self._wait_until(lambda: self.watch.clock_heard, "sim", "sim", stop)
        self._start("gcs", "gcs", "--listen", f"udpin:127.0.0.1:{self.mav_port}", "--key", key,
                    "--headless", "--tlog", str(self.out / "mission.tlog"),
                    "--report", str(self.out / "gcs"))  # fmt: skip
        self._start("acoustic", "acoustic", "--scenario", sc, "--connect", ep, "--key", key)
        self._wait_until(
            lambda: self.watch.acoustic is not None, "acoustic", "acoustic emulator", stop
        )
        for r in self.sc.robots:
            self._start_agent(r.id)

    def _wait_until(
        self, up: Callable[[], bool], name: str, what: str, stop: threading.Event
    ) -> None:
        deadline = time.monotonic() + PROCESS_START_S
        while not up() and not stop.is_set():
            if self.procs[name].poll() is not None or time.monotonic() > deadline:
                log = self.out / "logs" / f"{name}.log"
                raise MissionError(f"the {what} did not start; see {log}")
            stop.wait(POLL_S)

    def _reap(self, rid: int) -> None:
        p = self.procs[f"agent{rid}"]
        p.wait()
        self.robots[rid].exit_codes[-1] = p.returncode

    # ------------------------------------------------------------------ faults
    def _act(self, a: Action) -> None:
        f, t = a.fault, self.watch.t
        robot = getattr(f, "robot", None)
        done: dict[str, Any] = {"at_s": round(t, 3), "kind": f.__struct_config__.tag}
        if robot is not None:
            done["robot"] = robot
        name = f"agent{robot}"
        if a.kind == "kill":
            p = self.procs[name]
            done["result"] = "was not running"
            if p.poll() is None:
                p.kill()  # SIGKILL: no goodbye on the bus, the ESC has to time out
                self._reap(robot)
                self.robots[robot].down.append([round(t, 3), None])
                done["result"] = "killed"
        elif a.kind == "restart":
            if self.procs[name].poll() is not None:
                self._reap(robot)
                last = self.watch.status.pop(robot, None)  # the new process reports anew
                if last is not None:
                    facts = self.robots[robot]
                    facts.earlier = m.summed(facts.earlier, last.counters)
                self._start_agent(robot)
                down = self.robots[robot].down
                if down and down[-1][1] is None:
                    down[-1][1] = round(t, 3)
                done["result"] = "restarted"
            else:
                done["result"] = "was running"
        elif a.kind == "gcs_stop":
            self.procs["gcs"].send_signal(signal.SIGSTOP)
            done["until_s"] = round(a.at_s + f.duration_s, 3)
        elif a.kind == "gcs_resume":
            self.procs["gcs"].send_signal(signal.SIGCONT)
            return  # reported with its stop
        else:
            inj = Injector(f, self.sc.seed)
            self.injected.append((done, inj))
            done["until_s"] = round(inj.until_s, 3)
        self.faults.append(done)

    def _faults_due(self, session: Any) -> None:
        t = self.watch.t
        while self.actions and self.actions[0].at_s <= t:
            self._act(self.actions.pop(0))
        for _, inj in self.injected:
            if inj.done:
                continue
            for key, payload in inj.due(t):
                # block rather than drop under load: each one injected must be one received
                session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)

    def _scenario_faults(self) -> list[dict[str, Any]]:
        """The faults the sim and the emulator carry out, as the scenario times them."""
        out = []
        for f in self.sc.faults:
            if isinstance(f, LAUNCHER_FAULTS) or f.at_s > self.watch.t:
                continue
            d = msgspec.to_builtins(f)
            if "duration_s" in d:
                d["until_s"] = f.at_s + f.duration_s
            out.append(d)
        return out

    # ------------------------------------------------------------------ the run
    def run(self, stop: threading.Event, progress: Callable[[Watch], None] | None = None) -> dict:
        wall0 = time.monotonic()
        # the sim is not listening yet: try again every 50 ms, not at Zenoh's 1, 2, 4 s
        auth = MeshAuth(self.watch.key, "launcher", tuple(self.robots))
        session = open_session(make_config(connect=[self.endpoint + RETRY_SOON], auth=auth))
        subs = _subscribe(session, self.watch)
        w = self.watch
        try:
            self.start(stop)
            while not (reason := self._stop_reason(stop)):
                self._faults_due(session)
                if progress:
                    progress(w)
                stop.wait(POLL_S)
            self.stop_reason = reason
        finally:
            w.end()
            self.stop()
            for s in subs:
                s.undeclare()
            session.close()
        return self.finish(time.monotonic() - wall0)

    def _stop_reason(self, stop: threading.Event) -> str:
        """Why the mission is over (the report's ``stop_reason``), or "" while it goes on."""
        if stop.is_set():
            return "interrupted"
        if self.watch.all_locked:
            return "all locked"
        if self.watch.t >= self.sc.limits.max_time_s - 1e-6:
            return "time limit"
        if (code := self.procs["sim"].poll()) is not None:
            return f"sim exited ({code})"
        return ""

    def stop(self) -> None:
        """The agents first, and gone before the rest are told: the sim is still there for
        their goodbye (thrusters off) and the launcher for their final status. Then the
        emulator and the sim, then the ground station, which writes its report and plots
        as it goes. None is left behind."""
        gcs = self.procs.get("gcs")
        if gcs is not None and gcs.poll() is None:
            gcs.send_signal(signal.SIGCONT)  # a stopped process cannot take SIGTERM
        agents = [p for n, p in self.procs.items() if n.startswith("agent")]
        stop_processes(agents)
        stop_processes([self.procs[n] for n in ("acoustic", "sim") if n in self.procs])
        if gcs is not None:  # its last work is the report and the plots: more grace for it
            stop_processes([gcs], GCS_STOP_GRACE_S)
        for rid in self.robots:
            if f"agent{rid}" in self.procs:  # none were started if the sim was not
                self._reap(rid)

    def finish(self, wall_s: float) -> dict[str, Any]:
        """Write report.json, trace.json and the plots; return the report."""
        from sim_bridge.mission.plots import plot_mission

        for record, inj in self.injected:
            record["injected"] = inj.sent
        gcs_path = self.out / "gcs" / "report.json"
        facts = RunFacts(
            wall_s=wall_s,
            mode="lockstep" if self.lockstep else f"speedup {self.speedup}",
            method=self.method,
            processes={n: p.returncode for n, p in self.procs.items()},
            robots=self.robots,
            faults=sorted(self.faults + self._scenario_faults(), key=lambda f: f["at_s"]),
            gcs=json.loads(gcs_path.read_text()) if gcs_path.exists() else None,
            stop_reason=self.stop_reason,
        )
        rep = report(self.watch, facts)
        (self.out / "report.json").write_text(json.dumps(rep, indent=2) + "\n")
        tr = trace(self.watch, facts, rep)
        (self.out / "trace.json").write_text(json.dumps(tr) + "\n")
        plot_mission(tr, self.out / "plots")
        self._compress_can_logs()
        return rep

    def _compress_can_logs(self) -> None:
        """Each CAN log gzipped once its agent is gone (``robotN.log`` -> ``.log.gz``): an
        hour of candump text is 50 MB a robot, about 10 MB compressed. Plain while the
        mission runs, so an agent that is killed loses only its buffer, not the file."""
        for log in sorted((self.out / "can").glob("*.log")):
            with log.open("rb") as src, gzip.open(log.with_name(log.name + ".gz"), "wb") as dst:
                shutil.copyfileobj(src, dst)
            log.unlink()
