"""The stall failsafe: a watchdog outside the agent's loop trips it when the loop takes no
tick for ``stall_timeout_s`` wall seconds, disables the thrusters itself (the loop is
blocked), reports it like any rule, and clears when the loop runs again; a lockstep sim
that repeats its tick while it waits for another agent is not a stall, nor is one silent
between ticks."""

from __future__ import annotations

import dataclasses
import threading
import time

import can
import pytest
import zenoh
from helpers import SCENARIOS

from firmware_py.agent import Agent
from firmware_py.config import from_scenario
from firmware_py.failsafe import Action
from protocol import mavlink as mp
from protocol import messages as m
from protocol import thrusters
from protocol.mission_key import default_key
from protocol.scenario import FailsafeTimeouts, load_scenario
from protocol.transport.zenoh_config import make_config

TIMEOUT_S = 0.5  # shorter than the default, to keep the test short
DT = 0.02


class TextsOnly:
    """A MAVLink link that keeps the STATUSTEXTs and hears no commands."""

    last_gcs_heartbeat = None

    def __init__(self) -> None:
        self.texts: list[str] = []

    def text(self, st: mp.StatusText) -> None:
        self.texts.append(st.text)

    def counts(self) -> m.MavlinkCounts:
        return m.MavlinkCounts()

    def __getattr__(self, name):  # the rest of the telemetry goes nowhere, no command comes
        return lambda *args: None


@pytest.fixture
def agent_on_bus(request):
    channel = f"stall-{request.node.name}"
    cfg = from_scenario(load_scenario(SCENARIOS / "paper.toml"), 1, default_key())
    cfg = dataclasses.replace(cfg, failsafe=FailsafeTimeouts(stall_timeout_s=TIMEOUT_S))
    session = zenoh.open(make_config(connect=[], listen=[]))
    bus = can.Bus(interface="virtual", channel=channel)
    esc = can.Bus(interface="virtual", channel=channel)  # the other end: what the ESCs hear
    agent = Agent(cfg, session, bus, TextsOnly())  # type: ignore[arg-type]
    stop = threading.Event()
    loop = threading.Thread(target=agent.run, args=(stop,))
    loop.start()
    yield agent, esc
    stop.set()
    loop.join(5)
    agent.close()
    esc.shutdown()
    bus.shutdown()
    session.close()


def feed_ticks(agent: Agent, stop: threading.Event, mode: str = "realtime") -> threading.Thread:
    """The sim's clock at 50 Hz; in lockstep it repeats tick 0 (it waits for another agent)."""

    def feed() -> None:
        k = 0
        while not stop.is_set():
            agent.mesh.ticks.put((time.monotonic(), m.Readings(m.Clock(k, k * DT, DT, mode, 1.0))))
            k += mode != "lockstep"
            stop.wait(DT if mode != "lockstep" else 0.2)

    th = threading.Thread(target=feed, daemon=True)
    th.start()
    return th


def wait_until(pred, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


def drain(bus: can.BusABC) -> list[thrusters.ThrusterSetpoint]:
    out = []
    while (frame := bus.recv(timeout=0.0)) is not None:
        rec = thrusters.decode(frame)
        if isinstance(rec, thrusters.ThrusterSetpoint):
            out.append(rec)
    return out


def block_fast_loop(agent: Agent) -> tuple[threading.Event, threading.Event]:
    """The fast loop blocks in its next run once ``blocked`` is set, until ``release`` is."""
    blocked, release = threading.Event(), threading.Event()
    fast = agent.fast_task.run

    def fast_that_blocks(t: float) -> None:
        if blocked.is_set():
            release.wait()
        fast(t)

    agent.fast_task.run = fast_that_blocks
    return blocked, release


def test_a_blocked_fast_loop_trips_stall_disables_the_thrusters_and_clears(agent_on_bus):
    agent, esc = agent_on_bus
    agent.armed = True  # flying: the watchdog's frames are the ones that disable the jets
    blocked, release = block_fast_loop(agent)
    ticking = threading.Event()
    feed_ticks(agent, ticking)
    try:
        assert wait_until(lambda: agent.fast_task.runs > 10, 10)
        assert agent.tripped.stall == 0
        blocked.set()
        since = time.monotonic()
        drain(esc)
        assert wait_until(lambda: agent.tripped.stall == 1, 5), "the stall did not trip"
        assert time.monotonic() - since >= TIMEOUT_S - 0.05  # not before its timeout
        assert agent.failsafes.action is Action.STOP
        time.sleep(0.3)
        sent = drain(esc)  # the loop is blocked: these are the watchdog's
        assert sent and not any(sp.enable for sp in sent)
        assert agent.stall_watchdog >= 2 and agent.tripped.stall == 1  # tripped once
        release.set()
        assert wait_until(lambda: agent.cleared.stall == 1, 5), "the stall did not clear"
        assert agent.failsafes.action is Action.NONE
        assert wait_until(lambda: "failsafe stall cleared" in agent.mav.texts, 5)
        texts = [t for t in agent.mav.texts if "stall" in t]
        assert texts == ["failsafe stall", "failsafe stall cleared"]
        counters = agent.counters()
        assert (counters.failsafe_tripped.stall, counters.failsafe_cleared.stall) == (1, 1)
    finally:
        release.set()
        ticking.set()


def test_a_lockstep_sim_repeating_its_tick_is_not_a_stall(agent_on_bus):
    agent, _ = agent_on_bus
    ticking = threading.Event()
    feed_ticks(agent, ticking, mode="lockstep")
    try:
        assert wait_until(lambda: agent.fast_task.runs >= 1, 10)
        time.sleep(3 * TIMEOUT_S)  # the tick stands still far longer than the timeout
        assert agent.tripped.stall == 0 and agent.stall_watchdog == 0
    finally:
        ticking.set()


def test_in_lockstep_a_silent_sim_is_not_a_stall_but_a_stuck_tick_is(agent_on_bus):
    # The world waits for the agent in lockstep: a sim that sends nothing between two
    # ticks (starved on a loaded machine) must not stop the jets; a loop stuck in a tick must.
    agent, _ = agent_on_bus
    blocked, release = block_fast_loop(agent)
    try:
        agent.mesh.ticks.put((time.monotonic(), m.Readings(m.Clock(0, 0.0, DT, "lockstep", 1.0))))
        assert wait_until(lambda: agent.fast_task.runs == 1, 10)
        time.sleep(3 * TIMEOUT_S)  # no tick, no repeat
        assert agent.tripped.stall == 0 and agent.stall_watchdog == 0
        blocked.set()
        agent.mesh.ticks.put((time.monotonic(), m.Readings(m.Clock(1, DT, DT, "lockstep", 1.0))))
        assert wait_until(lambda: agent.tripped.stall == 1, 5), "the stuck tick did not trip"
    finally:
        release.set()
