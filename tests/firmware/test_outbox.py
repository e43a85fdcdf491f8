"""The brain's outgoing queue: superseding, expiry, dynamic priority, the modem's turn."""

from __future__ import annotations

import dataclasses

import numpy as np
from brains import KEY, KEYS, Net, config

from firmware_py.search import BrainInput, make_brain
from firmware_py.search.outbox import Outbox, Rule
from firmware_py.search.schedule import STATUS_SHARE, SlotPacer
from protocol import acoustic as ac
from protocol.modems import MODEMS, ModemPlan

REF = ac.TargetRef(owner=1, number=1)
RULES = {
    ac.Locked: Rule(8.0, 100.0),
    ac.Award: Rule(6.0, 30.0),
    ac.Notice: Rule(5.0, 20.0),
    ac.Bid: Rule(5.0, 20.0),
    ac.Share: Rule(3.0, 90.0),
    ac.Status: Rule(1.0, 60.0),
}
RATE0 = ModemPlan.of(MODEMS["micromodem-rate0"], 3, (100.0, 100.0, 100.0))


class EveryStep:
    """A turn at every call: the queue's choices, without a MAC's."""

    def open(self, t: float, nbytes: int) -> bool:
        return True

    def sent(self, t: float) -> None:
        pass


class Fits:
    """A turn for frames up to ``nbytes``: a slot too short for a STATUS_SHARE."""

    def __init__(self, nbytes: int) -> None:
        self.nbytes = nbytes

    def open(self, t: float, nbytes: int) -> bool:
        return nbytes <= self.nbytes

    def sent(self, t: float) -> None:
        pass


def status(x: float) -> dict:
    return {"position": (x, 0.0, 0.0), "stage": ac.Stage.CRUISE, "flags": ac.StatusFlag(0)}


def share(it: int, target: ac.TargetRef = REF) -> dict:
    return {"target": target, "iteration": it, "position": (1.0, 2.0, 3.0), "fitness": 5.0,
            "trials": 0, "source": 0}  # fmt: skip


def test_with_no_airtime_to_share_everything_goes_at_once_in_order():
    box = Outbox(None, RULES)
    box.put(0.0, ac.Status, status(1.0))
    box.put(0.0, ac.Share, share(1))
    assert [c for c, _ in box.release(0.0)] == [ac.Status, ac.Share] and len(box) == 0


def test_a_newer_message_for_the_same_target_replaces_the_waiting_one():
    box = Outbox(EveryStep(), RULES)
    box.put(0.0, ac.Share, share(1))
    box.put(1.0, ac.Share, share(2))
    box.put(1.0, ac.Share, share(7, ac.TargetRef(owner=2, number=1)))  # another target: kept
    assert len(box) == 2 and box.counts["superseded"] == 1
    sent = [box.release(2.0), box.release(2.0)]
    assert sorted(f["iteration"] for ((_, f),) in sent) == [2, 7]


def test_one_past_its_ttl_is_dropped_and_counted():
    box = Outbox(SlotPacer(RATE0, slot=1), RULES)
    box.put(0.0, ac.Status, status(1.0))
    assert box.release(0.5) == []  # slot 1 has not begun
    assert box.release(61.0) == [] and box.counts["expired"] == 1 and len(box) == 0


def test_the_most_valuable_goes_first_and_a_type_kept_waiting_rises():
    box = Outbox(EveryStep(), RULES)
    box.put(0.0, ac.Status, status(1.0))
    box.put(0.0, ac.Locked, {"target": REF, "position": (1.0, 2.0, 3.0), "intensity": 60.0})
    box.put(0.0, ac.Share, share(1))
    box.put(0.0, ac.Bid, {"target": REF, "cost": 10.0})
    order = [box.release(1.0)[0][0] for _ in range(3)]
    assert order == [ac.Bid, ac.Locked, ac.StatusShare]  # 5/20 per s, 8/100, 3/90 with 1/60
    for t in range(2, 100):  # SHARE goes every second; STATUS last went at 1 s
        box.put(float(t), ac.Share, share(t))
        assert box.release(float(t))[0][0] is ac.Share
    box.put(100.0, ac.Share, share(100))
    box.put(100.0, ac.Status, status(2.0))
    # a turn for either alone, too short for both in one frame
    box.pacer = Fits(max(ac.SIZES[ac.Share], ac.SIZES[ac.Status]))
    # SHARE: 3 x 1 s / 90 = 0.03; STATUS: 1 x 99 s / 60 = 1.65, so it goes first
    assert [box.release(100.0)[0][0] for _ in range(2)] == [ac.Status, ac.Share]


def test_a_status_and_a_share_waiting_together_go_as_one_status_share():
    box = Outbox(EveryStep(), RULES)
    box.put(0.0, ac.Share, share(4))
    box.put(0.0, ac.Status, {**status(7.0), "locks": 1})
    ((cls, fields),) = box.release(1.0)
    assert cls is ac.StatusShare and len(box) == 0 and box.counts["bundled"] == 1
    frame = ac.encode(cls(src=2, seq=9, **fields), KEY)
    msg = ac.decode(frame, KEY)
    assert msg.status() == ac.Status(2, 9, (7.0, 0.0, 0.0), ac.Stage.CRUISE, ac.StatusFlag(0), 1)
    assert msg.share() == ac.Share(2, 9, REF, 4, (1.0, 2.0, 3.0), 5.0, 0, 0)
    assert len(frame) < ac.SIZES[ac.Status] + ac.SIZES[ac.Share]


def test_where_a_status_share_does_not_fit_the_turn_the_best_one_goes_alone():
    box = Outbox(Fits(max(ac.SIZES[ac.Share], ac.SIZES[ac.Status])), RULES)
    box.put(0.0, ac.Share, share(4))
    box.put(0.0, ac.Status, status(7.0))
    assert [box.release(1.0)[0][0] for _ in range(2)] == [ac.Share, ac.Status]


def test_a_paced_brain_sends_only_in_its_own_slot_one_frame_a_slot():
    cfg = dataclasses.replace(config(2, [1, 2, 3]), modem=RATE0)
    brain = make_brain("iabc", cfg)
    sent = []
    for k in range(2400):  # 20 min at 0.5 s: cruising, STATUS
        t = 0.5 * k
        out = brain.step(BrainInput(t=t, position=(50.0, 50.0, 50.0), yaw_rad=0.0,
                                    intensity=0.0, sonar=None, sonar_max_m=10.0))  # fmt: skip
        sent += [(t, KEYS.decode(f, t)) for f in out.frames]
    assert sent, "a cruising robot still sends STATUS"
    for t, msg in sent:
        phase = t % RATE0.cycle_s
        assert RATE0.slot_s <= phase <= 2 * RATE0.slot_s  # slot 1 of 3: robot 2
        assert phase + RATE0.spec.airtime_s(ac.SIZES[type(msg)]) + RATE0.reach_s <= 2 * RATE0.slot_s
    slots = [int(t // RATE0.cycle_s) for t, _ in sent]
    assert len(slots) == len(set(slots))
    gaps = np.diff([t for t, _ in sent])
    turn = STATUS_SHARE * RATE0.frame_interval_s  # STATUS: one in STATUS_SHARE turns
    assert gaps.min() >= turn - RATE0.slot_s
    assert len(sent) >= 0.9 * 1200.0 / turn  # ... and no fewer: nothing else wants the turns


def test_the_solo_brain_is_not_paced_as_it_sends_nothing():
    net = Net({1: (10.0, 10.0, 10.0)}, method="solo")
    assert net.brains[1].prm.bid_window_s == 3.0


def test_a_status_share_heard_is_a_status_and_a_share_to_the_receiver():
    brain = make_brain("iabc", config(2, [1, 2]))
    notice = ac.Notice(1, 0, REF, (40.0, 40.0, 40.0), 4.0)
    both = ac.StatusShare(1, 1, (41.0, 42.0, 43.0), ac.Stage.CAPTURE, ac.StatusFlag(0), 1,
                          REF, 3, (45.0, 45.0, 45.0), 20.0, 0)  # fmt: skip
    for k, msg in enumerate((notice, both)):
        brain.step(BrainInput(t=float(k), position=(90.0, 90.0, 90.0), yaw_rad=0.0,
                              intensity=0.0, sonar=None, sonar_max_m=10.0,
                              frames=(KEYS.encode(msg, float(k)),)))  # fmt: skip
    assert brain.knowledge.peer_positions(1.0, 60.0).tolist() == [[41.0, 42.0, 43.0]]  # STATUS
    assert brain._peer_locks[1] == 1
    info = brain.targets[(1, 1)]  # SHARE: the alliance's best estimate, tracked by everyone
    assert info.best_fitness == 20.0 and info.estimate.tolist() == [45.0, 45.0, 45.0]


def test_a_paced_capturing_brain_bundles_its_status_with_its_share():
    brain = make_brain("iabc", dataclasses.replace(config(1, [1, 2, 3]), modem=RATE0))
    sent = []
    for k in range(2400):  # 20 min at 0.5 s: it notices at once, and searches on its own
        out = brain.step(BrainInput(t=0.5 * k, position=(50.0, 50.0, 50.0), yaw_rad=0.0,
                                    intensity=5.0, sonar=None, sonar_max_m=10.0))  # fmt: skip
        sent += [KEYS.decode(f, 0.5 * k) for f in out.frames]
    kinds = [type(m) for m in sent]
    assert ac.StatusShare in kinds and brain.outbox.counts["bundled"] == kinds.count(ac.StatusShare)
    for m in sent:
        if isinstance(m, ac.StatusShare):
            assert m.status().stage is ac.Stage.CAPTURE and m.share().target.owner == 1
