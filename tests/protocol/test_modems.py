"""The robots' modem figures and the plan they share with the channel."""

from __future__ import annotations

import dataclasses
import math

import pytest

from protocol.modems import (
    MODEMS,
    PLAN_SOUND_SPEED_M_S,
    TDMA_GUARD_S,
    ModemPlan,
    ModemSpec,
    modem_for,
)
from protocol.scenario.schema import MODEM_PROFILES, Acoustic
from sim_bridge.acoustic.profiles import PROFILES, profile_for

WORLD = (100.0, 100.0, 100.0)
RATE0 = MODEMS["micromodem-rate0"]


def _datasheet(p: ModemSpec) -> dict:
    return {f.name: getattr(p, f.name) for f in dataclasses.fields(ModemSpec)}


EVERY = Acoustic(profile="s2c", bitrate_bps=500.0, frame_bytes=40, preamble_s=0.3, mac="csma")


@pytest.mark.parametrize("acoustic", [None, EVERY, *(Acoustic(profile=n) for n in MODEM_PROFILES)])
def test_the_water_and_the_robots_agree_on_every_datasheet_figure(acoustic):
    assert _datasheet(profile_for(acoustic)) == _datasheet(modem_for(acoustic))


def test_overrides_and_an_unknown_profile():
    m = modem_for(Acoustic(profile="nanomodem", bitrate_bps=100.0, mac="aloha"))
    assert (m.bitrate_bps, m.mac, m.frame_bytes) == (100.0, "aloha", 64)
    assert modem_for(None) is MODEMS["ideal"]
    with pytest.raises(ValueError, match="'nope'"):
        modem_for(Acoustic(profile="nope"))


def test_every_real_modem_defaults_to_tdma_and_the_ideal_one_to_aloha():
    assert {n: p.mac for n, p in PROFILES.items()} == {
        n: "aloha" if n == "ideal" else "tdma" for n in MODEM_PROFILES
    }


def test_a_slot_holds_a_full_frame_the_longest_propagation_and_the_guard():
    plan = ModemPlan.of(RATE0, 6, WORLD)
    reach = math.hypot(*WORLD) / PLAN_SOUND_SPEED_M_S
    assert plan.reach_s == pytest.approx(reach)
    assert plan.slot_s == pytest.approx(0.5 + 256 / 80 + reach + TDMA_GUARD_S)
    assert plan.cycle_s == pytest.approx(6 * plan.slot_s)
    assert plan.frame_interval_s == plan.cycle_s  # TDMA: one frame a cycle
    aloha = ModemPlan.of(dataclasses.replace(RATE0, mac="aloha"), 6, WORLD)
    assert aloha.frame_interval_s == pytest.approx(2 * aloha.cycle_s)
    assert ModemPlan.of(MODEMS["ideal"], 6, WORLD).frame_interval_s == 0.0
    assert ModemPlan.of(dataclasses.replace(RATE0, tdma_slot_s=9.0), 3, WORLD).cycle_s == 27.0


def test_tdma_start_waits_for_the_slot_and_for_room_in_it():
    plan = ModemPlan(RATE0, robots=3, reach_s=0.1, slot_s=4.0)
    assert plan.tdma_start(1, 0.0, 3.0, 0.1) == 4.0  # before the slot: its start
    assert plan.tdma_start(1, 4.5, 3.0, 0.1) == 4.5  # in it, with room
    assert plan.tdma_start(1, 5.0, 3.0, 0.1) == 16.0  # no room left: the next cycle's
