"""MAVProxy, as a field engineer runs it, on the ground station's ``--out`` port against a
running agent: without the key its commands are refused with a reason; with ``signing key
<passphrase>`` (the key from ``asr-swarm key``) ``param fetch`` lists the parameters,
``wp list`` answers, REQUEST_MESSAGE, SET_MESSAGE_INTERVAL and DO_SET_MODE are accepted,
the battery, HUD, time, home and global position show, ``arm throttle`` and a return
work, and ``param set`` changes how the robot moves at once (the rise speed, seen in the
sim's ground truth) and lives on in the agent's parameter file."""

from __future__ import annotations

import re
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from helpers import Processes, free_port, mesh_endpoint, small_scenario, truth_listener

from firmware_py.agent_cli import read_params
from protocol.mission_key import passphrase_path, write_passphrase_key

MAVPROXY = shutil.which("mavproxy.py", path=str(Path(sys.executable).parent))
pytestmark = pytest.mark.skipif(MAVPROXY is None, reason="MAVProxy (pip install MAVProxy)")

DEEP = small_scenario("[[robots]]\nid = 1\nposition_m = [50.0, 50.0, 20.0]\n")


class MavProxy:
    """mavproxy.py with its console on a pipe: ``do`` a command line, ``expect`` output."""

    def __init__(self, master: str, cwd: Path) -> None:
        self.proc = subprocess.Popen([MAVPROXY, f"--master={master}"], cwd=cwd, text=True,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT)  # fmt: skip
        self.out: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.out.append(line.rstrip())

    def do(self, line: str) -> int:
        """Send a command line; the index of the output it may answer from."""
        start = len(self.out)
        assert self.proc.stdin is not None
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        return start

    def expect(self, pattern: str, start: int = 0, timeout: float = 20.0) -> re.Match[str]:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for line in self.out[start:]:
                if m := re.search(pattern, line):
                    return m
            time.sleep(0.1)
        raise AssertionError(f"no {pattern!r} from MAVProxy; last lines: {self.out[-15:]}")

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()


def rise_rate(truth: list, seconds: float) -> float:
    """The robot's mean upward speed (m/s) over the last ``seconds`` of ground truth."""
    time.sleep(seconds)
    recent = [s for s in list(truth) if s.t >= truth[-1].t - seconds]
    t = np.array([s.t for s in recent])
    z = np.array([s.position_m[2] for s in recent])
    return float(-np.polyfit(t, z, 1)[0])


def test_mavproxy_fetches_sets_and_commands_through_the_ground_station(tmp_path):
    (tmp_path / "deep.toml").write_text(DEEP)
    key = tmp_path / "mission.key"
    write_passphrase_key(key)
    passphrase = passphrase_path(key).read_text().strip()
    params = tmp_path / "robot1.parm"
    ep = mesh_endpoint()
    port, fwd = free_port(socket.SOCK_DGRAM), free_port(socket.SOCK_DGRAM)
    procs = Processes()
    mp = None
    session = None
    try:
        procs.start("sim", "--scenario", str(tmp_path / "deep.toml"), "--listen", ep,
                    "--duration", "300", "--key", str(key))  # fmt: skip
        procs.start("gcs", "--listen", f"udpin:127.0.0.1:{port}", "--key", str(key),
                    "--headless", "--tlog", str(tmp_path / "run.tlog"),
                    "--out", f"udpout:127.0.0.1:{fwd}")  # fmt: skip
        procs.start("agent", "--scenario", str(tmp_path / "deep.toml"), "--id", "1",
                    "--connect", ep, "--gcs", f"udpout:127.0.0.1:{port}", "--key", str(key),
                    "--params", str(params))  # fmt: skip
        session, _sub, truth = truth_listener(ep, key)
        mp = MavProxy(f"udpin:127.0.0.1:{fwd}", tmp_path)
        mp.expect(r"Detected vehicle 1:1", timeout=30)

        # without the key: the robot refuses, and says why
        at = mp.do("arm throttle")
        mp.expect(r"COMPONENT_ARM_DISARM: DENIED", at)
        mp.expect(r"AP: cmd 400 refused: unsigned", at)

        mp.expect(r"Setup signing key", mp.do(f"signing key {passphrase}"))
        at = mp.do("param fetch")
        mp.expect(r"Received 50 parameters", at)
        mp.expect(r"CTL_RISE_SPD\s+0\.25", mp.do("param show CTL_RISE_SPD"))
        mp.expect(r"Requesting 0 waypoints", mp.do("wp list"))
        # the capability and message services, and the telemetry a GCS shows
        mp.do("long REQUEST_MESSAGE 148")  # MAVProxy keeps this command's ACK to itself
        time.sleep(1.0)
        mp.expect(r"AUTOPILOT_VERSION \{capabilities : 139270", mp.do("status AUTOPILOT_VERSION"))
        at = mp.do("long SET_MESSAGE_INTERVAL 30 2000000")  # ATTITUDE at 0.5 Hz
        mp.expect(r"SET_MESSAGE_INTERVAL: ACCEPTED", at)
        for kind, field in (("BATTERY_STATUS", "voltages : \\[12"), ("VFR_HUD", "alt : -"),
                            ("SYSTEM_TIME", "time_boot_ms"), ("HOME_POSITION", "latitude"),
                            ("GLOBAL_POSITION_INT", "lat : 39")):  # fmt: skip
            mp.expect(rf"{kind} {{.*{field}", mp.do(f"status {kind}"))

        mp.expect(r"param CTL_RISE_SPD = 0\.05", mp.do("param set CTL_RISE_SPD 0.05"))
        mp.expect(r"COMPONENT_ARM_DISARM: ACCEPTED", mp.do("arm throttle"))
        mp.expect(r"NAV_RETURN_TO_LAUNCH: ACCEPTED", mp.do("long NAV_RETURN_TO_LAUNCH"))
        time.sleep(3.0)  # the speed settles
        slow = rise_rate(truth, 4.0)
        mp.expect(r"param CTL_RISE_SPD = 0\.25", mp.do("param set CTL_RISE_SPD 0.25"))
        time.sleep(3.0)
        fast = rise_rate(truth, 4.0)
        at = mp.do("long DO_SET_MODE 1 0")  # IDLE: stop, hold
        mp.expect(r"DO_SET_MODE: ACCEPTED", at)
        mp.expect(r"AP: stage IDLE", at)
        print(f"rise rate: {slow:.3f} m/s at CTL_RISE_SPD 0.05, {fast:.3f} m/s at 0.25")
        assert 0.03 < slow < 0.08 and 0.15 < fast < 0.32, (slow, fast)
        assert read_params(params) == {"CTL_RISE_SPD": 0.25}
    finally:
        if mp is not None:
            mp.close()
        if session is not None:
            session.close()
        errs = procs.stop()
    assert not any("Traceback" in e for e in errs), errs
