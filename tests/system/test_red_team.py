"""Issue 16's attacks on running processes. Without the mission key a Zenoh session gets no
link at all: it neither hears the mission nor is heard. With it, each role may say only its
own keys. And what a role may say is still checked by whoever takes it: the attacks below
come from inside, each as the role whose keys it forges (the launcher's faults, the sim's
clock, an agent's acks); each failed on the code before its fix (how is said in each test)
and must now be refused and counted while the mission goes on."""

from __future__ import annotations

import json
import math
import queue
import subprocess
import time

import msgspec
import pytest
import zenoh
from helpers import ONE_ROBOT, Processes, mesh_endpoint, mesh_session, small_scenario

from protocol import messages as m
from protocol import thrusters
from protocol import topics as T
from protocol.acoustic import Stage, Status, StatusFlag, encode
from protocol.mission_key import default_key
from protocol.scenario import AcousticDelay, CanLoss, SensorDropout
from protocol.transport import mesh_auth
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
    """A function that joins a session to an endpoint: as a role of the mission (with its
    key), or with no credentials (``role=None``), or with another mission's (``key``)."""
    sessions: list[zenoh.Session] = []

    def join(endpoint: str, role: str | None = "observer", key: bytes | None = None):
        if role is None:  # TLS with no certificate: what a stranger can do
            cfg = make_config(connect=[endpoint], listen=[])
            ca = mesh_auth.MeshAuth(default_key(), "observer", (1,)).files()["ca"]
            cfg.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(ca))
            sessions.append(zenoh.open(cfg))
        else:
            sessions.append(mesh_session(endpoint, role, key))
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
    ep = mesh_endpoint()
    sim = procs.start("sim", "--scenario", str(sc), "--listen", ep, "--duration", "120")
    emu = procs.start("acoustic", "--scenario", str(sc), "--connect", ep, stdout=subprocess.PIPE)
    s = attacker(ep, "launcher")  # the one role that may say faults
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
    real tick after it was 'old', and its loop stopped. The agent's ticks now come with its
    readings (``asr/sim/<id>/sensors``): forged there, and refused."""
    sc = tmp_path / "one.toml"
    sc.write_text(ONE_ROBOT)
    ep = mesh_endpoint()
    procs.start("sim", "--scenario", str(sc), "--listen", ep, "--duration", "120")
    procs.start("agent", "--scenario", str(sc), "--id", "1", "--connect", ep, "--gcs", "none",
                "--goto", "50,50,25")  # fmt: skip
    s = attacker(ep, "sim")  # the role that may say ticks: a second, lying sim
    status = collect(s, T.AGENT_STATUS, T.AGENT_STATUS.key(1))
    first = status.get(timeout=60)
    forged = [
        m.Clock(2**62, 2**62 * 0.02, 0.02, "realtime", 1.0),
        m.Clock(first_tick := round(first.t / 0.02) + 40, first_tick * 0.02, 0.01, "realtime", 1.0),
    ]
    for c in forged:
        s.put(T.SENSORS.key(1), T.SENSORS.encode(m.Readings(c)))
    # on the sim's time: the forged clock's would be 2**62 ticks on
    later = wait_for(status, lambda x: first.t + 4.0 <= x.t < first.t + 60.0, 15.0)
    assert later is not None, "the agent's loop stopped after the forged ticks"
    assert later.counters.mesh_rejected.get("sensors", 0) >= len(forged)


def test_a_forged_ack_does_not_stall_the_lockstep(tmp_path, procs, attacker):
    """Before: one ``ClockAck(can_frames = 2**40)`` made the sim wait the whole ack timeout
    on every tick after it, for frames that never came: 50 ticks/s became 0.2."""
    sc = tmp_path / "one.toml"
    sc.write_text(ONE_ROBOT)
    ep = mesh_endpoint()
    procs.start("sim", "--scenario", str(sc), "--listen", ep, "--lockstep", "--speedup", "max",
                "--duration", "600")  # fmt: skip
    procs.start("agent", "--scenario", str(sc), "--id", "1", "--connect", ep, "--gcs", "none",
                "--goto", "50,50,25")  # fmt: skip
    s = attacker(ep, "agent-1")  # the agent whose acks it forges
    observer = attacker(ep)  # the clock and the stats are not sent to an agent
    ticks = collect(observer, T.CLOCK, T.CLOCK.key())
    stats = collect(observer, T.SIM_STATS, T.SIM_STATS.key())
    assert wait_for(ticks, lambda c: c.t >= 2.0, 90.0) is not None, "lockstep did not start"
    now = latest(ticks)
    s.put(T.CLOCK_ACK.key(1), T.CLOCK_ACK.encode(m.ClockAck(1, now.tick, 2**40, 0)))
    s.put(T.CLOCK_ACK.key(1), T.CLOCK_ACK.encode(m.ClockAck(1, now.tick + 10**6, 0, 0)))
    # 10 sim s: a few wall seconds in lockstep; at 0.2 ticks/s it would be 40 minutes
    assert wait_for(ticks, lambda c: c.t >= now.t + 10.0, 60.0) is not None
    assert wait_for(stats, lambda x: x.mesh_rejected >= 2 and not x.lockstep_dropped, 5.0)


# --- the door: the mission key ---------------------------------------------------------

DISARMED = small_scenario(
    "[[robots]]\nid = 1\nposition_m = [10.0, 50.0, 20.0]\n\n"
    "[[robots]]\nid = 2\nposition_m = [50.0, 50.0, 20.0]\n"
)


FORGED_FIX = (75.0, 50.0, 20.0)  # robot 2 is at x = 50


def _forgeries(clock: m.Clock) -> list[tuple[str, bytes]]:
    """What moved a disarmed robot 2.5 m, or its estimate 25.3 m, on the open mesh: its
    four jets enabled at full thrust, and six USBL fixes 25 m off (now each on a tick just
    ahead of the sim's ``clock``, as the readings of a tick come)."""
    frames = []
    for jet in range(4):
        msg = thrusters.encode(thrusters.ThrusterSetpoint(jet, 1.0, 0.0, 0.0, 0, True))
        frame = m.CanFrame(7, jet, time.time(), msg.arbitration_id, False, False, False, False,
                           msg.dlc, bytes(msg.data))  # fmt: skip
        frames.append((T.CAN_FC.key(2), T.CAN_FC.encode(m.CanFrames((frame,)))))
    for k in range(1, 7):
        tick = clock.tick + 5 * k
        ahead = msgspec.structs.replace(clock, tick=tick, t=tick * clock.dt)
        fixes = (m.Fix(ahead.t, ahead.t - 0.1, FORGED_FIX, 0.5),)
        frames.append((T.SENSORS.key(2), T.SENSORS.encode(m.Readings(ahead, fixes=fixes))))
    return frames


@pytest.fixture
def disarmed(tmp_path, procs) -> str:
    """A sim and robot 2's agent, disarmed, on a fresh endpoint (returned)."""
    sc = tmp_path / "two.toml"
    sc.write_text(DISARMED)
    ep = mesh_endpoint()
    procs.start("sim", "--scenario", str(sc), "--listen", ep, "--duration", "120")
    procs.start("agent", "--scenario", str(sc), "--id", "2", "--connect", ep, "--gcs", "none")
    return ep


def _robot2(observer) -> tuple[queue.SimpleQueue, queue.SimpleQueue]:
    return (collect(observer, T.TRUTH, T.TRUTH.key(2)),
            collect(observer, T.AGENT_STATUS, T.AGENT_STATUS.key(2)))  # fmt: skip


def _unmoved(truth: queue.SimpleQueue, status: queue.SimpleQueue, before) -> None:
    time.sleep(3.0)
    (tr0, _), tr1, st1 = before, latest(truth), latest(status)
    assert math.dist(tr0.position_m, tr1.position_m) < 0.05, "the disarmed robot moved"
    # the estimate wanders a metre or two without fixes; the forged ones were 25 m off
    assert math.dist(st1.position_m, FORGED_FIX) > 15.0, "its estimate was moved"


def test_without_the_mission_key_a_session_neither_hears_nor_is_heard(disarmed, attacker):
    """Done when: a session with no credentials, or another mission's, on a running
    mission's endpoint, receives no sample and gets none taken. Before: the mesh was open,
    and these frames drove a disarmed robot and moved its estimate."""
    ep = disarmed
    observer = attacker(ep)
    truth, status = _robot2(observer)
    ticks = collect(observer, T.CLOCK, T.CLOCK.key())
    before = (latest(truth), latest(status, 60.0))
    strangers = [attacker(ep, None), attacker(ep, "agent-2", bytes(range(40, 72)))]
    heard = [collect(s, T.CLOCK, T.CLOCK.key()) for s in strangers]
    time.sleep(2.0)  # their links would be up by now
    now = latest(ticks)
    loss = CanLoss(at_s=0.0, duration_s=60.0, rate=1.0, robot=2)
    for s in strangers:
        for key, payload in _forgeries(now):
            s.put(key, payload)
        s.put(T.FAULTS.key(), T.FAULTS.encode(m.FaultCommand(loss)))
    _unmoved(truth, status, before)
    assert [q.empty() for q in heard] == [True, True], "a stranger heard the clock"
    assert latest(status).counters.mesh_rejected == {}  # nothing even reached the agent


def test_a_credentialed_agent_cannot_publish_as_another(disarmed, attacker):
    """Done when: robot 1's credentials do not let it speak for robot 2 (its set-points,
    its fixes, its acks), nor hear what is not robot 1's (the truth)."""
    ep = disarmed
    observer = attacker(ep)
    truth, status = _robot2(observer)
    on_bus = collect(observer, T.CAN_FC, T.CAN_FC.key(2))
    robot1 = attacker(ep, "agent-1")
    its_truth = collect(robot1, T.TRUTH, T.TRUTH.wildcard())
    ticks = collect(observer, T.CLOCK, T.CLOCK.key())
    before = (latest(truth), latest(status, 60.0))
    for key, payload in _forgeries(latest(ticks)):
        robot1.put(key, payload)
    robot1.put(T.CLOCK_ACK.key(2), T.CLOCK_ACK.encode(m.ClockAck(2, 10**6, 2**40, 0)))
    _unmoved(truth, status, before)
    senders = set()
    while not on_bus.empty():
        senders.update(f.sender for f in on_bus.get().frames)
    assert 7 not in senders, "robot 1's set-points for robot 2 got in"
    assert its_truth.empty(), "an agent was sent the truth"
