"""``asr-swarm gcs`` against the real sim bridge and two agents: robots appear, get lost
and come back, commands are acknowledged, the tlog reads back, and MAVProxy on the
forwarded port sees every robot.

The processes are shared by the module (starting them is most of the time), so no test
relies on another having run before it: each waits for what it needs, puts back what it
changes (the robots disarmed, the agent resumed, a ground station running), and windows
are judged on the ground station's own timestamps, not on when this test read a line."""

from __future__ import annotations

import itertools
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from helpers import free_port, mesh_endpoint, small_scenario

from protocol.mission_key import write_key

TWO_ROBOTS = small_scenario(
    "[[robots]]\nid = 1\nposition_m = [50.0, 50.0, 20.0]\n"
    "[[robots]]\nid = 2\nposition_m = [40.0, 60.0, 20.0]\n"
)
MAVPROXY = shutil.which("mavproxy.py", path=str(Path(sys.executable).parent))


def asr(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "asr_swarm", *args], text=True, **kw)


class Gcs:
    """The gcs process, its JSON lines collected (with the wall time each was read)."""

    def __init__(self, proc: subprocess.Popen):
        self.proc = proc
        self.lines: list[tuple[float, dict]] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.append((time.time(), json.loads(line)))

    def send(self, line: str):
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def wait_event(self, timeout: float, start: int = 0, **match) -> tuple[float, dict] | None:
        return self.wait(timeout, start, type="event", **match)

    def wait(self, timeout: float, start: int = 0, **match) -> tuple[float, dict] | None:
        deadline = time.monotonic() + timeout
        while True:
            for t, obj in self.lines[start:]:
                if all(obj.get(k) == v for k, v in match.items()):
                    return t, obj
            if time.monotonic() >= deadline:
                return None
            time.sleep(0.05)


@pytest.fixture(scope="module")
def swarm(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("gcs")
    sc = tmp / "two.toml"
    sc.write_text(TWO_ROBOTS)
    keyfile = tmp / "mission.key"
    write_key(keyfile)
    ep = mesh_endpoint()
    port, fwd = free_port(socket.SOCK_DGRAM), free_port(socket.SOCK_DGRAM)
    procs: list[subprocess.Popen] = []
    mp_out = (tmp / "mavproxy.out").open("w")
    out: dict = {"tmp": tmp}
    runs = itertools.count()

    def start_gcs() -> None:
        """A ground station on the agents' port, with a tlog and report of its own."""
        run = tmp / f"run{next(runs)}"
        run.mkdir()
        proc = asr("gcs", "--listen", f"udpin:127.0.0.1:{port}", "--key", str(keyfile),
                   "--headless", "--tlog", str(run / "run.tlog"), "--report",
                   str(run / "report"), "--out", f"udpout:127.0.0.1:{fwd}",
                   stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                   stderr=subprocess.PIPE)  # fmt: skip
        procs.append(proc)
        out.update(gcs=Gcs(proc), run=run)

    try:
        procs.append(asr("sim", "--scenario", str(sc), "--listen", ep, "--duration", "120",
                         "--key", str(keyfile), stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL))  # fmt: skip
        if MAVPROXY:
            procs.append(subprocess.Popen(
                [MAVPROXY, f"--master=udpin:127.0.0.1:{fwd}", "--daemon", "--non-interactive"],
                cwd=tmp, stdin=subprocess.DEVNULL, stdout=mp_out, stderr=subprocess.STDOUT,
            ))  # fmt: skip
        start_gcs()
        agents = {}
        for i in (1, 2):
            agents[i] = asr("agent", "--scenario", str(sc), "--id", str(i), "--connect", ep,
                            "--gcs", f"udpout:127.0.0.1:{port}", "--key", str(keyfile),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
        procs += agents.values()
        out.update(agents=agents, start_gcs=start_gcs)
        yield out
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.send_signal(signal.SIGCONT)  # a stopped agent must run to hear SIGTERM
                p.terminate()
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        mp_out.close()


def first_heartbeats(tlog: Path) -> dict[int, float]:
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(tlog))
    first: dict[int, float] = {}
    while (msg := log.recv_match(type="HEARTBEAT")) is not None:
        first.setdefault(msg.get_srcSystem(), msg._timestamp)
    return first


def robots_up(gcs: Gcs) -> dict[int, dict]:
    """Each robot's ``appeared`` event, once the station has seen it."""
    seen = {i: gcs.wait_event(30, id=i, event="appeared") for i in (1, 2)}
    assert all(seen.values()), gcs.lines[-5:]
    return {i: hit[1] for i, hit in seen.items() if hit}


def test_robots_appear_within_two_seconds_of_their_first_heartbeat(swarm):
    gcs = swarm["gcs"]
    seen = robots_up(gcs)
    assert gcs.wait_event(10, id=2, event="stage") and gcs.wait_event(10, id=1, event="stage")
    time.sleep(1.5)  # the tlog is flushed once a second
    first = first_heartbeats(swarm["run"] / "run.tlog")
    for i, event in seen.items():
        assert event["t"] - first[i] < 2.0  # both stamped by the station
    robot_lines = [o for _, o in gcs.lines if o["type"] == "robot"]
    assert {o["id"] for o in robot_lines} == {1, 2}
    last = robot_lines[-1]
    assert last["link"] == "up" and last["signature"] == "signed" and last["stage"] == "IDLE"


def test_commands_are_acknowledged(swarm):
    gcs = swarm["gcs"]
    robots_up(gcs)
    start = len(gcs.lines)
    try:
        gcs.send("arm all")
        for i in (1, 2):
            hit = gcs.wait_event(10, start, id=i, event="ack", command=400)
            assert hit and hit[1]["result"] == "ACCEPTED", gcs.lines[start:]
        start = len(gcs.lines)
        gcs.send("start 1")
        hit = gcs.wait_event(10, start, id=1, event="ack", command=300)
        assert hit and hit[1]["result"] == "ACCEPTED"
        assert gcs.wait_event(5, start, id=1, event="stage", stage="CRUISE")
        gcs.send("bogus 1")
        assert gcs.wait_event(5, start, event="error")
    finally:  # as they were: disarmed, idle
        start = len(gcs.lines)
        gcs.send("disarm all")
        for i in (1, 2):
            assert gcs.wait_event(10, start, id=i, event="ack", command=400)
            assert gcs.wait(5, start, type="robot", id=i, stage="IDLE", armed=False)


@pytest.fixture(scope="module")
def robot2_lost(swarm):
    """Robot 2's agent stopped for 7 s and resumed, once for the module: what the station
    said meanwhile (its lines from ``start``) and when the agent was resumed."""
    gcs, agent = swarm["gcs"], swarm["agents"][2]
    robots_up(gcs)
    start = len(gcs.lines)
    agent.send_signal(signal.SIGSTOP)
    stopped = time.time()
    try:
        lost = gcs.wait_event(9, start, id=2, event="lost")
        time.sleep(max(0.0, stopped + 7.0 - time.time()))
    finally:
        agent.send_signal(signal.SIGCONT)
    resumed = time.time()
    back = gcs.wait_event(5, start, id=2, event="back")
    up = back and gcs.wait(3, gcs.lines.index(back), type="robot", id=2, link="up")
    return {"gcs": gcs, "start": start, "lost": lost, "back": back, "up": up, "resumed": resumed}


def test_robot_lost_after_five_seconds_of_silence_and_back(robot2_lost):
    r = robot2_lost
    gcs, start, lost, back = r["gcs"], r["start"], r["lost"], r["back"]
    assert lost, gcs.lines[start:]
    # declared at the first once-a-second check past 5 s: the check before still had it
    # up (judged by the station's own clock, not by how soon this test got the line)
    assert lost[1]["heartbeat_age_s"] > 5.0
    before = [o for _, o in gcs.lines[start : gcs.lines.index(lost)]
              if o["type"] == "robot" and o["id"] == 2]  # fmt: skip
    assert before and before[-1]["link"] == "up", before[-1:]
    assert before[-1]["heartbeat_age_s"] <= 5.0
    assert back and back[1]["t"] - r["resumed"] < 2.5  # stamped by the station
    assert not gcs.wait_event(0, start, id=1, event="lost")
    assert gcs.wait(0, start, type="robot", id=2, link="lost")
    assert r["up"]


@pytest.mark.skipif(MAVPROXY is None, reason="MAVProxy (pip install MAVProxy) not installed")
def test_mavproxy_on_the_forwarded_port_sees_every_robot(swarm):
    out = swarm["tmp"] / "mavproxy.out"
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        text = out.read_text()
        if all(f"Detected vehicle {i}:1" in text for i in (1, 2)):
            break
        time.sleep(0.2)
    assert "Detected vehicle 1:1" in text and "Detected vehicle 2:1" in text, text


def test_clean_exit_tlog_reads_back_and_report(swarm, robot2_lost):
    gcs, run = swarm["gcs"], swarm["run"]
    robots_up(gcs)
    gcs.proc.send_signal(signal.SIGINT)
    try:
        assert gcs.proc.wait(timeout=20) == 0
    finally:
        swarm["start_gcs"]()  # a station for the tests that come after
    assert "Traceback" not in gcs.proc.stderr.read()
    dump = subprocess.run(
        [sys.executable, "-m", "pymavlink.tools.mavlogdump", "--show-source", "--types",
         "HEARTBEAT", str(run / "run.tlog")],
        capture_output=True, text=True, timeout=30, env={**os.environ, "MAVLINK20": "1"},
    )  # fmt: skip
    assert dump.returncode == 0, dump.stderr
    lines = dump.stdout.splitlines()
    for i in (1, 2):
        assert any(f"srcSystem={i} " in line for line in lines), lines[:3]
    report = json.loads((run / "report" / "report.json").read_text())
    assert set(report["robots"]) == {"1", "2"}
    assert robot2_lost["gcs"] is gcs  # the stop was seen by this station
    assert report["robots"]["2"]["max_heartbeat_gap_s"] > 5.0
    for png in ("tracks.png", "stages.png", "link.png"):
        assert (run / "report" / png).stat().st_size > 1000


@pytest.mark.parametrize(
    "args", [["--bogus"], ["--key", "{missing}"], ["--key", "{short}"], ["--duration", "-1"]]
)
def test_bad_input_is_one_line_and_status_two(tmp_path, args):
    short = tmp_path / "short.key"
    short.write_text("abcd\n")
    args = [a.format(missing=tmp_path / "nope.key", short=short) for a in args]
    r = subprocess.run([sys.executable, "-m", "asr_swarm", "gcs", "--headless", *args],
                       capture_output=True, text=True, timeout=30)  # fmt: skip
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr


@pytest.mark.security
def test_a_second_station_on_the_port_is_refused_and_a_phantom_stays_out(swarm):
    """Issue 16: a second ``gcs`` on the port took every datagram; an unsigned HEARTBEAT
    from system 99 put a phantom robot in the picture."""
    gcs = swarm["gcs"]
    robots_up(gcs)
    listen = next(a for a in gcs.proc.args if a.startswith("udpin:"))
    r = subprocess.run([sys.executable, "-m", "asr_swarm", "gcs", "--headless", "--listen", listen,
                        "--duration", "2"], capture_output=True, text=True, timeout=30)  # fmt: skip
    assert r.returncode == 2 and "is taken" in r.stderr and len(r.stderr.splitlines()) == 1

    from pymavlink import mavutil

    os.environ["MAVLINK20"] = "1"
    phantom = mavutil.mavlink_connection("udpout:" + listen.removeprefix("udpin:"),
                                         source_system=99)  # fmt: skip
    start = len(gcs.lines)
    for _ in range(3):
        phantom.mav.heartbeat_send(12, 12, 0, 0, 4)  # a submarine, active: unsigned
        time.sleep(0.1)
    phantom.close()
    left_out = gcs.wait_event(10, start, id=99, event="untrusted")
    assert left_out is not None, gcs.lines[-5:]
    assert gcs.wait_event(2, start, id=99, event="appeared") is None
