"""The bus tools on a kernel bus: candump (can-utils), python-can's logger and cantools
decode see a robot's set-points frame for frame, at their rate, and the ESC's command
timeout when its agent dies. Runs where vcan can be made (``make test-vcan`` boots a VM
whose kernel has it)."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import numpy as np
import pytest
from helpers import ONE_ROBOT, ROOT, mesh_endpoint, truth_listener, vcan_link

from protocol.thrusters import EscFault, EscStatus, ThrusterSetpoint, decode
from protocol.transport.can_bus import open_bus

SETPOINT_IDS = range(0x110, 0x114)
ESC_STATUS_IDS = range(0x120, 0x124)
KILL_AT_S = 4.0  # sim s: the agent dies mid-thrust
AFTER_S = 1.5  # sim s the ESC runs on without it (its timeout is 0.2 s)
SLOW = 600  # wall s allowed for a step: under software emulation Python runs ~15x slower
pytestmark = pytest.mark.vcan


def _tool(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        pytest.skip(f"{name} not installed (apt-get install can-utils)")
    return path


def _frames(log: Path) -> list[can.Message]:
    """Every frame of a python-can or candump -L log (the same text format)."""
    return list(can.LogReader(str(log)))


def _setpoints(frames: list[can.Message]) -> list[tuple[int, bytes]]:
    return [(f.arbitration_id, bytes(f.data)) for f in frames if f.arbitration_id in SETPOINT_IDS]


def _wait(what: str, done, timeout: float = SLOW) -> None:
    deadline = time.monotonic() + timeout
    while not done():
        assert time.monotonic() < deadline, f"{what}: not within {timeout} s"
        time.sleep(0.1)


@pytest.fixture
def vcan1():
    with vcan_link("vcan1") as name:
        yield name


@pytest.fixture
def bus_procs():
    procs: list[subprocess.Popen] = []
    yield procs
    for p in procs:
        if p.poll() is None:
            p.kill()
        p.wait(30)


def test_open_bus_uses_the_kernel_bus_when_configured(vcan1, monkeypatch):
    monkeypatch.setenv("CAN_INTERFACE", "socketcan")  # as the VM suite runs missions
    bus = open_bus(1, "fc")
    try:
        assert bus.channel_info == "socketcan channel 'vcan1'"
    finally:
        bus.shutdown()


def test_bus_tools_see_every_setpoint_and_the_esc_timeout(tmp_path, vcan1, bus_procs):
    candump, cansend = _tool("candump"), _tool("cansend")
    env = {**os.environ, "CAN_INTERFACE": "socketcan", "PYTHONUNBUFFERED": "1"}
    dump_log, logger_log, agent_log = (tmp_path / f"{n}.log" for n in ("candump", "logger", "fc"))

    # the two listeners first, each seen listening before a frame matters
    with dump_log.open("w") as out:
        bus_procs.append(subprocess.Popen([candump, "-L", vcan1], stdout=out))
    probe = "7FF#A5"

    def dumped() -> bool:
        subprocess.run([cansend, vcan1, probe], check=True, timeout=10)
        time.sleep(0.2)
        return "7FF#A5" in dump_log.read_text()

    _wait("candump listening", dumped, 30)
    logger = subprocess.Popen(
        [sys.executable, "-m", "can.logger", "-i", "socketcan", "-c", vcan1, "-f", str(logger_log)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
    )  # fmt: skip
    bus_procs.append(logger)
    _wait("can.logger connected", lambda: "Connected to" in logger.stdout.readline())

    sc = tmp_path / "one.toml"
    sc.write_text(ONE_ROBOT)
    ep = mesh_endpoint()
    run = [sys.executable, "-m", "asr_swarm"]
    # at most 4x real time, so that python-can's logger keeps up on a fast machine
    bus_procs.append(subprocess.Popen(
        [*run, "sim", "--scenario", str(sc), "--listen", ep, "--lockstep", "--speedup", "4",
         "--ack-timeout", "2", "--duration", "60"],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT,
    ))  # fmt: skip
    session, _, truth = truth_listener(ep)
    agent = subprocess.Popen(
        [*run, "agent", "--scenario", str(sc), "--id", "1", "--connect", ep, "--gcs", "none",
         "--goto", "62,44,26", "--can-log", str(agent_log)],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT,
    )  # fmt: skip
    bus_procs.append(agent)
    try:
        _wait(f"sim time {KILL_AT_S} s", lambda: truth and truth[-1].t >= KILL_AT_S)
        agent.send_signal(signal.SIGKILL)  # a flight controller that dies mid-thrust
        agent.wait(30)
        killed_at = truth[-1].t
        # the sim drops the dead agent from lockstep after --ack-timeout, then runs on
        _wait("the ESC running on alone", lambda: truth[-1].t >= killed_at + AFTER_S)
    finally:
        session.close()
    logger.send_signal(signal.SIGINT)  # it flushes its file on SIGINT
    logger.wait(60)
    time.sleep(0.5)  # candump writes each frame as it comes

    dumped_frames, logged_frames = _frames(dump_log), _frames(logger_log)
    assert {f.channel for f in dumped_frames} == {vcan1}
    on_bus = _setpoints(dumped_frames)
    # both tools saw the same set-points, frame for frame
    assert on_bus == _setpoints(logged_frames)
    # and the agent sent exactly those: its log (cut where the kill lost its buffer) is
    # their beginning, stamped on the sim's clock at 50 Hz per jet
    sent = [f for f in _frames(agent_log) if not f.is_rx and f.arbitration_id in SETPOINT_IDS]
    assert len(sent) >= 4 * 50 * (KILL_AT_S - 2.0), len(sent)
    assert _setpoints(sent) == on_bus[: len(sent)]
    for jet in SETPOINT_IDS:
        stamps = np.array([f.timestamp for f in sent if f.arbitration_id == jet])
        # Unix stamps to the microsecond: a difference is within 2 µs of the 20 ms step
        assert np.allclose(np.diff(stamps), 0.02, atol=2e-6), f"jet {jet:#x}"
    assert any(decode(f).enable for f in dumped_frames if f.arbitration_id in SETPOINT_IDS)

    # the ESC's timeout, on the kernel bus: after the last set-point, every jet reports it
    last = max(i for i, f in enumerate(dumped_frames) if f.arbitration_id in SETPOINT_IDS)
    after = [decode(f) for f in dumped_frames[last + 1 :] if f.arbitration_id in ESC_STATUS_IDS]
    timed_out = {s.thruster for s in after if isinstance(s, EscStatus)
                 and s.fault & EscFault.COMMAND_TIMEOUT}  # fmt: skip
    assert timed_out == {0, 1, 2, 3}

    # cantools reads candump's log with the project's DBC
    cantools = Path(sys.executable).with_name("cantools")
    decoded = subprocess.run(
        [str(cantools), "decode", "--single-line", str(ROOT / "protocol" / "thrusters.dbc")],
        stdin=dump_log.open(), capture_output=True, text=True, timeout=120, check=True,
    ).stdout.splitlines()  # fmt: skip
    sp_lines = [ln for ln in decoded if ":: ThrusterSetpoint" in ln]
    assert len(sp_lines) == len(on_bus) and all("Enable:" in ln for ln in sp_lines)
    fault_lines = [ln for ln in decoded if ":: EscStatus" in ln and "Fault: 0," not in ln]
    assert len(fault_lines) >= 4
    assert isinstance(decode(dumped_frames[last]), ThrusterSetpoint)
