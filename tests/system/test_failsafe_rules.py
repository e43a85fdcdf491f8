"""Each of the agent's failsafe rules, its cause made for real in a running sim, seen to
trip and then to clear (the agent's own counters on the mesh). ``gcs_lost`` is in the
fault suite, ``stall`` in tests/firmware/test_agent_stall.py, ``sim_lost`` in
test_agent_process.py."""

from __future__ import annotations

import queue
import subprocess
import sys

import pytest
from helpers import mesh_endpoint, mesh_session, robots_toml, small_scenario

from protocol import topics as T

FAULTS = """
[[faults]]
kind = "sensor_dropout"
at_s = 5.0
robot = 1
sensor = "imu"
duration_s = 3.0

[[faults]]
kind = "can_loss"
at_s = 12.0
robot = 1
rate = 1.0
duration_s = 6.0

[[faults]]
kind = "sensor_dropout"
at_s = 25.0
robot = 1
sensor = "{ekf_sensor}"
duration_s = {ekf_s}
"""


@pytest.fixture
def run(tmp_path):
    procs: list[subprocess.Popen] = []

    def start(text: str, until_s: float) -> list:
        sc = tmp_path / "one.toml"
        sc.write_text(text)
        ep = mesh_endpoint()
        cmd = [sys.executable, "-m", "asr_swarm"]
        procs.append(subprocess.Popen(
            [*cmd, "sim", "--scenario", str(sc), "--listen", ep, "--lockstep", "--speedup",
             "max", "--duration", str(until_s)], stderr=subprocess.DEVNULL))  # fmt: skip
        session = mesh_session(ep)
        status: queue.SimpleQueue = queue.SimpleQueue()
        session.declare_subscriber(
            T.AGENT_STATUS.key(1), lambda s: status.put(T.AGENT_STATUS.decode(s.payload.to_bytes()))
        )
        procs.append(subprocess.Popen(
            [*cmd, "agent", "--scenario", str(sc), "--id", "1", "--connect", ep, "--gcs",
             "none", "--goto", "50,50,25"], stderr=subprocess.DEVNULL))  # fmt: skip
        seen = []
        try:
            while not seen or seen[-1].t < until_s - 1.5:
                seen.append(status.get(timeout=120))
        finally:
            session.close()
        return seen

    yield start
    for p in procs:
        if p.poll() is None:
            p.terminate()
        p.wait(30)


def test_sensor_esc_and_ekf_rules_trip_and_clear_when_their_causes_come_and_go(run):
    text = small_scenario(robots_toml((50.0, 50.0, 20.0)),
                          extra=FAULTS.format(ekf_sensor="fix", ekf_s=30.0))  # fmt: skip
    seen = run(text, 70.0)

    def when(rule: str, what: str, after: float) -> float | None:
        """The first status (1 Hz) after ``after`` whose count went up."""

        def count(s) -> int:
            c = s.counters.failsafe_tripped if what == "tripped" else s.counters.failsafe_cleared
            return getattr(c, rule)

        before = max((count(s) for s in seen if s.t <= after), default=0)
        return next((s.t for s in seen if s.t > after and count(s) > before), None)

    # the IMU silent 5..8 s: after 1 s the rule trips, and it clears with the first reading
    assert (
        6.0 <= when("sensor", "tripped", 5.0) <= 7.0
        and 8.0 <= when("sensor", "cleared", 6.0) <= 9.0
    )
    # every CAN frame lost 12..18 s: the ESC's replies too, the rule after 0.5 s
    assert (
        12.5 <= when("esc", "tripped", 12.0) <= 14.0
        and 18.0 <= when("esc", "cleared", 13.0) <= 20.0
    )
    # no USBL fix 25..55 s: the position grows uncertain (over 5 m) and the EKF unfit; the
    # first fix mends it
    sd = {round(s.t): s.position_sd_m for s in seen}
    tripped = when("ekf", "tripped", 25.0)
    assert tripped is not None and 30.0 < tripped < 55.0 and sd[round(tripped)] > 5.0, sd
    cleared = when("ekf", "cleared", tripped)
    assert cleared is not None and 55.0 <= cleared <= 60.0 and sd[round(cleared)] < 5.0, sd
