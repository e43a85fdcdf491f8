"""What the whole-mission benchmarks share: scenario text, processes, mesh figures, CPU.

- ``scenario_text``: the paper's world and signal with other robots, targets and modem;
- ``Procs``: processes started by a benchmark, every one stopped on the way out (also on
  Ctrl-C or an exception); ``start_swarm`` starts the sim, the emulator and the agents;
- ``Mesh``: a session on the mission's mesh keeping what arrives on some topics;
- ``run_mission``: ``asr-swarm mission`` as a subprocess, with the CPU time of each of
  its processes sampled from /proc while it runs.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import resource
import signal
import subprocess
import sys
import threading
import time
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Self

from bench.baseline import HERE, ROOT, Tree
from protocol import topics as T
from protocol.mission_key import default_key
from protocol.scenario import parse_scenario
from protocol.transport.mesh_auth import MeshAuth
from protocol.transport.zenoh_config import make_config
from sim_bridge.mission.procs import stop_processes

PAPER = ROOT / "scenarios" / "paper.toml"
QUIET = ("--log-level", "WARNING")
STOP_WAIT_S = 20.0  # a process told to stop gets this long before SIGKILL
LAUNCHER_STOP_WAIT_S = 60.0  # the launcher stops its own processes, then writes its plots
SAMPLE_S = 0.2  # wall seconds between looks at /proc
CLK_TCK = float(os.sysconf("SC_CLK_TCK"))  # /proc/<pid>/stat counts CPU time in these

Vec3 = Sequence[float]


def exit_on_sigterm() -> None:
    """Let SIGTERM unwind the benchmark like Ctrl-C does, so its children are stopped."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, lambda *_: sys.exit(128 + signal.SIGTERM))


# ---------------------------------------------------------------------------- scenarios
def _toml_vec(v: Vec3) -> str:
    return "[" + ", ".join(f"{float(x):.1f}" for x in v) + "]"


def _toml_value(v: object) -> str:
    return json.dumps(v) if isinstance(v, str) else repr(v)


def scenario_text(
    name: str,
    robots: Sequence[Vec3],
    targets: Sequence[Vec3] | None = None,
    *,
    seed: int | None = None,
    max_time_s: float | None = None,
    acoustic: Mapping[str, object] | None = None,
    search: Mapping[str, object] | None = None,
    world_size_m: Vec3 | None = None,
) -> str:
    """The paper's world (or one of ``world_size_m``), signal and limits
    (``scenarios/paper.toml``) with these robots (ids 1..n), targets (default: the
    paper's), ``[acoustic]`` and ``[search]`` keys; checked."""
    paper = PAPER.read_text()
    head = "".join(ln for ln in paper.split("[[robots]]")[0].splitlines(True) if ln[:1] != "#")
    head = f"# {name}: written by a benchmark from scenarios/paper.toml\n{head}"
    head = re.sub(r'(?m)^name = ".*"$', f"name = {json.dumps(name)}", head)
    if seed is not None:
        head = re.sub(r"(?m)^seed = .*$", f"seed = {seed}", head)
    if max_time_s is not None:
        head = re.sub(r"(?m)^max_time_s = .*$", f"max_time_s = {float(max_time_s)}", head)
    if world_size_m is not None:
        head = re.sub(r"(?m)^size_m = .*$", f"size_m = {_toml_vec(world_size_m)}", head)
    parts = [head.rstrip() + "\n"]
    for table, keys in (("acoustic", acoustic), ("search", search)):
        if keys:
            lines = "".join(f"{k} = {_toml_value(v)}\n" for k, v in keys.items())
            parts.append(f"[{table}]\n{lines}")
    for i, p in enumerate(robots, 1):
        parts.append(f"[[robots]]\nid = {i}\nposition_m = {_toml_vec(p)}\n")
    if targets is None:
        targets = [t.position_m for t in parse_scenario(paper).targets]
    parts += [f"[[targets]]\nposition_m = {_toml_vec(t)}\n" for t in targets]
    text = "\n".join(parts)
    parse_scenario(text, name)  # a ScenarioError here is the benchmark's bug
    return text


# ---------------------------------------------------------------------------- processes
class _Closing:
    """``with`` support for a class with ``close()``: closed on the way out, however left."""

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        raise NotImplementedError


class Procs(_Closing):
    """Processes a benchmark starts; on leaving the ``with`` block every one is stopped,
    the last started first (agents before the emulator before the sim)."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen] = []

    def start(self, *args: str, stdout: int | IO[Any] | None = None) -> subprocess.Popen:
        p = subprocess.Popen(HERE.command(*args), cwd=HERE.root, stdin=subprocess.DEVNULL,
                             stdout=stdout)  # fmt: skip
        self.procs.append(p)
        return p

    def close(self) -> None:
        stop_processes(self.procs[::-1], STOP_WAIT_S)


def start_swarm(
    procs: Procs, scenario: Path | str, ids: Iterable[int], endpoint: str, key: Path | None = None
) -> None:
    """The sim bridge in real time, the acoustic emulator and one agent per id (armed and
    searching at once, no ground station, the mission ``key`` file if given, else the
    development key), all quiet but for warnings."""
    sc = str(scenario)
    keys = ("--key", str(key)) if key else ()
    procs.start("sim", "--scenario", sc, "--listen", endpoint, "--speedup", "1", *keys, *QUIET)
    emu = ("acoustic", "--scenario", sc, "--connect", endpoint, *keys, *QUIET)
    procs.start(*emu, stdout=subprocess.DEVNULL)  # it prints its outcome counts on exit
    for rid in ids:
        procs.start("agent", "--scenario", sc, "--id", str(rid), "--connect", endpoint,
                    "--gcs", "none", "--autostart", *keys, *QUIET)  # fmt: skip


# ---------------------------------------------------------------------------- the mesh
class Mesh(_Closing):
    """A session on the mesh keeping every message of these topics with the wall time
    (``time.monotonic``) it arrived."""

    def __init__(self, endpoint: str, topics: Iterable[T.Topic], key: bytes | None = None) -> None:
        import zenoh

        # an observer: it hears every robot's topics (the development key unless given)
        auth = MeshAuth(key or default_key(), "observer", tuple(range(1, 255)))
        self.session = zenoh.open(make_config(connect=[endpoint], listen=[], auth=auth))
        self.got: dict[str, list[tuple[float, Any]]] = {}
        self.subs = []
        for topic in topics:
            self.got[topic.name] = []
            key = topic.wildcard() if topic.per_robot else topic.key()
            self.subs.append(self.session.declare_subscriber(key, self._sink(topic)))

    def _sink(self, topic: T.Topic) -> Any:
        kept = self.got[topic.name]

        def take(sample: Any) -> None:
            with contextlib.suppress(T.MessageError):
                kept.append((time.monotonic(), topic.decode(sample.payload.to_bytes())))

        return take

    def arrivals(self, topic: T.Topic) -> list[tuple[float, Any]]:
        return list(self.got[topic.name])

    def by_robot(self, topic: T.Topic) -> dict[int, list[Any]]:
        """A per-robot topic's messages, by robot id, in arrival order."""
        out: dict[int, list[Any]] = defaultdict(list)
        for _, msg in self.arrivals(topic):
            out[msg.id].append(msg)
        return dict(out)

    def latest(self, topic: T.Topic) -> dict[int, Any]:
        """The last message from each robot on a per-robot topic."""
        return {rid: msgs[-1] for rid, msgs in self.by_robot(topic).items()}

    def close(self) -> None:
        self.session.close()


# ---------------------------------------------------------------------------- CPU time
def _read(path: str) -> str | None:
    try:
        with open(path, "rb") as f:
            return f.read().decode(errors="replace")
    except OSError:
        return None


def process_cpu_s(pid: int) -> float | None:
    """User + system CPU seconds of a live process (all its threads), from /proc."""
    stat = _read(f"/proc/{pid}/stat")
    if stat is None:
        return None
    fields = stat.rsplit(")", 1)[1].split()  # after "pid (comm)": state is field 3
    return (int(fields[11]) + int(fields[12])) / CLK_TCK  # fields 14 and 15: utime, stime


def process_memory_mb(pid: int) -> tuple[float, float] | None:
    """Resident memory of a live process, MB, from /proc: (all of it, the anonymous part).

    The rest is pages of mapped files, the libraries' code and data read in as they are
    first used, which the kernel may drop again: bounded by the files' size. The
    anonymous part (heaps, stacks, buffers) is what a leak grows."""
    fields = {}
    for line in (_read(f"/proc/{pid}/status") or "").splitlines():
        name, _, value = line.partition(":")
        if name in ("VmRSS", "RssAnon"):
            fields[name] = int(value.split()[0]) / 1024
    if len(fields) < 2:
        return None
    return fields["VmRSS"], fields["RssAnon"]


def children(pid: int) -> set[int]:
    """The live children of a process, whichever of its threads started them."""
    found: set[int] = set()
    try:
        tasks = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return found
    for tid in tasks:
        text = _read(f"/proc/{pid}/task/{tid}/children")
        found.update(int(c) for c in (text or "").split())
    return found


def process_name(pid: int) -> str | None:
    """``sim``, ``acoustic``, ``gcs`` or ``agent<id>`` for an ``asr_swarm`` process."""
    argv = (_read(f"/proc/{pid}/cmdline") or "").split("\0")
    if "asr_swarm" not in argv:
        return None
    rest = argv[argv.index("asr_swarm") + 1 :]
    if rest[:1] == ["agent"] and "--id" in rest:
        return f"agent{rest[rest.index('--id') + 1]}"
    return rest[0] if rest else None


@dataclass
class CpuSamples:
    """CPU seconds and resident memory (MB: all of it, and its anonymous part) of each
    process over the wall clock (``time.time``), by pid."""

    names: dict[int, str] = field(default_factory=dict)
    series: dict[int, list[tuple[float, float]]] = field(default_factory=dict)
    rss: dict[int, list[tuple[float, float, float]]] = field(default_factory=dict)

    def take(self, pid: int, name: str, now: float) -> None:
        cpu, mem = process_cpu_s(pid), process_memory_mb(pid)
        if cpu is not None:
            self.names.setdefault(pid, name)
            self.series.setdefault(pid, []).append((now, cpu))
        if mem is not None:
            self.rss.setdefault(pid, []).append((now, *mem))

    def sample(self, root: int) -> None:
        now = time.time()
        self.take(root, "launcher", now)
        for pid in children(root):
            name = self.names.get(pid) or process_name(pid)
            # "mission": a child forked but not yet exec'd still has the launcher's command
            # line; named then, an agent's CPU went under "mission" for the whole run
            if name is not None and name != "mission":
                self.take(pid, name, now)

    def last(self) -> dict[str, float]:
        """Each process name's CPU seconds at its last sample (restarts summed)."""
        out: dict[str, float] = defaultdict(float)
        for pid, s in self.series.items():
            out[self.names[pid]] += s[-1][1]
        return dict(out)


@dataclass
class MissionRun:
    report: dict[str, Any]
    returncode: int
    wall_s: float  # the launcher process, start to exit
    cpu: CpuSamples
    cpu_total_s: float  # the launcher and every process it waited for (getrusage)
    out: Path


def _children_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _stop_launcher(p: subprocess.Popen, cpu: CpuSamples) -> None:
    """SIGTERM (the launcher then stops its own processes); SIGKILL after a minute, and
    then every process of its that is still there."""
    if p.poll() is not None:
        return
    p.send_signal(signal.SIGTERM)
    try:
        p.wait(timeout=LAUNCHER_STOP_WAIT_S)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait()
        for pid, name in cpu.names.items():
            if pid != p.pid and process_name(pid) == name:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)


def run_mission(scenario: Path, out: Path, *args: str, tree: Tree = HERE) -> MissionRun:
    """``asr-swarm mission --scenario FILE --out DIR [args]``, as ``tree`` runs it (this
    one unless told); its output goes to DIR/launcher.log. Raises RuntimeError if it wrote
    no report."""
    out.mkdir(parents=True, exist_ok=True)
    cpu = CpuSamples()
    before = _children_cpu_s()
    t0 = time.monotonic()
    with open(out / "launcher.log", "w") as log:
        cmd = tree.command("mission", "--scenario", str(scenario), "--out", str(out), *args)
        p = subprocess.Popen(cmd, cwd=tree.root, stdin=subprocess.DEVNULL, stdout=log,
                             stderr=subprocess.STDOUT)  # fmt: skip
        try:
            while p.poll() is None:
                cpu.sample(p.pid)
                time.sleep(SAMPLE_S)
        finally:
            _stop_launcher(p, cpu)
    wall = time.monotonic() - t0
    path = out / "report.json"
    if not path.exists():
        raise RuntimeError(f"mission exited {p.returncode} without a report; see {out}/logs")
    report = json.loads(path.read_text())
    return MissionRun(report, p.returncode, wall, cpu, _children_cpu_s() - before, out)
