"""``asr-swarm mission`` end to end: every process started, the lock seen, all stopped."""

from __future__ import annotations

import gzip
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import can
import numpy as np
import pytest
from helpers import (
    ROOT,
    SCENARIOS,
    assert_all_exited_cleanly,
    robots_toml,
    run_mission,
    small_scenario,
)

from protocol.mission_key import write_key
from protocol.scenario import parse_scenario
from protocol.thrusters import FC_HEARTBEAT_ID
from sim_bridge.mission.launcher import Mission, MissionError

DBC = ROOT / "protocol" / "thrusters.dbc"
# one robot 4 m from the target: it notices at once and locks alone
NEAR = small_scenario(robots_toml((42.0, 53.0, 14.0)))
# robot 1 notices at once, and 2 and 3 join its alliance over the modem
THREE = small_scenario(robots_toml((42.0, 53.0, 14.0), (55.0, 60.0, 18.0), (30.0, 45.0, 20.0)))


@pytest.fixture(scope="module")
def twice(tmp_path_factory):
    """THREE's mission run twice in lockstep with one mission key, both at once (in
    lockstep the load must not matter, and it halves the wait): each run's output
    directory and what it printed."""
    d = tmp_path_factory.mktemp("twice")
    (d / "three.toml").write_text(THREE)
    write_key(d / "mission.key")
    with ThreadPoolExecutor(2) as pool:
        runs = list(pool.map(lambda n: _three(d, d / f"run{n}"), (1, 2)))
    return runs


def _three(d, out):
    r = run_mission(d / "three.toml", out, timeout=300, key=d / "mission.key")
    assert r.returncode == 0, r.stdout + r.stderr
    return out, r.stdout


def test_mission_runs_every_process_and_reports_the_lock(twice):
    out, stdout = twice[0]
    assert "locked at" in stdout
    report = json.loads((out / "report.json").read_text())
    assert report["all_locked"] and report["mode"] == "lockstep"
    assert report["stop_reason"] == "all locked"
    (target,) = report["targets"]
    assert target["locked"] and target["locked_by"] == 1
    assert 0 < target["locked_at_s"] <= report["sim_time_s"]
    robot = report["robots"]["1"]
    tasks = ["fast", "modem_rx", "stage", "modem_tx", "heartbeat", "telemetry", "failsafe",
             "status"]  # fmt: skip
    assert list(robot["loops"]) == tasks  # the agent's table, in its order
    # the brain's frames left on the tick it made them: none were still waiting at the end
    c = robot["counters"]
    assert c["modem_frames_sent"] == c["modem_frames_out"] > 0, c
    assert robot["ekf_error_rms_m"] is not None and robot["ekf_error_rms_m"] < 2.0
    assert robot["path_length_m"] > 0
    assert_all_exited_cleanly(report, out)
    assert (out / "mission.tlog").stat().st_size > 0
    # pymavlink's flight tools see a track: the USBL fixes as GPS_RAW_INT, one robot's
    summary = subprocess.run(
        [sys.executable, str(Path(sys.executable).with_name("mavsummarize.py")), "--dialect",
         "common", "--condition", "GPS_RAW_INT.get_srcSystem()==1", str(out / "mission.tlog")],
        capture_output=True, text=True, timeout=120, check=True,
    ).stdout  # fmt: skip
    travelled = float(re.search(r"Total distance : ([\d.]+)m", summary).group(1))
    assert 0.5 * robot["path_length_m"] < travelled < 2.0 * robot["path_length_m"], summary
    # and mavgraph plots it (it broke on matplotlib 3.10: the pin keeps it working)
    graph = out / "depth.png"
    subprocess.run(
        [sys.executable, str(Path(sys.executable).with_name("mavgraph.py")), "--output",
         str(graph), str(out / "mission.tlog"), "LOCAL_POSITION_NED.z"],
        capture_output=True, timeout=120, check=True, env={**os.environ, "MPLBACKEND": "Agg"},
    )  # fmt: skip
    assert graph.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the robot's CAN log reads back with python-can: set-points out, ESC status in
    frames = list(can.LogReader(out / "can" / "robot1.log.gz"))  # gzipped at the end
    sent = [f for f in frames if not f.is_rx]
    # the report has the agent's final status: the log and it agree, the goodbye included
    assert len(sent) == robot["can"]["sent_by_agent"]
    assert any(f.is_rx for f in frames)
    # the DBC's FcHeartbeat, once a sim second, its counter counting
    beats = [f for f in sent if f.arbitration_id == FC_HEARTBEAT_ID]
    assert [f.data[0] for f in beats] == list(range(len(beats)))
    assert abs(len(beats) - report["sim_time_s"]) <= 2 and np.allclose(
        np.diff([f.timestamp for f in beats]), 1.0
    )
    # one bus: one channel both ways, stamped on the Unix clock from the sim's tick 0
    assert {f.channel for f in frames} == {"vcan1"}
    assert frames[0].timestamp - report["start_unix"] == pytest.approx(0.0, abs=0.03)
    _tools_read_the_log(out / "can" / "robot1.log.gz", len(frames))
    # none lost: the agents stop first, and the sim takes everything, their goodbye too
    assert robot["can"]["sent_by_agent"] == robot["can"]["taken_by_esc"], robot["can"]
    assert robot["mavlink"]["received_by_gcs"] > 0 and robot["mavlink"]["agent_received"]["signed"]
    for name in ("tracks_3d", "top_view", "stage_timeline", "link_stats"):
        assert (out / "plots" / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    trace = json.loads((out / "trace.json").read_text())
    assert len(trace["robots"]["1"]["truth"]["t"]) > 10


def _tools_read_the_log(log: Path, n: int) -> None:
    """python-can's logconvert makes one ASC channel of it, cantools decodes it with the
    DBC, and can-utils' log2asc (where installed) writes one header for it; the last two
    read the candump text through a pipe, as ``zcat robot1.log.gz | ...`` gives it."""
    asc = log.parent / "robot1.asc"
    subprocess.run([sys.executable, "-m", "can.logconvert", str(log), str(asc)], check=True,
                   capture_output=True, timeout=120)  # fmt: skip
    frames = list(can.LogReader(asc))
    assert len(frames) == n and len({f.channel for f in frames}) == 1
    text = gzip.decompress(log.read_bytes())
    decoded = subprocess.run(
        [sys.executable, "-m", "cantools", "decode", "--single-line", str(DBC)],
        input=text, capture_output=True, timeout=120, check=True,
    ).stdout.decode().splitlines()  # fmt: skip
    assert len(decoded) == n and sum("ThrusterSetpoint0(" in d for d in decoded) > 10
    if shutil.which("log2asc"):
        out = subprocess.run(["log2asc", "vcan1"], input=text, capture_output=True,
                             timeout=120, check=True).stdout.decode()  # fmt: skip
        assert out.count("base hex") == 1 and len(out.splitlines()) >= n


def _before(frames: list[can.Message], t: float, start: float) -> list[tuple]:
    # before the last lock's tick, not through it: the frames of that tick race the
    # launcher's stop (an agent may be stopped before its fast loop runs it; seen once
    # in CI, four frames of robot 3 at the lock's 36.2 s in one run and not the other).
    # In sim time: the log's Unix stamps less the run's start, to the log's microsecond
    rows = [(round(f.timestamp - start, 5), f.arbitration_id, f.is_rx, bytes(f.data))
            for f in frames]  # fmt: skip
    return [row for row in rows if row[0] < t - 1e-6]  # the tick's own, rounded, left out


def test_the_same_mission_twice_in_lockstep_is_the_same_bit_for_bit(twice):
    # Up to the last lock: after it the processes run on until the launcher, which polls
    # on the wall clock, stops them.
    outs = [out for out, _ in twice]
    reports = [json.loads((o / "report.json").read_text()) for o in outs]
    traces = [json.loads((o / "trace.json").read_text()) for o in outs]
    locks = [[(t["locked_at_s"], t["locked_by"]) for t in r["targets"]] for r in reports]
    assert locks[0] == locks[1]
    end = max(t for t, _ in locks[0])
    assert reports[0]["acoustic"]["outcomes"]["delivered"] > 10  # they did talk
    for rid in ("1", "2", "3"):
        a, b = (tr["robots"][rid] for tr in traces)
        for track in ("truth", "ekf"):
            # before the last lock's tick, as for the CAN frames: an agent's goodbye status
            # at its stop races the launcher (36.2 s in one run, 36.34 in the other). The
            # launcher may miss a run's first sample (it joins as the sim starts: 0.02 s
            # in one CI run), which changes only the first point its record keeps
            # (protocol.track); every point both records kept must be the same
            ta, tb = (dict(zip(tr[track]["t"], tr[track]["xyz"], strict=True)) for tr in (a, b))
            n = max(sum(1 for t in times if t < end) for times in (ta, tb))
            common = [t for t in ta if t < end and t in tb]
            assert n >= 10 and len(common) >= n - 1, (rid, track)
            assert [ta[t] for t in common] == [tb[t] for t in common], (rid, track)
        n = sum(1 for t in a["stage"]["t"] if t < end)
        assert n >= 1 and a["stage"]["t"][:n] == b["stage"]["t"][:n], rid
        assert a["stage"]["stage"][:n] == b["stage"]["stage"][:n], rid
        runs = sum(1 for t in a["stage"]["until"] if t < end)  # ended before the last lock
        assert a["stage"]["until"][:runs] == b["stage"]["until"][:runs], rid
        frames = [list(can.LogReader(o / "can" / f"robot{rid}.log.gz")) for o in outs]
        start = [r["start_unix"] for r in reports]
        assert _before(frames[0], end, start[0]) == _before(frames[1], end, start[1]), rid


@pytest.mark.parametrize(
    ("flags", "says"),
    [
        (["--scenario", "nope.toml", "--out", "{tmp}"], "nope.toml: cannot read scenario"),
        (["--speedup", "-2", "--out", "{tmp}"], "--speedup must be a positive number"),
        (["--speedup", "fast", "--out", "{tmp}"], "--speedup must be a positive number"),
        (["--key", "{tmp}/no.key", "--out", "{tmp}"], "cannot read key file"),
        (["--out", "/proc/no/such"], "--out /proc/no/such: cannot make the directory"),
        (["--lockstep", "--speedup", "2", "--out", "{tmp}"], "not allowed with argument"),
        (["--method", "nope", "--out", "{tmp}"], "--method: "),
    ],
)
def test_bad_input_is_one_line_and_status_2(tmp_path, flags, says):
    args = [a.replace("{tmp}", str(tmp_path)) for a in flags]
    if "--scenario" not in args:
        args += ["--scenario", str(SCENARIOS / "paper.toml")]
    r = subprocess.run(
        [sys.executable, "-m", "asr_swarm", "mission", *args], capture_output=True, text=True
    )
    assert r.returncode == 2
    assert says in r.stderr and r.stderr.count("error:") == 1, r.stderr
    assert not (tmp_path / "report.json").exists()


def test_ctrl_c_stops_every_process_and_still_reports(tmp_path):
    sc = tmp_path / "away.toml"
    sc.write_text(small_scenario(robots_toml((90.0, 10.0, 80.0), (95.0, 15.0, 85.0))))
    out = tmp_path / "mission"
    p = subprocess.Popen(
        [sys.executable, "-m", "asr_swarm", "mission", "--scenario", str(sc), "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    # the sim's once-a-sim-second line says it is stepping with every agent
    sim_log, deadline = out / "logs" / "sim.log", time.monotonic() + 60
    while time.monotonic() < deadline and not (
        sim_log.exists() and " t=1.0 s " in sim_log.read_text()
    ):
        time.sleep(0.2)
    lines: list[tuple[float, str]] = []  # stderr, as read: the time each line came

    def read() -> None:
        for line in p.stderr:
            lines.append((time.monotonic(), line))

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    signalled = time.monotonic()
    p.send_signal(signal.SIGINT)
    stdout = p.stdout.read()
    p.wait(timeout=60)
    reader.join(10)
    stderr = "".join(line for _, line in lines)
    assert p.returncode == 130, stdout + stderr  # interrupted, not "not locked" (1)
    said = [t for t, line in lines if line.startswith("stopping")]
    assert said and said[0] - signalled < 1.0, stderr  # at once, not when all has stopped
    # not a terminal: plain progress lines, no carriage returns
    assert any(line.startswith(("t=", "starting")) for _, line in lines) and "\r" not in stderr
    assert "not locked" in stdout and "stopped: interrupted" in stdout
    report = json.loads((out / "report.json").read_text())
    assert not report["all_locked"] and report["sim_time_s"] > 0
    assert report["stop_reason"] == "interrupted"
    assert_all_exited_cleanly(report, out)
    left = subprocess.run(["pgrep", "-f", str(sc)], capture_output=True, text=True).stdout
    assert not left.strip(), f"processes left behind: {left}"


def test_a_sim_that_does_not_start_is_an_error_naming_its_log(tmp_path, monkeypatch):
    path = tmp_path / "near.toml"
    path.write_text(NEAR)
    mission = Mission(path, parse_scenario(NEAR, str(path)), tmp_path / "mission")
    start = mission._start

    def broken_sim(name: str, *args: str) -> None:
        # a sim that exits at once: `validate` of a file that is not there
        start(name, *(("validate", str(tmp_path / "gone.toml")) if name == "sim" else args))

    monkeypatch.setattr(mission, "_start", broken_sim)
    with pytest.raises(MissionError, match=r"the sim did not start; see .*sim\.log"):
        mission.run(threading.Event())
    assert list(mission.procs) == ["sim"]  # nothing else was started for it
    assert mission.procs["sim"].returncode == 2


def test_a_solo_mission_runs_every_agent_with_its_modem_off(tmp_path):
    sc = tmp_path / "near.toml"
    sc.write_text(NEAR)
    out = tmp_path / "mission"
    r = subprocess.run(
        [sys.executable, "-m", "asr_swarm", "mission", "--scenario", str(sc), "--out", str(out),
         "--method", "solo"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    report = json.loads((out / "report.json").read_text())
    assert report["method"] == "solo" and report["all_locked"]
    assert report["robots"]["1"]["counters"]["modem_frames_sent"] == 0
    assert_all_exited_cleanly(report, out)
