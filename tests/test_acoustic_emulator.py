"""The acoustic emulator in-process, on a Zenoh session of its own."""

from __future__ import annotations

import zenoh
from conftest import ONE_ROBOT

from protocol import messages as m
from protocol.scenario import parse_scenario
from protocol.zenoh_config import make_config
from sim_bridge.acoustic.channel import AcousticChannel
from sim_bridge.acoustic.emulator import AcousticEmulator


def test_frames_that_never_come_are_written_off_after_one_wait():
    sc = parse_scenario(ONE_ROBOT, "one.toml")
    with zenoh.open(make_config(connect=[], listen=["tcp/127.0.0.1:0"])) as session:
        emu = AcousticEmulator(sc, session, AcousticChannel.from_scenario(sc, 1), wait_s=0.05)
        # the agent says it has sent 3 frames, sent before the emulator subscribed
        emu._on_ack(m.ClockAck(1, 1, 0, 3))
        emu.advance(0.02, 0.02, lockstep=True)
        emu.advance(0.04, 0.02, lockstep=True)
        emu.advance(0.06, 0.02, lockstep=True)
    assert emu.counters["lockstep_tx_timeouts"] == 1  # not one per tick from then on
    assert emu.counters["lockstep_tx_written_off"] == 3
