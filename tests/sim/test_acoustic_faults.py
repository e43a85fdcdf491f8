"""Acoustic impairments (sim_bridge/acoustic/faults.py), alone and applied by the channel."""

from __future__ import annotations

import numpy as np
import pytest

from protocol.acoustic import FrameError, Status, decode, encode
from protocol.acoustic.messages import Stage, StatusFlag
from protocol.mission_key import default_key
from protocol.scenario.schema import AcousticLoss, AcousticPartition, KillAgent, World
from sim_bridge.acoustic import PROFILES, AcousticChannel, Faults, Impairment, impairments_from
from sim_bridge.acoustic.faults import flip_bits, from_fault

WORLD = World(size_m=(1000.0, 1000.0, 100.0))
IDEAL = PROFILES["ideal"]
POS = {1: (0.0, 0.0, 10.0), 2: (150.0, 0.0, 10.0), 3: (0.0, 300.0, 10.0), 4: (300.0, 300.0, 10.0)}


def frame(tag: int) -> bytes:
    return bytes([(1 << 5) | (6 << 1), tag >> 8 & 0xFF, tag & 0xFF]) + bytes(12)


def channel(*imps: Impairment, profile=IDEAL, seed: int = 0) -> AcousticChannel:
    return AcousticChannel(list(POS), profile, WORLD, seed, faults=imps, positions=POS)


def test_gilbert_elliott_bursts_and_loss_rate():
    p_gb, p_bg, n = 0.05, 0.25, 200_000
    f = Faults([Impairment("burst", p_gb=p_gb, p_bg=p_bg)])
    rng = np.random.default_rng(1)
    lost = np.array([f.lost(0.0, 1, 2, rng) for _ in range(n)])
    assert lost.mean() == pytest.approx(p_gb / (p_gb + p_bg), rel=0.05)
    edges = np.flatnonzero(np.diff(np.r_[0, lost.astype(int), 0]))
    bursts = edges[1::2] - edges[::2]
    assert bursts.mean() == pytest.approx(1 / p_bg, rel=0.05)


def test_gilbert_elliott_chains_are_per_link_and_give_injected_loss_in_the_channel():
    imp = Impairment("burst", p_gb=0.1, p_bg=0.4, loss_good=0.0, loss_bad=1.0)
    ch = channel(imp)
    n = 4000
    for k in range(n):
        ch.send(float(k), 1, frame(k))
    ch.receive(1e6)
    for dst in (2, 3, 4):
        s = ch.stats()[(1, dst)]
        assert s["delivered"] + s["injected_loss"] == n
        assert s["injected_loss"] / n == pytest.approx(0.2, abs=0.03)


def test_uniform_loss_for_one_robot_only_and_only_in_its_window():
    ch = channel(Impairment("loss", 100.0, 100.0, robot=2, rate=0.5))
    for k in range(2000):  # 0..400 s, 125 frames from each robot inside the window
        ch.send(k * 0.2, 1 + k % 4, frame(k))
    ch.receive(1e6)
    lost = {link: c["injected_loss"] for link, c in ch.outcomes.items() if c["injected_loss"]}
    assert all(2 in link for link in lost)
    pairs = 125 * 3 + 3 * 125  # robot 2 to three others, three others to robot 2
    assert sum(lost.values()) / pairs == pytest.approx(0.5, abs=0.06)


def test_partition_separates_groups_during_its_window():
    sc_fault = AcousticPartition(at_s=10.0, duration_s=10.0, groups=[[1, 2], [3]])
    ch = channel(from_fault(sc_fault))
    for t in (5.0, 15.0, 25.0):
        ch.send(t, 1, frame(int(t)))
        ch.send(t + 0.5, 3, frame(int(t) + 100))
    out = ch.deliveries(1e6)
    s = ch.stats()
    assert s[(1, 2)] == {"delivered": 3}  # same group
    assert s[(1, 3)] == s[(3, 1)] == {"delivered": 2, "partition": 1}
    assert s[(1, 4)] == {"delivered": 2, "partition": 1}  # 4 is in no group: the rest
    assert not any(d.t_sent == 15.0 and d.dst in (3, 4) for d in out)


def test_partitioned_frames_do_not_interfere():
    # 1 and 3 transmit together; 2 would hear both, but 3 is cut off from 2.
    ch = channel(
        Impairment("partition", groups=((1, 2), (3, 4))), profile=PROFILES["micromodem-rate0"]
    )
    ch.send(0.0, 1, frame(1))
    ch.send(0.0, 3, frame(2))
    ch.receive(1e6)
    assert ch.stats()[(1, 2)] == {"delivered": 1}
    assert ch.stats()[(3, 2)] == {"partition": 1}


def test_extra_delay_and_jitter():
    ch = channel(Impairment("delay", delay_s=2.0, jitter_s=0.5))
    for k in range(200):
        ch.send(float(k), 1, frame(k))
    out = [d for d in ch.deliveries(1e6) if d.dst == 2]
    lag = np.array([d.t - d.t_sent - 150.0 / ch.sound_speed_m_s for d in out])
    assert lag.min() >= 2.0 and lag.max() <= 2.5 and lag.std() > 0.1


def test_reordering_lets_later_frames_overtake():
    ch = channel(Impairment("reorder", rate=0.5, delay_s=1.0))
    for k in range(300):
        ch.send(k * 0.05, 1, frame(k))
    tags = [int.from_bytes(d.frame[1:3], "big") for d in ch.deliveries(1e6) if d.dst == 2]
    assert sorted(tags) == list(range(300))
    assert tags != sorted(tags)
    assert ch.stats()[(1, 2)] == {"delivered": 300}


def test_duplication_delivers_twice_and_counts_once():
    ch = channel(Impairment("duplicate", rate=1.0, robot=1))
    ch.send(0.0, 1, frame(7))
    ch.send(1.0, 2, frame(8))
    got = ch.receive(1e6)
    assert got[2] == [frame(7), frame(7)]
    assert got[1] == [frame(8), frame(8)]  # the link 2 -> 1 touches robot 1 too
    assert got[3] == [frame(7), frame(7), frame(8)]  # 2 -> 3 does not
    assert ch.events[(1, 2)]["duplicated"] == 1
    assert ch.stats()[(1, 2)] == {"delivered": 1}
    assert ch.delivered == 3 * 2 + 2 + 2


def test_corruption_flips_bits_and_the_decoder_rejects_the_frame():
    key = default_key()
    good = encode(Status(1, 5, (10.0, 20.0, 5.0), Stage(0), StatusFlag(0)), key)
    ch = channel(Impairment("corrupt", rate=1.0, bits=3))
    ch.send(0.0, 1, good)
    out = ch.deliveries(1e6)
    assert len(out) == 3
    for d in out:
        diff = int.from_bytes(d.frame, "big") ^ int.from_bytes(good, "big")
        assert diff.bit_count() == 3
        with pytest.raises(FrameError):
            decode(d.frame, key)
    assert ch.events[(1, 2)]["corrupted"] == 1
    assert ch.stats()[(1, 2)] == {"delivered": 1}


def test_flip_bits_caps_at_the_frame_length():
    rng = np.random.default_rng(0)
    assert flip_bits(b"\x00", 20, rng) == b"\xff"


def test_runtime_injection_and_windows():
    ch = channel()
    ch.send(0.0, 1, frame(1))
    ch.inject(Impairment("loss", at_s=5.0, duration_s=5.0, rate=1.0))
    ch.send(6.0, 1, frame(2))
    ch.send(10.0, 1, frame(3))  # the window is closed at at_s + duration_s
    ch.receive(1e6)
    assert ch.stats()[(1, 2)] == {"delivered": 2, "injected_loss": 1}
    imp = Impairment("loss", 5.0, 5.0)
    assert [imp.active(t) for t in (4.9, 5.0, 9.9, 10.0)] == [False, True, True, False]


def test_scenario_faults_become_impairments():
    faults = [
        AcousticLoss(at_s=1.0, duration_s=2.0, rate=0.3, robot=4),
        AcousticPartition(at_s=3.0, duration_s=4.0, groups=[[1], [2, 3]]),
        KillAgent(at_s=0.0, robot=1),
    ]
    loss, part = impairments_from(faults)
    assert loss == Impairment("loss", 1.0, 2.0, robot=4, rate=0.3)
    assert part == Impairment("partition", 3.0, 4.0, groups=((1,), (2, 3)))


@pytest.mark.parametrize(
    "kw",
    [
        {"kind": "flood"},
        {"kind": "loss", "rate": 1.5},
        {"kind": "burst", "p_bg": -0.1},
        {"kind": "partition", "groups": ((1, 2),)},
        {"kind": "delay", "delay_s": -1.0},
        {"kind": "corrupt", "bits": 0},
    ],
)
def test_bad_impairments_are_refused(kw):
    with pytest.raises(ValueError):
        Impairment(**kw)


def test_no_faults_means_no_fault_effects():
    ch = channel()
    for k in range(50):
        ch.send(float(k), 1 + k % 4, frame(k))
    ch.receive(1e6)
    assert ch.totals() == {"delivered": 150}
    assert not any(ch.events.values())


def test_every_acoustic_fault_kind_of_the_scenario_becomes_its_impairment():
    from helpers import SCENARIOS

    from protocol.scenario import ACOUSTIC_FAULTS, load_scenario
    from sim_bridge.acoustic.faults import from_fault, impairments_from

    sc = load_scenario(SCENARIOS / "paper-faults.toml")
    imps = impairments_from(sc.faults)
    acoustic = [f for f in sc.faults if isinstance(f, ACOUSTIC_FAULTS)]
    assert {i.kind for i in imps} == {
        "loss", "partition", "burst", "delay", "reorder", "duplicate", "corrupt"
    }  # fmt: skip
    assert len(imps) == len(acoustic)
    for f, imp in zip(acoustic, imps, strict=True):
        assert imp.at_s == f.at_s and imp.duration_s == f.duration_s
    burst = next(i for i in imps if i.kind == "burst")
    assert (burst.p_gb, burst.p_bg) == (0.05, 0.3)
    with pytest.raises(ValueError, match="not an acoustic fault"):
        from_fault(next(f for f in sc.faults if not isinstance(f, ACOUSTIC_FAULTS)))
