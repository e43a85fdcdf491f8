"""``asr-swarm sim`` as a process: alone, stopped by a signal, and in lockstep with a
scripted agent, where the truth trajectory must not depend on the speed-up."""

from __future__ import annotations

import math
import queue
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from helpers import ONE_ROBOT, SCENARIOS, mesh_endpoint, mesh_session

from protocol import messages as m
from protocol import thrusters
from protocol import topics as T


def start_sim(scenario, endpoint, *flags):
    cmd = [sys.executable, "-m", "asr_swarm", "sim", "--scenario", str(scenario)]
    cmd += ["--listen", endpoint, *flags]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_sim_runs_alone_with_a_status_line_per_sim_second(tmp_path):
    ep = mesh_endpoint()
    p = start_sim(SCENARIOS / "paper.toml", ep, "--duration", "3", "--speedup", "max")
    _, err = p.communicate(timeout=60)
    assert p.returncode == 0, err
    status = [line for line in err.splitlines() if " INFO asr.sim: t=" in line]
    assert len(status) == 3, err
    assert "Traceback" not in err


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_stops_the_sim_within_a_second(sig):
    ep = mesh_endpoint()
    p = start_sim(SCENARIOS / "paper.toml", ep, "--duration", "600")
    deadline = time.monotonic() + 30
    line = ""
    while " INFO asr.sim: t=" not in line and time.monotonic() < deadline:
        line = p.stderr.readline()
    assert " INFO asr.sim: t=" in line
    t0 = time.monotonic()
    p.send_signal(sig)
    p.wait(timeout=10)
    assert time.monotonic() - t0 < 1.0
    assert p.returncode == 0
    assert "Traceback" not in p.stderr.read()


def test_bad_input_is_one_line_and_exit_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(ONE_ROBOT.replace("lock = 50.0", "lock = 1.0"))
    r = subprocess.run([sys.executable, "-m", "asr_swarm", "sim", "--scenario", str(bad)],
                       capture_output=True, text=True, timeout=60)  # fmt: skip
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "signal.lock" in r.stderr


class ScriptedAgent:
    """Robot 1's stand-in: on every tick, a set-point that depends only on sim time, sent on
    its CAN bus, then the lockstep acknowledgement. Records the truth it is sent."""

    def __init__(self, endpoint):
        from protocol.transport.can_zenoh import ZenohBus

        # the launcher's role: a stand-in that both acts as robot 1 and reads the truth
        self.session = mesh_session(endpoint, "launcher")
        self.bus = ZenohBus(channel=1, side="fc", session=self.session)
        self.ack_pub = self.session.declare_publisher(T.CLOCK_ACK.key(1))
        self.ticks: queue.SimpleQueue = queue.SimpleQueue()
        self.truth: list[tuple[float, tuple]] = []
        self.sent = 0
        self.subs = [
            self.session.declare_subscriber(
                T.CLOCK.key(), lambda s: self.ticks.put(T.CLOCK.decode(s.payload.to_bytes()))
            ),
            self.session.declare_subscriber(
                T.TRUTH.key(1),
                lambda s: self.truth.append(
                    (lambda t: (t.t, t.position_m))(T.TRUTH.decode(s.payload.to_bytes()))
                ),
            ),
        ]
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._loop, daemon=True)
        self.thread.start()

    def _loop(self):
        last = -1
        while not self.stop.is_set():
            try:
                c: m.Clock = self.ticks.get(timeout=0.1)
            except queue.Empty:
                continue
            if c.tick <= last:  # the sim repeats a tick while it waits: answer it once
                self.ack_pub.put(T.CLOCK_ACK.encode(m.ClockAck(1, last, self.sent)))
                continue
            last = c.tick
            thrust = 0.6 + 0.4 * math.sin(0.5 * c.t)
            yaw = math.degrees(0.3 * math.sin(0.2 * c.t))
            for j in range(4):
                self.bus.send(
                    thrusters.encode(
                        thrusters.ThrusterSetpoint(j, thrust, yaw, 0.0, c.tick % 16, True)
                    )
                )
                self.sent += 1
            self.ack_pub.put(T.CLOCK_ACK.encode(m.ClockAck(1, c.tick, self.sent)))

    def close(self):
        self.stop.set()
        self.thread.join(timeout=2)
        self.bus.shutdown()
        self.session.close()


def lockstep_truth(tmp_path, speedup: str) -> list[tuple[float, tuple]]:
    sc = tmp_path / "one.toml"
    sc.write_text(ONE_ROBOT)
    ep = mesh_endpoint()
    p = start_sim(sc, ep, "--lockstep", "--speedup", speedup, "--duration", "4")
    agent = ScriptedAgent(ep)
    try:
        _, err = p.communicate(timeout=120)
    finally:
        agent.close()
    assert p.returncode == 0, err
    assert "dropped" not in err, err
    return agent.truth


def test_lockstep_trajectory_does_not_depend_on_the_speedup(tmp_path):
    # the first truth may go out before the agent's subscription is up: compare from 0.1 s
    slow = [x for x in lockstep_truth(tmp_path, "1") if x[0] >= 0.1]
    fast = [x for x in lockstep_truth(tmp_path, "10") if x[0] >= 0.1]
    assert len(slow) >= 30 and len(slow) == len(fast)
    assert slow == fast  # bit for bit
    start, end = np.array(slow[0][1]), np.array(slow[-1][1])
    assert np.linalg.norm(end - start) > 0.5  # the set-points really moved the robot


def test_a_silent_agent_is_dropped_from_the_lockstep_and_the_sim_goes_on(tmp_path):
    sc = tmp_path / "one.toml"
    sc.write_text(ONE_ROBOT)
    ep = mesh_endpoint()
    p = start_sim(sc, ep, "--lockstep", "--speedup", "max", "--duration", "30",
                  "--ack-timeout", "1")  # fmt: skip
    agent = ScriptedAgent(ep)
    try:
        deadline = time.monotonic() + 30
        while not agent.truth or agent.truth[-1][0] < 2.0:
            assert time.monotonic() < deadline
            time.sleep(0.05)
        agent.stop.set()  # the agent hangs: it stops acknowledging
        _, err = p.communicate(timeout=60)
    finally:
        agent.close()
    assert p.returncode == 0
    assert "agent 1 silent at tick" in err and "dropped from the lockstep" in err
    assert "stopped at t=30.00 s" in err


def test_a_paced_sims_status_line_counts_the_agents_it_hears(tmp_path):
    """Issue 17: paced, where agents do not acknowledge ticks, it said agents=0."""
    sc = tmp_path / "one.toml"
    sc.write_text(ONE_ROBOT)
    ep = mesh_endpoint()
    sim = start_sim(sc, ep, "--duration", "60")
    agent = subprocess.Popen(
        [sys.executable, "-m", "asr_swarm", "agent", "--scenario", str(sc), "--id", "1",
         "--connect", ep, "--gcs", "none", "--goto", "50,50,25"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        deadline, line = time.monotonic() + 45, ""
        while "agents=1 " not in line and time.monotonic() < deadline:
            line = sim.stderr.readline()
        assert "agents=1 " in line, line
    finally:
        for p in (agent, sim):
            p.terminate()
            p.wait(10)
