"""Acoustic frames bound to the mission and a window of sim time (issue 16's replays):
a frame replayed at any age, or made for another mission with the same key, is refused."""

from __future__ import annotations

import pytest
from brains import KEY, KEYS, config

from firmware_py.search import BrainInput, RobotFlag, make_brain
from protocol import acoustic as ac

pytestmark = pytest.mark.security
HERE = (50.0, 50.0, 50.0)
REF = ac.TargetRef(1, 0)


def step(brain, t: float, *frames: bytes) -> list[ac.Message]:
    out = brain.step(BrainInput(t=t, position=HERE, yaw_rad=0.0, intensity=0.0, sonar=None,
                                sonar_max_m=10.0, frames=frames))  # fmt: skip
    return [brain.keys.decode(f, t) for f in out.frames]


def test_a_notice_replayed_after_the_duplicate_window_draws_no_bid():
    """Before: dropped as a duplicate for 60 s, then acted on again (a BID at 71 s)."""
    brain = make_brain("iabc", config(2, [1, 2]))
    notice = KEYS.encode(ac.Notice(1, 0, REF, (52.0, 50.0, 50.0), 4.0), 10.0)
    sent = {t: step(brain, t, notice) for t in (10.0, 40.0, 71.0, 300.0)}
    assert [type(m) for m in sent[10.0] if isinstance(m, ac.Bid)] == [ac.Bid]
    assert not any(isinstance(m, ac.Bid) for t in (40.0, 71.0, 300.0) for m in sent[t])
    assert brain.counters.duplicates == 1 and brain.counters.rejects == {"auth": 2}


def test_a_locked_frame_from_another_mission_with_the_same_key_is_refused():
    """Before: with a reused key, another mission's LOCKED kept a robot cruising past its
    own target for a whole run."""
    brain = make_brain("iabc", config(2, [1, 2]))
    brain.keys.epoch = 7
    locked = ac.Locked(1, 0, REF, (52.0, 50.0, 50.0), 55.0)
    step(brain, 5.0, ac.FrameKeys(KEY, epoch=8).encode(locked, 5.0))
    assert brain._known_locks() == 0 and brain.counters.rejects == {"auth": 1}
    step(brain, 6.0, ac.FrameKeys(KEY, epoch=7).encode(locked, 6.0))
    assert brain._known_locks() == 1


def test_an_award_replayed_later_pulls_nobody_into_an_alliance():
    """Before: a replayed AWARD pulled robot 1 into a phantom alliance."""
    award = ac.Award(1, 3, REF, (52.0, 50.0, 50.0), (1, 2))
    fresh, late = (make_brain("iabc", config(2, [1, 2])) for _ in range(2))
    step(fresh, 5.0, KEYS.encode(award, 5.0))
    assert fresh.flag is not RobotFlag.CRUISING  # a genuine award is followed
    step(late, 70.0, KEYS.encode(award, 5.0))  # recorded at 5 s, played at 70 s
    assert late.flag is RobotFlag.CRUISING and late.counters.rejects == {"auth": 1}


@pytest.mark.parametrize(
    ("made", "heard", "taken"),
    [(0.0, 59.99, True), (0.0, 60.0, False), (29.99, 59.99, True), (29.99, 60.0, False),
     (31.0, 30.5, True), (5.0, -1.0, False)],
)  # fmt: skip
def test_a_frame_is_taken_in_its_window_and_the_next(made, heard, taken):
    frame = KEYS.encode(ac.Status(1, 0, HERE, ac.Stage.CRUISE, ac.StatusFlag(0)), made)
    if taken:
        assert KEYS.decode(frame, heard).src == 1
    else:
        with pytest.raises(ac.FrameError, match="auth"):
            KEYS.decode(frame, heard)


def test_window_keys_differ_by_epoch_and_window_and_other_faults_are_not_retried():
    keys = {ac.window_key(KEY, e, w) for e in (0, 1) for w in (-1, 0, 1)}
    assert len(keys) == 6 and all(len(k) == 32 for k in keys)
    frame = bytearray(KEYS.encode(ac.Status(1, 0, HERE, ac.Stage.CRUISE, ac.StatusFlag(0)), 0.0))
    frame[3] ^= 0x10
    with pytest.raises(ac.FrameError, match="crc"):
        KEYS.decode(bytes(frame), 0.0)
