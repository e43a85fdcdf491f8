"""The launcher's own faults: their schedule, and the strangers' messages on the mesh."""

from __future__ import annotations

import pytest

from protocol import topics as T
from protocol.acoustic import FrameError, decode
from protocol.mission_key import default_key
from protocol.scenario import (
    AcousticLoss,
    GcsLoss,
    KillAgent,
    MeshCorrupt,
    MeshForge,
    RestartAgent,
)
from sim_bridge.mission.faults import Injector, schedule

TOPIC_OF_KEY = {t.key(2): t for t in T.TOPICS if t.per_robot}


def test_schedule_orders_the_launcher_actions_and_ignores_the_rest():
    faults = [
        RestartAgent(at_s=40.0, robot=3),
        GcsLoss(at_s=10.0, duration_s=20.0),
        AcousticLoss(at_s=1.0, duration_s=5.0, rate=0.3),  # the emulator's, not ours
        KillAgent(at_s=20.0, robot=3),
        MeshCorrupt(at_s=5.0, duration_s=1.0, robot=2),
    ]
    got = [(a.at_s, a.kind) for a in schedule(faults)]
    assert got == [
        (5.0, "inject"),
        (10.0, "gcs_stop"),
        (20.0, "kill"),
        (30.0, "gcs_resume"),
        (40.0, "restart"),
    ]


def test_injector_sends_at_its_rate_within_its_window():
    inj = Injector(MeshCorrupt(at_s=10.0, duration_s=2.0, robot=2, rate_hz=20.0), seed=1)
    assert inj.due(9.99) == []
    assert len(inj.due(10.0)) == 1
    assert len(inj.due(11.0)) == 20
    assert not inj.done
    assert len(inj.due(500.0)) == 20  # nothing after the window ends
    assert inj.done and inj.sent == 41
    assert inj.due(600.0) == []


def test_corrupt_messages_never_decode():
    inj = Injector(MeshCorrupt(at_s=0.0, duration_s=50.0, robot=2, rate_hz=20.0), seed=3)
    sent = inj.due(50.0)
    assert len(sent) == 1001
    topics = set()
    for key, payload in sent:
        topic = TOPIC_OF_KEY[key]
        topics.add(topic.name)
        with pytest.raises(T.MessageError):
            topic.decode(payload)
    assert {"sensors", "acoustic_rx"} == topics


def test_forged_frames_are_well_formed_but_fail_authentication():
    inj = Injector(MeshForge(at_s=0.0, duration_s=20.0, robot=2, rate_hz=5.0), seed=3)
    sent = inj.due(20.0)
    assert len(sent) == 101
    for key, payload in sent:
        assert key == T.ACOUSTIC_RX.key(2)
        rx = T.ACOUSTIC_RX.decode(payload)  # a valid mesh message ...
        with pytest.raises(FrameError) as exc:
            decode(rx.frame, default_key())  # ... carrying a frame signed with another key
        assert exc.value.reason == "auth"
