"""The agent's modem tasks: what arrived by a tick reaches the brain on that tick, the brain
decodes each frame once and its refusals are the status's, frames that come while the
brain is not running are dropped and counted, and in lockstep modem_rx waits for the
acoustic emulator."""

from __future__ import annotations

import threading
import time

import can
import pytest
import zenoh
from helpers import SCENARIOS

from firmware_py.agent import Agent
from firmware_py.config import from_scenario
from protocol import messages as m
from protocol import topics as T
from protocol.acoustic import FrameKeys, Stage, Status, StatusFlag, encode
from protocol.mission_key import default_key
from protocol.scenario import load_scenario
from protocol.transport.zenoh_config import make_config

KEY = default_key()


@pytest.fixture
def make_agent():
    made = []

    def make(**kw) -> Agent:
        session = zenoh.open(make_config(connect=[], listen=[]))
        bus = can.Bus(interface="virtual", channel=f"modem-test-{len(made)}")
        agent = Agent(from_scenario(load_scenario(SCENARIOS / "paper.toml"), 1, KEY), session,
                      bus, None, **kw)  # fmt: skip
        made.append((agent, bus, session))
        return agent

    yield make
    for agent, bus, session in made:
        agent.close()
        bus.shutdown()
        session.close()


def frames() -> list[bytes]:
    good = FrameKeys(KEY).encode(Status(2, 1, (1.0, 2.0, 3.0), Stage.CRUISE, StatusFlag(0)), 0.0)
    forged = encode(Status(2, 2, (1.0, 2.0, 3.0), Stage.CRUISE, StatusFlag(0)), bytes(32))
    corrupted = bytes([good[0] ^ 0x01]) + good[1:]
    return [good, forged, corrupted, b"\x00"]


def test_the_modem_tasks_sit_around_the_stage_on_its_grid(make_agent):
    tasks = {t.name: (i, t.rate_hz) for i, t in enumerate(make_agent().scheduler.tasks)}
    assert tasks["modem_rx"][0] < tasks["stage"][0] < tasks["modem_tx"][0]
    assert tasks["modem_rx"][1] == tasks["stage"][1] == tasks["modem_tx"][1]


def test_frames_of_a_tick_reach_the_brain_on_it_and_its_rejects_are_the_status(make_agent):
    agent = make_agent(autostart=True)
    for frame in frames():
        agent.mesh.rx.append(m.AcousticRx(0.0, 1, frame))
    agent.scheduler.start(0.0)
    agent.scheduler.run_due(0.0)  # one tick: every task runs once
    modem = agent.counters().modem
    assert (modem.received, modem.frames_in, modem.dropped_idle) == (4, 4, 0)
    assert modem.rejects == {"auth": 1, "crc": 1, "short": 1}  # the good one was taken
    assert not agent.inbox and not agent.outbox
    assert modem.sent == modem.frames_out == agent.mesh.modem_frames  # sent on this tick too


def test_frames_that_come_while_the_brain_is_not_running_are_dropped_and_counted(make_agent):
    agent = make_agent()  # disarmed, idle
    for frame in frames():
        agent.mesh.rx.append(m.AcousticRx(0.0, 1, frame))
    agent.scheduler.start(0.0)
    agent.scheduler.run_due(0.0)
    modem = agent.counters().modem
    assert (modem.received, modem.dropped_idle, modem.frames_in) == (4, 4, 0)
    assert not agent.inbox and not agent.mesh.rx


def test_in_lockstep_modem_rx_waits_for_the_emulator_to_deliver_through_the_tick(make_agent):
    agent = make_agent(autostart=True)
    agent.clock.lockstep = True
    agent.mesh.rx_through = 0.8  # the emulator has delivered through an earlier tick
    good = frames()[0]

    def deliver() -> None:
        agent.mesh.rx.append(m.AcousticRx(1.0, 1, good))
        agent.mesh.rx_through = 1.0

    timer = threading.Timer(0.2, deliver)
    timer.start()
    agent._modem_rx(1.0)
    timer.join()
    assert agent.inbox == [good]


def test_a_lockstep_ack_names_the_tick_at_which_modem_rx_next_runs(make_agent):
    agent = make_agent()
    acks: list[m.ClockAck] = []
    sub = T.CLOCK_ACK.subscribe(agent.mesh.session, acks.append, robot_id=1)
    dt, ran = 0.02, []
    for tick in (0, 3, 9, 10, 11):
        agent.clock.on_tick(m.Clock(tick, tick * dt, dt, "lockstep", 1.0), time.monotonic())
        if tick == 0:
            agent.scheduler.start(0.0, 0.0, dt)
        before = agent.modem_rx_task.runs
        agent.scheduler.run_due(agent.clock.t)
        ran += [tick] * (agent.modem_rx_task.runs - before)
        agent._ack()
    deadline = time.monotonic() + 5.0
    while len(acks) < 5 and time.monotonic() < deadline:
        time.sleep(0.01)
    sub.undeclare()
    assert ran == [0, 10]  # 5 Hz on 50 Hz ticks
    assert [(a.tick, a.modem_read_tick) for a in acks] == [
        (0, 10),
        (3, 10),
        (9, 10),
        (10, 20),
        (11, 20),
    ]
