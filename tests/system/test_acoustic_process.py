"""``asr-swarm acoustic`` as a process, with the sim bridge's clock and truth."""

from __future__ import annotations

import queue
import subprocess
import sys
import time

import pytest
from helpers import mesh_endpoint, mesh_session, small_scenario

from protocol import messages as m
from protocol import topics as T
from protocol.acoustic import Stage, Status, StatusFlag, decode, encode
from protocol.mission_key import default_key
from protocol.scenario import parse_scenario
from sim_bridge.acoustic.profiles import profile_for
from sim_bridge.world.water import sound_speed_mackenzie

TWO = small_scenario(
    "[[robots]]\nid = 1\nposition_m = [10.0, 50.0, 20.0]\n\n"
    "[[robots]]\nid = 2\nposition_m = [90.0, 50.0, 20.0]\n",
    extra='\n[acoustic]\nprofile = "micromodem-rate0"\nmac = "aloha"\n',  # a frame goes at once
)


@pytest.fixture
def running(tmp_path):
    sc = tmp_path / "two.toml"
    sc.write_text(TWO)
    ep = mesh_endpoint()
    cmd = [sys.executable, "-m", "asr_swarm"]
    sim = subprocess.Popen(
        [*cmd, "sim", "--scenario", str(sc), "--listen", ep, "--duration", "60"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    emu = subprocess.Popen(
        [*cmd, "acoustic", "--scenario", str(sc), "--connect", ep],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    session, modem1 = mesh_session(ep), mesh_session(ep, "agent-1")  # robot 1's modem
    yield session, modem1, emu
    modem1.close()
    session.close()
    for p in (emu, sim):
        if p.poll() is None:
            p.terminate()
        p.communicate(timeout=10)


def test_a_frame_arrives_after_range_over_c_plus_airtime(running):
    session, modem1, emu = running
    ticks: queue.SimpleQueue = queue.SimpleQueue()
    rx: queue.SimpleQueue = queue.SimpleQueue()
    session.declare_subscriber(
        T.CLOCK.key(), lambda s: ticks.put(T.CLOCK.decode(s.payload.to_bytes()))
    )
    session.declare_subscriber(
        T.ACOUSTIC_RX.key(2), lambda s: rx.put(T.ACOUSTIC_RX.decode(s.payload.to_bytes()))
    )
    tx = modem1.declare_publisher(T.ACOUSTIC_TX.key(1))
    stats: list = []
    session.declare_subscriber(
        T.ACOUSTIC_STATS.key(),
        lambda s: stats.append(T.ACOUSTIC_STATS.decode(s.payload.to_bytes())),
    )
    key = default_key()
    frame = encode(Status(1, 7, (10.0, 50.0, 20.0), Stage.CRUISE, StatusFlag.ARMED), key)
    clock = ticks.get(timeout=30)
    while clock.t < 2.0:  # let truth reach the emulator
        clock = ticks.get(timeout=10)
    time.sleep(0.5)
    latest = ticks.get(timeout=10)
    while not ticks.empty():  # send at the current sim time, not a tick queued here
        latest = ticks.get()
    sent_at = latest.t + 0.5  # a moment ahead: the emulator starts it exactly then
    tx.put(T.ACOUSTIC_TX.encode(m.AcousticTx(sent_at, 1, frame)))
    got = rx.get(timeout=20)
    assert decode(got.frame, key).seq == 7
    profile = profile_for(parse_scenario(TWO).acoustic)
    c = sound_speed_mackenzie(15.0, 35.0, 50.0)
    expected = sent_at + 80.0 / c + profile.airtime_s(len(frame))
    assert got.t == pytest.approx(expected, abs=1e-3)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and not any(
        lc.src == 1 and lc.dst == 2 and lc.outcomes.get("delivered")
        for s in stats
        for lc in s.links
    ):
        time.sleep(0.1)
    assert any(lc.outcomes.get("delivered") == 1 for s in stats for lc in s.links if lc.src == 1)
    emu.terminate()
    out, err = emu.communicate(timeout=10)
    assert emu.returncode == 0 and "Traceback" not in err
    assert "delivered" in out and "delivery lateness" in out
