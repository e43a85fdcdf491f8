"""The agent's modem task: only frames that decode with the mission key reach the brain,
and the rest are counted by reason."""

from __future__ import annotations

import can
import zenoh
from helpers import SCENARIOS

from firmware_py.agent import Agent
from firmware_py.config import from_scenario
from protocol import messages as m
from protocol.acoustic import Stage, Status, StatusFlag, encode
from protocol.mission_key import default_key
from protocol.scenario import load_scenario
from protocol.transport.zenoh_config import make_config


def test_modem_passes_good_frames_and_counts_rejects_by_reason():
    key = default_key()
    sc = load_scenario(SCENARIOS / "paper.toml")
    session = zenoh.open(make_config(connect=[], listen=[]))
    bus = can.Bus(interface="virtual", channel="modem-test")
    agent = Agent(from_scenario(sc, 1, key), session, bus, None)
    try:
        good = encode(Status(2, 1, (1.0, 2.0, 3.0), Stage.CRUISE, StatusFlag(0)), key)
        forged = encode(Status(2, 2, (1.0, 2.0, 3.0), Stage.CRUISE, StatusFlag(0)), bytes(32))
        corrupted = bytes([good[0] ^ 0x01]) + good[1:]
        for frame in (good, forged, corrupted, b"\x00"):
            agent.mesh.rx.append(m.AcousticRx(1.0, 1, frame))
        agent.outbox.append(good)
        agent._modem(1.0)
        assert agent.inbox == [good]
        assert dict(agent.modem_rejects) == {"auth": 1, "crc": 1, "short": 1}
        assert agent.mesh.modem_frames == 1 and not agent.outbox
    finally:
        agent.close()
        bus.shutdown()
        session.close()
