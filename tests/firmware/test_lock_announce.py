"""A lock is announced until every peer's STATUS shows it knows."""

from __future__ import annotations

from brains import KEYS, Net, config

from firmware_py.search import BrainInput, make_brain
from firmware_py.search.brain import ANNOUNCE_PERIODS
from protocol.acoustic import Locked, Status, TargetRef

POS = {1: (40.0, 50.0, 10.0), 2: (45.0, 45.0, 12.0), 3: (60.0, 60.0, 30.0)}


def lock_by_1(net: Net, drop) -> None:
    net.step({1: 4.0}, drop=drop)  # 1 notices
    for _ in range(8):
        net.step({1: 60.0}, drop=drop)  # and reads the lock level: it locks


def test_a_lock_lost_to_a_peer_reaches_it_with_the_next_status_and_then_stops():
    net = Net(POS)

    def lose_the_first_locked_to_3(src, dst, msg):
        lose = isinstance(msg, Locked) and dst == 3 and not net.of_type(Locked)[1:]
        return lose and net.t == net.of_type(Locked)[0][0]

    lock_by_1(net, lose_the_first_locked_to_3)
    net.run(60.0, drop=lose_the_first_locked_to_3)
    assert {i: b._known_locks() for i, b in net.brains.items()} == {1: 1, 2: 1, 3: 1}
    (first, again) = [t for t, src, _ in net.of_type(Locked)]
    assert again > first  # repeated once, with 1's next STATUS
    acked = min(t for t, src, m in net.of_type(Status) if src == 3 and m.locks == 1)
    assert acked > again  # 3's STATUS then showed it, and 1 said no more


def test_a_peer_that_never_answers_is_announced_to_for_a_bounded_time():
    net = Net(POS)

    def three_is_deaf_and_dumb(src, dst, msg):
        return 3 in (src, dst)

    lock_by_1(net, three_is_deaf_and_dumb)
    period = net.brains[1].prm.status_period_s
    net.run((ANNOUNCE_PERIODS + 3) * period, drop=three_is_deaf_and_dumb)
    times = [t for t, src, _ in net.of_type(Locked)]
    assert ANNOUNCE_PERIODS - 1 <= len(times) - 1 <= ANNOUNCE_PERIODS
    assert times[-1] - times[0] <= ANNOUNCE_PERIODS * period
    assert net.brains[2]._known_locks() == 1 and net.brains[3]._known_locks() == 0


def test_repeated_announcements_are_heard_once():
    net = Net(POS)
    lock_by_1(net, lambda *_: False)
    net.run(40.0)
    assert len(net.of_type(Locked)) >= 2  # 1 locked before its peers' STATUS could show it
    heard = [e for e in net.brains[2].events if e.kind.name == "HEARD_LOCK"]
    assert len(heard) == 1


def test_one_target_locked_twice_is_explained_and_counted_once():
    brain = make_brain("iabc", config(3, [1, 2, 3]))
    here = (50.0, 60.0, 40.0)  # 12 m from the locks, as a second target nearby may be
    twice = [Locked(1, 0, TargetRef(1, 0), (50.0, 48.0, 40.0), 55.0),
             Locked(2, 0, TargetRef(2, 0), (51.5, 48.5, 40.0), 52.0)]  # fmt: skip
    frames = tuple(KEYS.encode(m, 0.0) for m in twice)
    brain.step(BrainInput(t=0.0, position=here, yaw_rad=0.0, intensity=None, sonar=None,
                          sonar_max_m=10.0, frames=frames))  # fmt: skip
    assert brain._known_locks() == 1 and len(brain.targets) == 2
    once = brain.signal.at(12.0 - brain.lock_radius)
    assert brain._residual(here, 20.0) == 20.0 - once
