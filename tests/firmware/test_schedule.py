"""The brain's timings and pacing from its modem plan."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from firmware_py.search.schedule import IntervalPacer, SlotPacer, paced, pacer_for
from protocol.modems import MODEMS, ModemPlan
from protocol.scenario import SearchParams

WORLD = (100.0, 100.0, 100.0)
RATE0 = ModemPlan.of(MODEMS["micromodem-rate0"], 6, WORLD)


def test_a_modem_with_no_airtime_changes_nothing():
    prm = SearchParams()
    assert paced(prm, None) is prm
    assert paced(prm, ModemPlan.of(MODEMS["ideal"], 6, WORLD)) is prm
    assert pacer_for(ModemPlan.of(MODEMS["ideal"], 6, WORLD), 0, np.random.default_rng()) is None


def test_a_slow_modem_stretches_each_exchange_to_the_turns_it_waits_for():
    prm = SearchParams()
    q = paced(prm, RATE0)
    turn, slot = RATE0.frame_interval_s, RATE0.slot_s
    assert q.bid_window_s == pytest.approx(2 * turn + slot)
    assert q.award_wait_s == pytest.approx(q.bid_window_s + turn + slot)
    assert q.status_period_s == pytest.approx(max(prm.status_period_s, turn))  # every turn
    assert q.peer_memory_s == pytest.approx(max(prm.peer_memory_s, 2 * q.status_period_s))


def test_timings_are_never_shortened():
    long = SearchParams(bid_window_s=500.0, award_wait_s=900.0, status_period_s=400.0)
    q = paced(long, RATE0)
    assert (q.bid_window_s, q.award_wait_s, q.status_period_s) == (500.0, 900.0, 400.0)


def test_the_slot_pacer_sends_once_a_slot_and_only_what_fits():
    pacer = SlotPacer(RATE0, slot=2)
    begin, slot = 2 * RATE0.slot_s, RATE0.slot_s
    assert not pacer.open(begin - 0.1, 20)
    assert pacer.open(begin, 20) and pacer.open(begin + 1.0, 20)
    late = begin + slot - RATE0.reach_s - RATE0.spec.airtime_s(20) + 0.01
    assert not pacer.open(late, 20)  # it would still be arriving when the slot ends
    assert pacer.open(late, 13)  # a shorter frame still fits
    pacer.sent(begin + 0.5)
    assert not pacer.open(begin + 0.6, 13)  # one a slot
    assert pacer.open(begin + RATE0.cycle_s, 20)  # the next cycle's


@pytest.mark.parametrize("mac", ["aloha", "csma"])
def test_the_interval_pacer_keeps_the_share(mac):
    plan = ModemPlan.of(dataclasses.replace(MODEMS["micromodem-rate0"], mac=mac), 6, WORLD)
    pacer = IntervalPacer(plan, np.random.default_rng(3))
    t, gaps = 0.0, []
    for _ in range(200):
        while not pacer.open(t, 20):
            t += 0.5
        gaps.append(t)
        pacer.sent(t)
    d = np.diff(gaps)
    interval = plan.frame_interval_s
    if mac == "aloha":  # jittered, 0.5 to 1.5 intervals, one on average
        assert d.min() >= 0.5 * interval - 0.5 and d.max() <= 1.5 * interval + 0.5
        assert np.mean(d) == pytest.approx(interval, rel=0.1)
    else:
        assert d.min() >= interval and d.max() <= interval + 0.5
