"""The lock: one reading at the lock level locks a target when the sensor has no fading
(the paper's rule); with fading it takes the confirmation of several readings there."""

from __future__ import annotations

import dataclasses

import numpy as np
from brains import PAPER_SIGNAL, config

from firmware_py.search import BrainInput, EventKind, make_brain


def brain(fading_db: float, **params):
    cfg = config(1, [1, 2], **params)
    signal = dataclasses.replace(PAPER_SIGNAL, fading_db=fading_db)
    return make_brain("iabc", dataclasses.replace(cfg, signal=signal))


def locks(b, readings, position=(50.0, 50.0, 50.0)) -> int:
    for k, s in enumerate(readings):
        b.step(BrainInput(k * 0.5, np.array(position), 0.0, s, None, 10.0))
    return sum(e.kind is EventKind.LOCK for e in b.events)


def test_without_fading_one_reading_at_the_level_locks():
    assert locks(brain(0.0), [10.0, 55.0]) == 1


def test_with_fading_one_reading_does_not_lock():
    assert locks(brain(3.0), [10.0, 55.0, 10.0]) == 0


def test_with_fading_nine_readings_whose_lower_bound_clears_the_level_lock():
    # 9 readings at 3 dB, the first look: the bound is the geometric mean less 1.96 dB
    assert locks(brain(3.0), [80.0] * 8) == 0  # one short
    assert locks(brain(3.0), [80.0] * 9) == 1
    assert locks(brain(3.0), [60.0] * 9) == 0  # 60 is 0.8 dB above 50: not enough
    assert locks(brain(3.0, lock_confirm=2), [80.0, 80.0]) == 0  # two: the bound is wider
    assert locks(brain(3.0, lock_confirm=2), [150.0, 150.0]) == 1


def test_readings_taken_elsewhere_do_not_confirm():
    b = brain(3.0)
    for k in range(8):
        b.step(BrainInput(k * 0.5, np.array([50.0 + 2 * k, 50.0, 50.0]), 0.0, 90.0, None, 10.0))
    assert not any(e.kind is EventKind.LOCK for e in b.events)


def test_with_a_little_fading_one_reading_must_clear_the_bound_too():
    """At 1 dB ceil(fading^2) is one reading, but that reading is still judged on its lower
    bound (at the first look, level x 10^(1.96 / 10): 78.5 for 50). A fade of +1 dB on a
    robot just outside the lock radius must not lock (it did, and in the noise sweep half
    the runs at 1 dB failed, their robots believing a target locked that was not)."""
    assert locks(brain(1.0), [10.0, 55.0, 10.0]) == 0
    assert locks(brain(1.0), [10.0, 78.0, 10.0]) == 0
    assert locks(brain(1.0), [10.0, 79.0]) == 1
    assert locks(brain(3.0, lock_confirm=1), [10.0, 55.0, 10.0]) == 0  # set, the same
