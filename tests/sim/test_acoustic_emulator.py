"""The acoustic emulator in-process, on a Zenoh session of its own."""

from __future__ import annotations

import time

import pytest
import zenoh
from helpers import ONE_ROBOT, small_scenario

from protocol import messages as m
from protocol import topics as T
from protocol.acoustic import Stage, Status, StatusFlag, encode
from protocol.mission_key import default_key
from protocol.scenario import parse_scenario
from protocol.transport.zenoh_config import make_config
from sim_bridge.acoustic.channel import AcousticChannel, Delivery
from sim_bridge.acoustic.emulator import MODEM_READ_LEAD_TICKS, AcousticEmulator
from sim_bridge.acoustic.profiles import profile_for
from sim_bridge.world.water import sound_speed_mackenzie

TWO_APART = small_scenario(
    "[[robots]]\nid = 1\nposition_m = [10.0, 50.0, 20.0]\n\n"
    "[[robots]]\nid = 2\nposition_m = [90.0, 50.0, 20.0]\n",
    extra='\n[acoustic]\nprofile = "s2c"\nmac = "aloha"\n',  # a frame goes at once
)


def test_frames_that_never_come_are_written_off_after_one_wait():
    sc = parse_scenario(ONE_ROBOT, "one.toml")
    with zenoh.open(make_config(connect=[], listen=["tcp/127.0.0.1:0"])) as session:
        emu = AcousticEmulator(sc, session, AcousticChannel.from_scenario(sc, 1), wait_s=0.05)
        # the agent says it has sent 3 frames, sent before the emulator subscribed
        emu._on_ack(m.ClockAck(1, 1, 0, 3))
        emu.advance(0.02, lockstep=True)
        emu.advance(0.04, lockstep=True)
        emu.advance(0.06, lockstep=True)
    assert emu.counters["lockstep_tx_timeouts"] == 1  # not one per tick from then on
    assert emu.counters["lockstep_tx_written_off"] == 3


def test_in_real_time_a_frame_handed_over_early_starts_at_its_own_time():
    # the emulator wakes on ticks and timeouts: one that comes 13 ms late must not move
    # the frame's start (and so its arrival) by 13 ms
    sc = parse_scenario(TWO_APART, "two.toml")
    frame = encode(Status(1, 7, (10.0, 50.0, 20.0), Stage.CRUISE, StatusFlag.ARMED), default_key())
    with zenoh.open(make_config(connect=[], listen=["tcp/127.0.0.1:0"])) as session:
        emu = AcousticEmulator(sc, session, AcousticChannel.from_scenario(sc, 1))
        got: list[Delivery] = []
        emu._deliver = got.append  # type: ignore[method-assign]
        emu._on_tx(m.AcousticTx(1.0, 1, frame))
        emu.advance(0.99, lockstep=False)
        emu.advance(1.013, lockstep=False)
        emu.advance(10.0, lockstep=False)
    (d,) = got
    assert d.t_sent == 1.0
    c = sound_speed_mackenzie(15.0, 35.0, 50.0)  # the paper's water, at half its depth
    airtime = profile_for(sc.acoustic).airtime_s(len(frame))
    assert d.t == pytest.approx(1.0 + 80.0 / c + airtime, abs=1e-6)


def test_in_lockstep_a_robot_is_marked_first_then_only_from_the_read_its_ack_names():
    sc = parse_scenario(TWO_APART, "two.toml")
    with zenoh.open(make_config(connect=[], listen=["tcp/127.0.0.1:0"])) as session:
        marks: dict[int, list[float]] = {1: [], 2: []}

        def mark(rx: m.AcousticRx) -> None:
            marks[rx.dst].append(round(rx.t, 6))

        subs = [T.ACOUSTIC_RX.subscribe(session, mark, robot_id=i) for i in (1, 2)]
        emu = AcousticEmulator(sc, session, AcousticChannel.from_scenario(sc, 1), wait_s=0.05)
        dt = 0.02
        emu._on_ack(m.ClockAck(1, 0, 0, 0, 10))  # both have done tick 0
        emu._on_ack(m.ClockAck(2, 0))
        for tick in range(1, 14):
            emu.advance(tick * dt, lockstep=True, tick=tick)
            # robot 1 reads at ticks 10 and 20; robot 2 acks as before the field (0: every tick)
            read = 10 if tick < 10 else 20
            if tick == 12:
                read = tick + MODEM_READ_LEAD_TICKS + 1  # no agent's: refused, marked again
            emu._on_ack(m.ClockAck(1, tick, 0, 0, read))
            emu._on_ack(m.ClockAck(2, tick))
        deadline = time.monotonic() + 5.0
        while len(marks[1]) + len(marks[2]) < 16 and time.monotonic() < deadline:
            time.sleep(0.01)
        for s in subs:
            s.undeclare()
    assert marks[1] == [0.02, 0.2, 0.26]  # unmarked at first, then ticks 10 and 13
    assert marks[2] == [round(k * dt, 6) for k in range(1, 14)]
    assert emu.counters["modem_read_tick_refused"] == 1
    assert emu.counters["lockstep_tx_timeouts"] == 0
