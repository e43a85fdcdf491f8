"""socketcan on a real vcan: these run only where the kernel has vcan and we may add links."""

import os
import subprocess
import threading
import time
from pathlib import Path

import can
import can.util
import pytest
from helpers import ROOT, vcan_link

from protocol.scenario.schema import RobotModel
from protocol.thrusters import (
    EscFault,
    EscState,
    EscStatus,
    ThrusterSetpoint,
    decode,
    encode,
)
from protocol.transport.can_bus import describe, open_bus
from sim_bridge.world.esc import HOMING_S, EscEmulator

SCRIPT = ROOT / "scripts" / "vcan.sh"
ROBOT = 0  # open_bus(0) -> vcan0


@pytest.fixture(scope="module")
def vcan0():
    with vcan_link("vcan0") as name:
        yield name


def _socketcan(channel: str) -> can.BusABC:
    return can.Bus(interface="socketcan", channel=channel, ignore_config=True)


@pytest.mark.vcan
def test_open_bus_picks_socketcan_on_vcan_id(vcan0, no_can_config):
    bus = open_bus(ROBOT, "fc", connect="tls/127.0.0.1:1")  # zenoh kwargs unused on socketcan
    try:
        assert bus.channel_info == f"socketcan channel '{vcan0}'"
        assert describe(bus) == f"SocketcanBus: socketcan channel '{vcan0}'"
    finally:
        bus.shutdown()


WINDOW = 100  # frames sent ahead of the reader, well inside the socket's buffer


@pytest.mark.vcan
def test_1000_frames_between_two_socketcan_buses(vcan0):
    n = 1000
    tx, rx = _socketcan(vcan0), _socketcan(vcan0)
    got: list[can.Message] = []

    def read() -> None:  # read while sending: the socket buffer holds only a few hundred
        deadline = time.monotonic() + 60
        while len(got) < n and time.monotonic() < deadline:
            msg = rx.recv(0.1)
            if msg is not None:
                got.append(msg)

    reader = threading.Thread(target=read)
    reader.start()
    try:
        for i in range(n):
            # vcan drops what a full receive buffer cannot take, and under software
            # emulation the reader can fall that far behind: keep within a window of it
            while i - len(got) >= WINDOW and reader.is_alive():
                time.sleep(0.001)
            tx.send(
                can.Message(
                    arbitration_id=i & 0x7FF, is_extended_id=False, data=i.to_bytes(2, "little")
                ),
                timeout=1.0,
            )
        reader.join(15)
        assert [int.from_bytes(m.data, "little") for m in got] == list(range(n))
        assert all(m.arbitration_id == i & 0x7FF for i, m in enumerate(got))
        assert tx.recv(0.1) is None  # the sender does not hear itself
    finally:
        reader.join(15)
        tx.shutdown()
        rx.shutdown()


@pytest.mark.vcan
def test_esc_emulator_over_vcan(vcan0):
    """An FC sends 50 Hz set-points for 1 s then stops; the ESC arms, then times out."""
    fc, esc_bus = _socketcan(vcan0), _socketcan(vcan0)
    esc = EscEmulator(RobotModel(), now=0.0)
    dt = 0.01
    statuses: list[tuple[float, EscStatus]] = []
    t0 = time.monotonic()
    tick = 0
    try:
        while tick * dt < HOMING_S + 1.5:
            t = tick * dt
            if tick % 2 == 0 and t < HOMING_S + 1.0:
                for j in range(4):
                    sp = ThrusterSetpoint(j, 0.5, 0.0, 0.0, (tick // 2) % 16, True)
                    fc.send(encode(sp), timeout=1.0)
            while (msg := esc_bus.recv(0.0)) is not None:
                esc.receive(t, msg)
            esc.step(t, dt)
            for msg in esc.due(t + dt):
                esc_bus.send(msg, timeout=1.0)
            while (msg := fc.recv(0.0)) is not None:
                rec = decode(msg)
                if isinstance(rec, EscStatus):
                    statuses.append((t, rec))
            tick += 1
            time.sleep(max(0.0, t0 + tick * dt - time.monotonic()))
    finally:
        fc.shutdown()
        esc_bus.shutdown()
    assert esc.fresh >= 150 and sum(esc.bad.values()) == 0 and esc.timeouts == 4
    armed = [s for t, s in statuses if s.state is EscState.ARMED]
    assert len(armed) > 40 and all(s.rpm > 0 for s in armed[-8:])
    last = [s for _, s in statuses[-4:]]
    assert all(s.fault & EscFault.COMMAND_TIMEOUT and s.state is EscState.STANDBY for s in last)


# ------------------------------------------------------------- scripts/vcan.sh


def test_vcan_script_usage():
    for args in ([], ["up"], ["sideways", "2"], ["up", "0"], ["down", "x"]):
        r = subprocess.run([str(SCRIPT), *args], capture_output=True, text=True, timeout=10)
        assert r.returncode == 2 and "usage:" in r.stderr, args


def test_vcan_script_says_why_it_cannot(tmp_path):
    """With an `ip` and `modprobe` that fail as they do on a kernel without vcan."""
    if Path("/sys/class/net/vcan1").exists():
        pytest.skip("vcan1 exists here")
    (tmp_path / "ip").write_text('#!/bin/sh\necho "Error: Unknown device type." >&2\nexit 2\n')
    (tmp_path / "modprobe").write_text(
        '#!/bin/sh\necho "modprobe: FATAL: Module vcan not found" >&2\nexit 1\n'
    )
    for f in ("ip", "modprobe"):
        (tmp_path / f).chmod(0o755)
    env = {**os.environ, "PATH": f"{tmp_path}:/usr/bin:/bin"}
    r = subprocess.run(
        [str(SCRIPT), "up", "2"], capture_output=True, text=True, env=env, timeout=10
    )
    assert r.returncode == 1
    if os.geteuid() != 0:
        assert "needs root" in r.stderr
    else:
        assert "cannot create vcan1" in r.stderr and "Module vcan not found" in r.stderr


@pytest.mark.vcan
def test_vcan_script_up_down_idempotent(vcan0):
    if any(Path(f"/sys/class/net/vcan{k}").exists() for k in (1, 2)):
        pytest.skip("vcan1 or vcan2 exist here; not touching them")
    try:
        for _ in range(2):
            r = subprocess.run([str(SCRIPT), "up", "2"], capture_output=True, text=True, timeout=30)
            assert r.returncode == 0, r.stderr
            assert all(Path(f"/sys/class/net/vcan{k}").exists() for k in (1, 2))
    finally:
        for _ in range(2):
            r = subprocess.run(
                [str(SCRIPT), "down", "2"], capture_output=True, text=True, timeout=30
            )
            assert r.returncode == 0, r.stderr
    assert not any(Path(f"/sys/class/net/vcan{k}").exists() for k in (1, 2))
