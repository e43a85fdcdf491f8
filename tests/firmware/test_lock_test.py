"""The lock's sequential test: a robot hovering at the lock radius, looking again at every
reading, must lock by chance in about LOCK_ALPHA of its episodes, not in all of them as a
fixed bound does; one well inside must still lock soon."""

from __future__ import annotations

import numpy as np

from firmware_py.search.lock_test import LOCK_ALPHA, LockTest, look_z

LEVEL = 50.0
HERE = np.array([10.0, 10.0, 10.0])


def faded(rng: np.random.Generator, mean: float, fading_db: float, n: int) -> np.ndarray:
    return mean * 10.0 ** (rng.normal(0.0, fading_db, n) / 10.0)


def first_lock(test: LockTest, readings: np.ndarray, episode: object = 1) -> int | None:
    """The index of the reading that locks, looking at every one over the level."""
    for k, s in enumerate(readings):
        test.add(HERE, float(s))
        if s >= LEVEL and test.confirms(HERE, episode):
            return k
    return None


def test_z_is_spent_over_the_looks():
    assert abs(look_z(1) - 1.95996) < 1e-4  # alpha / 2
    assert look_z(10) > look_z(2) > look_z(1)
    assert sum(LOCK_ALPHA / (k * (k + 1)) for k in range(1, 10_000)) < LOCK_ALPHA


def test_hovering_at_the_radius_locks_falsely_in_about_alpha_of_episodes():
    """At the radius itself (the hardest case outside: the true level is the lock level), 300
    readings a hover, each a look when over the level. A fixed 95% bound locks in every one
    of these episodes. The spent one: about LOCK_ALPHA, a little more at 1 dB, where a look's
    sample is mostly the high reading that called it (7% there over 1 500 episodes, 3% at 2
    and 3 dB)."""
    rng = np.random.default_rng(7)
    for fading_db in (1.0, 2.0, 3.0):
        confirm = max(1, int(np.ceil(fading_db**2)))
        false = sum(
            first_lock(LockTest(LEVEL, fading_db, confirm, 1.0), faded(rng, LEVEL, fading_db, 300))
            is not None
            for _ in range(200)
        )
        assert false / 200 <= 0.10, (fading_db, false)


def test_well_inside_the_radius_locks_soon():
    """Twice the lock level (half the radius on Eq. 1): locked in every episode, within a
    few first samples' worth of readings."""
    rng = np.random.default_rng(8)
    for fading_db in (1.0, 2.0, 3.0):
        confirm = max(1, int(np.ceil(fading_db**2)))
        taken = [
            first_lock(
                LockTest(LEVEL, fading_db, confirm, 1.0), faded(rng, 2 * LEVEL, fading_db, 400)
            )
            for _ in range(100)
        ]
        assert all(k is not None for k in taken), fading_db
        assert np.median(taken) <= 3 * confirm + 2, (fading_db, np.median(taken))


def test_a_new_episode_starts_its_looks_afresh():
    t = LockTest(LEVEL, 3.0, 2, 1.0)
    for _ in range(30):
        t.add(HERE, 55.0)
        t.confirms(HERE, "a")
    assert t._looks == 29  # the first reading alone is no look: it takes two
    t.add(HERE, 55.0)
    t.confirms(HERE, "b")
    assert t._looks == 1
    t.locked()
    assert t._looks == 0


def test_readings_elsewhere_do_not_count():
    t = LockTest(LEVEL, 3.0, 2, 1.0)
    t.add(HERE + 5.0, 500.0)
    t.add(HERE, 500.0)
    assert not t.confirms(HERE, 1)  # one reading here: the first look needs two
    t.add(HERE, 500.0)
    assert t.confirms(HERE, 1)


def test_without_fading_one_reading_locks():
    t = LockTest(LEVEL, 0.0, 1, 1.0)
    t.add(HERE, LEVEL)
    assert t.confirms(HERE, None)
