"""The acoustic channel model: timing, range tiers, collisions, half duplex, the link
budget, queues, MAC and the outcome accounting (sim_bridge/acoustic)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from helpers import SCENARIOS

from protocol.acoustic import Status, encode
from protocol.acoustic.messages import Stage, StatusFlag
from protocol.mission_key import default_key
from protocol.scenario import ACOUSTIC_FAULTS, load_scenario
from protocol.scenario.schema import Acoustic, World
from sim_bridge.acoustic import (
    OUTCOMES,
    PROFILES,
    AcousticChannel,
    Impairment,
    QueueRule,
    TxQueue,
    frame_type,
    profile_for,
)
from sim_bridge.acoustic.link_budget import (
    Environment,
    band_noise_db,
    bit_error_rate,
    frame_error_rate,
    francois_garrison_db_per_km,
    noise_psd_db,
    thorp_db_per_km,
)
from sim_bridge.acoustic.queues import (
    AWARD,
    BID,
    DEFAULT_RULES,
    LOCKED,
    NOTICE,
    SHARE,
    STATUS,
    STATUS_SHARE,
)
from sim_bridge.world.water import sound_speed_mackenzie

WORLD = World(size_m=(1000.0, 1000.0, 100.0))
# the physics tests send at once: ALOHA, not the profiles' own TDMA
RATE0 = dataclasses.replace(PROFILES["micromodem-rate0"], mac="aloha")
MICRON = dataclasses.replace(PROFILES["micron"], mac="aloha")


def frame(kind: int, tag: int = 0, n: int = 15) -> bytes:
    """A frame of n bytes whose first byte says version 1 and this type; tag in byte 1."""
    return bytes([(1 << 5) | (kind << 1), tag & 0xFF]) + bytes(n - 2)


def channel(profile=RATE0, positions=None, seed=0, **kw) -> AcousticChannel:
    positions = positions or {1: (0.0, 0.0, 10.0), 2: (1200.0, 0.0, 10.0)}
    return AcousticChannel(list(positions), profile, WORLD, seed, positions=positions, **kw)


def drain(ch: AcousticChannel, t: float = 1e6) -> list:
    return ch.deliveries(t)


def test_frame_type_reads_the_header_of_real_frames():
    f = encode(Status(3, 9, (1.0, 2.0, 3.0), Stage(0), StatusFlag(0)), default_key())
    assert frame_type(f) == STATUS
    assert frame_type(b"") == 0
    assert frame_type(frame(LOCKED)) == LOCKED


def test_delivery_time_is_range_over_c_plus_airtime():
    ch = channel()
    ch.send(5.0, 1, frame(STATUS))
    c = sound_speed_mackenzie(15.0, 35.0, 50.0)
    assert ch.sound_speed_m_s == pytest.approx(c)
    due = 5.0 + 1200.0 / c + RATE0.airtime_s(15)
    assert ch.receive(due - 2e-3) == {}
    [d] = drain(ch)
    assert abs(d.t - due) < 1e-3
    assert (d.src, d.dst, d.t_sent) == (1, 2, 5.0)
    assert d.snr_db > ch.budget.snr_db(RATE0.comm_range_m)


def test_32_bytes_at_80_bps_take_3_2_s_plus_preamble():
    assert RATE0.airtime_s(32) == pytest.approx(3.2 + RATE0.preamble_s)
    ch = channel()
    ch.send(0.0, 1, frame(LOCKED, 1, 32))
    ch.send(0.0, 1, frame(LOCKED, 2, 32))  # waits for the modem
    a, b = drain(ch)
    assert b.t_sent - a.t_sent == pytest.approx(3.2 + RATE0.preamble_s)
    assert b.t - a.t == pytest.approx(3.2 + RATE0.preamble_s)


def test_sound_speed_given_or_from_the_profile_override():
    assert channel(sound_speed_m_s=1500.0).sound_speed_m_s == 1500.0
    p = profile_for(Acoustic(profile="micromodem-rate0", sound_speed_m_s=1480.0, mac="aloha"))
    assert channel(p).sound_speed_m_s == 1480.0


def test_ideal_delivers_everything_with_propagation_delay_only():
    pos = {i: (100.0 * i, 50.0 * i, 5.0 * i) for i in range(1, 6)}
    ch = channel(PROFILES["ideal"], pos)
    for k in range(40):  # many frames of every type at the same instants
        for i in pos:
            ch.send(float(k // 10), i, frame(1 + k % 6, k))
    out = drain(ch)
    assert len(out) == 40 * 5 * 4
    assert ch.totals() == {"delivered": 40 * 5 * 4}
    for d in out:
        dist = math.dist(pos[d.src], pos[d.dst])
        assert d.t == pytest.approx(d.t_sent + dist / ch.sound_speed_m_s, abs=1e-9)


def test_range_tiers_out_of_range_beyond_comm_range():
    p = MICRON
    pos = {1: (0.0, 0.0, 0.0), 2: (550.0, 0.0, 0.0), 3: (700.0, 0.0, 0.0), 4: (0.0, 900.0, 0.0)}
    ch = channel(p, pos)
    ch.send(0.0, 1, frame(STATUS))
    assert drain(ch) == []
    s = ch.stats()
    assert s[(1, 2)] == s[(1, 3)] == s[(1, 4)] == {"out_of_range": 1}


def test_overlapping_frames_collide_where_both_are_heard():
    # A and B send together; C hears both (collision), D hears only A (delivered).
    pos = {1: (0.0, 0.0, 0.0), 2: (600.0, 0.0, 0.0), 3: (300.0, 0.0, 0.0), 4: (-200.0, 0.0, 0.0)}
    ch = channel(MICRON, pos)
    assert ch.budget.per(300.0, 8 * 15) < 1e-5
    assert math.dist(pos[4], pos[2]) > MICRON.interference_range_m
    ch.send(0.0, 1, frame(STATUS, 1))
    ch.send(0.0, 2, frame(STATUS, 2))
    out = drain(ch)
    assert [(d.src, d.dst) for d in out] == [(1, 4)]
    s = ch.stats()
    assert s[(1, 3)] == s[(2, 3)] == {"collision": 1}
    assert s[(1, 2)] == s[(2, 1)] == s[(2, 4)] == {"out_of_range": 1}


def test_an_interferer_beyond_detection_range_still_collides():
    # B is 700 m from C: past detection (625 m) but inside interference (750 m).
    pos = {1: (0.0, 0.0, 0.0), 2: (1000.0, 0.0, 0.0), 3: (300.0, 0.0, 0.0)}
    ch = channel(MICRON, pos)
    ch.send(0.0, 1, frame(STATUS, 1))
    ch.send(1.0, 2, frame(STATUS, 2))
    drain(ch)
    assert ch.stats()[(1, 3)] == {"collision": 1}
    assert ch.stats()[(2, 3)] == {"out_of_range": 1}


def test_frames_that_do_not_overlap_do_not_collide():
    pos = {1: (0.0, 0.0, 0.0), 2: (600.0, 0.0, 0.0), 3: (300.0, 0.0, 0.0)}
    ch = channel(MICRON, pos)
    ch.send(0.0, 1, frame(STATUS, 1))
    ch.send(MICRON.airtime_s(15) + 0.01, 2, frame(STATUS, 2))  # equal delays to C
    drain(ch)
    assert ch.stats()[(1, 3)] == ch.stats()[(2, 3)] == {"delivered": 1}


def test_half_duplex_a_transmitting_receiver_loses_the_frame():
    ch = channel()  # 1200 m apart, ~0.8 s of flight, 2 s of airtime
    ch.send(0.0, 1, frame(STATUS, 1))
    ch.send(1.0, 2, frame(STATUS, 2))  # 2 starts while 1's frame arrives at it
    assert drain(ch) == []
    s = ch.stats()
    assert s[(1, 2)] == {"half_duplex": 1}  # 2 began transmitting during the reception
    assert s[(2, 1)] == {"half_duplex": 1}  # 2's frame reached 1 while 1 was transmitting
    full = channel(dataclasses.replace(RATE0, half_duplex=False))
    full.send(0.0, 1, frame(STATUS, 1))
    full.send(1.0, 2, frame(STATUS, 2))
    assert len(drain(full)) == 2


@pytest.mark.parametrize("name", ["micron", "micromodem-rate0", "nanomodem"])
def test_per_rises_with_range_and_matches_the_link_budget(name):
    p = dataclasses.replace(PROFILES[name], mac="aloha")
    n, size, rates = 3000, 24, []
    for frac in (0.85, 0.93, 1.0):
        d = frac * p.comm_range_m
        ch = channel(p, {1: (0.0, 0.0, 50.0), 2: (d, 0.0, 50.0)}, seed=int(100 * frac))
        step = p.airtime_s(size) + 1.0
        for k in range(n):
            ch.send(k * step, 1, frame(LOCKED, k, size))
        drain(ch)
        lost = ch.stats()[(1, 2)].get("per_loss", 0)
        assert sum(ch.stats()[(1, 2)].values()) == n
        want = ch.budget.per(d, 8 * size)
        sigma = math.sqrt(want * (1 - want) / n)
        assert abs(lost / n - want) <= 4 * sigma + 1e-3, (frac, lost / n, want)
        rates.append(lost / n)
    assert rates[0] < rates[1] < rates[2]


def test_outcomes_add_up_to_frames_times_receivers():
    rng = np.random.default_rng(3)
    p = dataclasses.replace(MICRON, loss=0.1)
    ids = list(range(1, 7))
    # pairs in reach, in the PER waterfall (460-500 m), heard only, and out of reach
    xyz = np.array([[0, 0], [480, 0], [0, 470], [300, 300], [700, 250], [100, 700.0]])
    xyz = np.column_stack([xyz, np.full(6, 10.0)])
    pos = {i: tuple(q) for i, q in zip(ids, xyz.tolist(), strict=True)}
    faults = [
        Impairment("loss", 100.0, 200.0, robot=2, rate=0.5),
        Impairment("partition", 300.0, 100.0, groups=((1, 2), (3, 4))),
        Impairment("burst", 0.0, 1000.0, p_gb=0.1, p_bg=0.3),
        Impairment("duplicate", 500.0, 100.0, rate=0.5),
    ]
    ch = AcousticChannel(ids, p, WORLD, 7, positions=pos, faults=faults)
    sends = dict.fromkeys(ids, 0)
    t = 0.0
    for k in range(3000):
        t += float(rng.exponential(2.0))
        if k % 50 == 0:
            xyz[:, :2] += rng.normal(0, 5, (6, 2))
            ch.set_positions(t, {i: tuple(q) for i, q in zip(ids, xyz.tolist(), strict=True)})
        size = 40 if k % 97 == 0 else int(rng.integers(13, 25))  # some too long
        src = int(rng.choice(ids))
        sends[src] += 1
        ch.send(t, src, frame(int(rng.integers(1, 7)), k, size))
        if k % 7 == 0:
            ch.receive(t)
    drain(ch)
    totals = ch.totals()
    assert set(totals) <= set(OUTCOMES)
    assert sum(totals.values()) == ch.sent * 5
    for i in ids:
        assert sum(sum(ch.outcomes[(i, j)].values()) for j in ids if j != i) == sends[i] * 5
    for name in OUTCOMES:  # the run exercises every outcome
        assert totals[name] > 0, name
    assert ch.lost == sum(totals.values()) - totals["delivered"]
    assert ch.delivered == totals["delivered"] + sum(e["duplicated"] for e in ch.events.values())


def test_same_seed_same_outcome():
    def run(seed):
        pos = {i: (150.0 * i, 0.0, 10.0) for i in range(1, 5)}
        ch = channel(dataclasses.replace(RATE0, loss=0.2), pos, seed)
        for k in range(200):
            ch.send(k * 3.0, 1 + k % 4, frame(1 + k % 6, k))
        return [(d.t, d.src, d.dst, d.frame) for d in drain(ch)], ch.stats()

    assert run(5) == run(5)
    assert run(5) != run(6)


def test_queue_sends_by_priority():
    ch = channel()
    ch.send(0.0, 1, frame(STATUS, 0))  # on the air at once
    for kind in (STATUS, SHARE, BID, NOTICE, AWARD, LOCKED, STATUS_SHARE):
        ch.send(0.1, 1, frame(kind, 10 + kind))
    kinds = [frame_type(d.frame) for d in drain(ch)]
    assert kinds == [STATUS, LOCKED, AWARD, NOTICE, BID, SHARE, STATUS_SHARE]  # ties: first in
    assert ch.stats()[(1, 2)]["expired"] == 1  # the queued STATUS outlived its 10 s


def test_priority_override_and_fifo_within_a_type():
    q = TxQueue()
    q.push(0.0, frame(BID, 1))
    q.push(0.0, frame(BID, 2))
    q.push(0.0, frame(STATUS, 3), priority=9)
    assert [q.pop().frame[1] for _ in range(3)] == [3, 1, 2]
    assert q.pop() is None and len(q) == 0


def test_ttl_expiry_while_queued():
    rules = dict(DEFAULT_RULES)
    rules[BID] = QueueRule(priority=3, ttl_s=1.0, max_len=4)
    ch = channel(rules=rules)
    ch.send(0.0, 1, frame(LOCKED, 1))  # 2 s on the air
    ch.send(0.1, 1, frame(BID, 2))  # expires at 1.1 s, before the modem is free
    ch.send(0.2, 1, frame(BID, 3), ttl_s=math.inf)  # this one never expires
    out = drain(ch)
    assert [d.frame[1] for d in out] == [1, 3]
    assert ch.stats()[(1, 2)] == {"delivered": 2, "expired": 1}


def test_overflow_drops_the_oldest_when_newest_first_else_the_newest():
    ch = channel()
    ch.send(0.0, 1, frame(LOCKED, 0))
    for k in range(1, 4):  # STATUS: one slot, newest first
        ch.send(0.1, 1, frame(STATUS, k))
    for k in range(10, 16):  # BID: four slots, oldest first: 14 and 15 are refused
        ch.send(0.2, 1, frame(BID, k))
    tags = [d.frame[1] for d in drain(ch)]
    assert tags == [0, 10, 11, 12, 13, 3]
    assert ch.stats()[(1, 2)]["queue_overflow"] == 4


def test_too_long_frames_are_refused_once_per_receiver():
    pos = {1: (0.0, 0.0, 0.0), 2: (10.0, 0.0, 0.0), 3: (20.0, 0.0, 0.0)}
    ch = channel(RATE0, pos)
    ch.send(0.0, 1, frame(SHARE, 0, RATE0.frame_bytes + 1))
    assert drain(ch) == []
    assert ch.totals() == {"too_long": 2}
    assert ch.sent == 1 and ch.bytes_sent[1] == 33 and ch.transmitted[1] == 0


def _busy_swarm(mac: str, seed: int) -> AcousticChannel:
    rng = np.random.default_rng(seed)
    pos = {i: (float(x), float(y), 20.0) for i, (x, y) in enumerate(rng.uniform(0, 400, (4, 2)), 1)}
    ch = channel(dataclasses.replace(RATE0, mac=mac), pos, seed)
    t = 0.0
    for k in range(400):
        t += float(rng.exponential(1.5))
        ch.send(t, int(rng.integers(1, 5)), frame(LOCKED, k))
        ch.receive(t)
    drain(ch)
    return ch


def test_tdma_keeps_robots_that_keep_their_slots_collision_free():
    ch = _busy_swarm("tdma", 1)
    totals = ch.totals()
    assert totals["collision"] == totals["half_duplex"] == 0
    assert totals["delivered"] == 3 * sum(ch.transmitted.values()) > 0
    aloha = _busy_swarm("aloha", 1).totals()  # the same load without slots
    assert aloha["collision"] + aloha["half_duplex"] > 0


def test_tdma_transmissions_start_inside_their_own_slot():
    pos = {i: (100.0 * i, 0.0, 10.0) for i in range(1, 4)}
    ch = channel(dataclasses.replace(RATE0, mac="tdma"), pos)
    for k in range(30):
        ch.send(k * 3.1, 1 + k % 3, frame(LOCKED, k))
    out = drain(ch)
    assert len(out) == 60
    slot = ch.slot_s
    for d in out:
        phase = d.t_sent - math.floor(d.t_sent / (3 * slot) + 1e-9) * 3 * slot
        index = ch.ids.index(d.src)
        assert index * slot - 1e-9 <= phase
        assert phase + RATE0.airtime_s(15) + ch.max_propagation_s <= (index + 1) * slot + 1e-9


def test_csma_waits_for_a_heard_frame_to_end():
    ch = channel(dataclasses.replace(RATE0, mac="csma"))
    ch.send(0.0, 1, frame(STATUS, 1))
    arrival_end = 1200.0 / ch.sound_speed_m_s + RATE0.airtime_s(15)
    ch.send(1.0, 2, frame(STATUS, 2))  # 2 hears 1's frame and defers
    out = drain(ch)
    assert ch.stats()[(1, 2)] == {"delivered": 1}
    [back] = [d for d in out if d.src == 2]
    assert back.t_sent >= arrival_end


def test_positions_are_needed_and_time_only_goes_forward():
    ch = AcousticChannel([1, 2], RATE0, WORLD)
    with pytest.raises(ValueError, match="no position for robot 1"):
        ch.send(0.0, 1, frame(STATUS))
    ch = channel()
    ch.receive(10.0)
    with pytest.raises(ValueError, match="time went back"):
        ch.send(9.0, 1, frame(STATUS))


def test_moving_robots_use_positions_from_the_time_they_were_set():
    ch = channel()
    ch.set_positions(10.0, {2: (300.0, 0.0, 10.0)})
    ch.send(10.0, 1, frame(STATUS))
    [d] = drain(ch)
    assert d.t == pytest.approx(10.0 + 300.0 / ch.sound_speed_m_s + RATE0.airtime_s(15))


def test_simple_channel_counters_and_stats_message():
    ch = channel()
    ch.send(0.0, 1, frame(STATUS, 1))
    ch.send(0.0, 2, frame(SHARE, 2, 19))
    assert ch.receive(100.0) == {}  # both were transmitting: half duplex both ways
    ch.send(200.0, 1, frame(STATUS, 3))
    assert ch.receive(300.0) == {2: [frame(STATUS, 3)]}
    assert (ch.sent, ch.delivered, ch.lost) == (3, 1, 2)
    assert ch.bytes_sent == {1: 30, 2: 19}
    msg = ch.acoustic_stats(300.0)
    assert {(lc.src, lc.dst): lc.outcomes for lc in msg.links} == ch.stats()
    assert ch.next_time() == math.inf


def test_from_scenario_takes_profile_water_faults_and_start_positions():
    sc = load_scenario(SCENARIOS / "paper-faults.toml")
    ch = AcousticChannel.from_scenario(sc, seed=1)
    assert ch.profile.name == "micromodem-rate0" and ch.profile.loss == 0.1
    assert len(ch.faults) == sum(isinstance(f, ACOUSTIC_FAULTS) for f in sc.faults) == 7
    assert ch.ids == [r.id for r in sc.robots]
    ch.send(0.0, ch.ids[0], frame(STATUS))
    drain(ch)
    assert sum(ch.totals().values()) == len(ch.ids) - 1


# -- profiles and the link budget ------------------------------------------------------


def test_profile_for_applies_overrides():
    assert profile_for(None) is PROFILES["ideal"]
    a = Acoustic(profile="micromodem-rate0", loss=0.2, bitrate_bps=100.0, frame_bytes=64)
    p = profile_for(a)
    assert (p.loss, p.bitrate_bps, p.frame_bytes, p.margin_db) == (0.2, 100.0, 64, RATE0.margin_db)
    p = profile_for(Acoustic(profile="micron", range_m=300.0, preamble_s=0.2))
    assert (p.comm_range_m, p.detection_range_m, p.interference_range_m) == (300.0, 375.0, 450.0)
    assert p.preamble_s == 0.2
    assert p.budget().per(300.0, 8 * p.frame_bytes) == pytest.approx(0.1)
    assert (
        PROFILES["s2c"].mac == "tdma"
        and profile_for(Acoustic(profile="s2c", mac="aloha")).mac == "aloha"
    )


@pytest.mark.parametrize("name", [n for n in PROFILES if n != "ideal"])
def test_profiles_are_calibrated_and_documented(name):
    p = PROFILES[name]
    b = p.budget()
    assert b.per(p.comm_range_m, 8 * p.frame_bytes) == pytest.approx(0.1)
    assert b.per(0.5 * p.comm_range_m, 8 * p.frame_bytes) < 1e-6
    assert p.comm_range_m < p.detection_range_m < p.interference_range_m
    assert p.half_duplex and p.source


def test_thorp_and_francois_garrison_absorption():
    assert thorp_db_per_km(1.0) == pytest.approx(0.069, abs=0.001)
    assert thorp_db_per_km(10.0) == pytest.approx(1.19, abs=0.01)

    def ainslie_mccolm(f, t, s, z_km, ph=8.0):  # the independent simplified fit (1998)
        f1 = 0.78 * math.sqrt(s / 35) * math.exp(t / 26)
        f2 = 42 * math.exp(t / 17)
        return (
            0.106 * f1 * f * f / (f * f + f1 * f1) * math.exp((ph - 8) / 0.56)
            + 0.52 * (1 + t / 43) * (s / 35) * f2 * f * f / (f * f + f2 * f2) * math.exp(-z_km / 6)
            + 0.00049 * f * f * math.exp(-(t / 27 + z_km / 17))
        )

    for f in (1.0, 5.0, 10.0, 25.0, 50.0):
        for t in (4.0, 15.0):
            fg = francois_garrison_db_per_km(f, t, 35.0, 100.0)
            assert fg == pytest.approx(ainslie_mccolm(f, t, 35.0, 0.1), rel=0.15), (f, t)
    env = Environment(absorption="francois-garrison", temperature_c=4.0, depth_m=100.0)
    assert RATE0.budget(env).alpha_db_per_km == pytest.approx(
        francois_garrison_db_per_km(25.0, 4.0, 35.0, 100.0)
    )


def test_noise_spectrum_and_band_level():
    assert noise_psd_db(10.0, wind_m_s=10.0) > noise_psd_db(10.0, wind_m_s=0.0)
    assert noise_psd_db(1.0, shipping=1.0) > noise_psd_db(1.0, shipping=0.0)
    levels = [noise_psd_db(f) for f in (1.0, 5.0, 20.0, 50.0)]
    assert levels == sorted(levels, reverse=True)
    assert noise_psd_db(1000.0) > noise_psd_db(300.0)  # thermal noise takes over
    # a flat-ish band: integrated level ~ spectral level + 10 log10(bandwidth)
    flat = noise_psd_db(25.0) + 10 * math.log10(200.0)
    assert band_noise_db(24.9, 25.1) == pytest.approx(flat, abs=0.05)


def test_bit_and_frame_error_formulas():
    assert bit_error_rate("fsk", 10.0) == pytest.approx(0.5 * math.exp(-5.0))
    assert bit_error_rate("bpsk", 10.0) == pytest.approx(0.5 * math.erfc(math.sqrt(10.0)))
    assert bit_error_rate("qpsk", 4.0) == bit_error_rate("bpsk", 4.0)
    assert bit_error_rate("none", 0.0) == 0.0
    with pytest.raises(ValueError):
        bit_error_rate("ook", 1.0)
    assert frame_error_rate(1e-3, 256) == pytest.approx(1 - (1 - 1e-3) ** 256)
    assert frame_error_rate(1e-15, 256) == pytest.approx(256e-15)
    b = RATE0.budget()
    ebn0 = 10 ** (b.ebn0_db(2000.0) / 10)
    assert b.ebn0_db(2000.0) == pytest.approx(b.snr_db(2000.0) + 10 * math.log10(4000 / 80))
    assert b.per(2000.0, 120) == pytest.approx(1 - (1 - 0.5 * math.exp(-ebn0 / 2)) ** 120)
