"""Issue 16's attacks on running processes, from a plain Zenoh peer on the mission's
endpoint: each failed on the code before its fix (how is said in each test) and must now
be refused and counted while the mission goes on."""

from __future__ import annotations

import math
import queue
import subprocess
import time

import pytest
import zenoh
from helpers import ONE_ROBOT, Processes, free_port, small_scenario

from protocol import messages as m
from protocol import topics as T
from protocol.acoustic import Stage, Status, StatusFlag, encode
from protocol.mission_key import default_key
from protocol.scenario import AcousticDelay, CanLoss, SensorDropout
from protocol.transport.zenoh_config import make_config

pytestmark = pytest.mark.security
TWO = small_scenario(
    "[[robots]]\nid = 1\nposition_m = [10.0, 50.0, 20.0]\n\n"
    "[[robots]]\nid = 2\nposition_m = [90.0, 50.0, 20.0]\n",
    extra='\n[acoustic]\nprofile = "micromodem-rate0"\nmac = "aloha"\n',  # a frame goes at once
)


@pytest.fixture
def procs():
    ps = Processes()
    yield ps
    ps.stop()


@pytest.fixture
def attacker():
    """A plain Zenoh session, and a function that points it at an endpoint."""
    sessions: list[zenoh.Session] = []

    def join(endpoint: str) -> zenoh.Session:
        sessions.append(zenoh.open(make_config(connect=[endpoint])))
        return sessions[-1]

    yield join
    for s in sessions:
        s.close()


def collect(session: zenoh.Session, topic: T.Topic, key: str) -> queue.SimpleQueue:
    q: queue.SimpleQueue = queue.SimpleQueue()
    session.declare_subscriber(key, lambda s: q.put(topic.decode(s.payload.to_bytes())))
    return q


def latest(q: queue.SimpleQueue, timeout: float = 30.0):
    """The newest message queued by now (waiting for a first one)."""
    msg = q.get(timeout=timeout)
    while not q.empty():
        msg = q.get()
    return msg


def wait_for(q: queue.SimpleQueue, pred, timeout: float):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            msg = q.get(timeout=max(deadline - time.monotonic(), 0.01))
        except queue.Empty:
            break
        if pred(msg):
            return msg
    return None


def test_runtime_faults_the_scenario_would_refuse_are_refused_and_counted(
    tmp_path, procs, attacker
):
    """Before: ``sensor = "bogus"`` raised in the sim (exit 1), and a NaN acoustic delay was
    taken, after which no frame arrived while the emulator counted them delivered."""
    sc = tmp_path / "two.toml"
    sc.write_text(TWO)
    ep = f"tcp/127.0.0.1:{free_port()}"
    sim = procs.start("sim", "--scenario", str(sc), "--listen", ep, "--duration", "120")
    emu = procs.start("acoustic", "--scenario", str(sc), "--connect", ep, stdout=subprocess.PIPE)
    s = attacker(ep)
    ticks = collect(s, T.CLOCK, T.CLOCK.key())
    rx = collect(s, T.ACOUSTIC_RX, T.ACOUSTIC_RX.key(2))
    stats = collect(s, T.SIM_STATS, T.SIM_STATS.key())
    while latest(ticks).t < 2.0:  # the emulator has had the robots' truth
        time.sleep(0.2)

    bad = [
        SensorDropout(at_s=0.0, duration_s=5.0, robot=1, sensor="bogus"),
        AcousticDelay(at_s=0.0, duration_s=1000.0, delay_s=math.nan),
        CanLoss(at_s=0.0, duration_s=5.0, rate=0.5, robot=99),
    ]
    for f in bad:
        s.put(T.FAULTS.key(), T.FAULTS.encode(m.FaultCommand(f)))
    time.sleep(1.0)
    assert sim.poll() is None and emu.poll() is None

    key = default_key()
    tx = s.declare_publisher(T.ACOUSTIC_TX.key(1))
    for seq in range(5):  # one every 4 s: each is on the water 3 s at rate 0
        frame = encode(Status(1, seq, (10.0, 50.0, 20.0), Stage.CRUISE, StatusFlag.ARMED), key)
        tx.put(T.ACOUSTIC_TX.encode(m.AcousticTx(latest(ticks).t + 0.2, 1, frame)))
        time.sleep(4.0)
    got = []
    while (msg := wait_for(rx, lambda x: x.frame, 10.0)) is not None and len(got) < 5:
        got.append(msg)
    assert len(got) == 5  # the NaN delay did not black the modems out
    sim_stats = wait_for(stats, lambda x: x.mesh_rejected >= len(bad), 5.0)
    assert sim_stats is not None, "the sim did not count the refused faults"

    emu.terminate()
    out, err = emu.communicate(timeout=10)
    assert emu.returncode == 0 and "Traceback" not in err
    assert f"rejected_faults {len(bad)}" in " ".join(out.split())
    assert "refused on asr/faults" in err
    assert sim.poll() is None


def test_a_forged_tick_does_not_freeze_an_agent(tmp_path, procs, attacker):
    """Before: one ``Clock(tick = 2**62)`` on ``asr/clock`` became the agent's clock, every
    real tick after it was 'old', and its loop stopped."""
    sc = tmp_path / "one.toml"
    sc.write_text(ONE_ROBOT)
    ep = f"tcp/127.0.0.1:{free_port()}"
    procs.start("sim", "--scenario", str(sc), "--listen", ep, "--duration", "120")
    procs.start("agent", "--scenario", str(sc), "--id", "1", "--connect", ep, "--gcs", "none",
                "--goto", "50,50,25")  # fmt: skip
    s = attacker(ep)
    status = collect(s, T.AGENT_STATUS, T.AGENT_STATUS.key(1))
    first = status.get(timeout=60)
    forged = [
        m.Clock(2**62, 2**62 * 0.02, 0.02, "realtime", 1.0),
        m.Clock(first_tick := round(first.t / 0.02) + 40, first_tick * 0.02, 0.01, "realtime", 1.0),
    ]
    for c in forged:
        s.put(T.CLOCK.key(), T.CLOCK.encode(c))
    # on the sim's time: the forged clock's would be 2**62 ticks on
    later = wait_for(status, lambda x: first.t + 4.0 <= x.t < first.t + 60.0, 15.0)
    assert later is not None, "the agent's loop stopped after the forged ticks"
    assert later.counters.mesh_rejected.get("clock", 0) >= len(forged)


def test_a_forged_ack_does_not_stall_the_lockstep(tmp_path, procs, attacker):
    """Before: one ``ClockAck(can_frames = 2**40)`` made the sim wait the whole ack timeout
    on every tick after it, for frames that never came: 50 ticks/s became 0.2."""
    sc = tmp_path / "one.toml"
    sc.write_text(ONE_ROBOT)
    ep = f"tcp/127.0.0.1:{free_port()}"
    procs.start("sim", "--scenario", str(sc), "--listen", ep, "--lockstep", "--speedup", "max",
                "--duration", "600")  # fmt: skip
    procs.start("agent", "--scenario", str(sc), "--id", "1", "--connect", ep, "--gcs", "none",
                "--goto", "50,50,25")  # fmt: skip
    s = attacker(ep)
    ticks = collect(s, T.CLOCK, T.CLOCK.key())
    stats = collect(s, T.SIM_STATS, T.SIM_STATS.key())
    assert wait_for(ticks, lambda c: c.t >= 2.0, 90.0) is not None, "lockstep did not start"
    now = latest(ticks)
    s.put(T.CLOCK_ACK.key(1), T.CLOCK_ACK.encode(m.ClockAck(1, now.tick, 2**40, 0)))
    s.put(T.CLOCK_ACK.key(1), T.CLOCK_ACK.encode(m.ClockAck(1, now.tick + 10**6, 0, 0)))
    # 10 sim s: a few wall seconds in lockstep; at 0.2 ticks/s it would be 40 minutes
    assert wait_for(ticks, lambda c: c.t >= now.t + 10.0, 60.0) is not None
    assert wait_for(stats, lambda x: x.mesh_rejected >= 2 and not x.lockstep_dropped, 5.0)
