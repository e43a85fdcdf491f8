"""Eq. 1, clipped in distance (DESIGN.md §3), and its inverse: one definition, its edges,
and the robots' SignalModel giving the very same values."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers import SCENARIOS

from firmware_py.search import SignalModel
from protocol.scenario import load_scenario
from protocol.scenario.signal_model import intensity, intensity_at, radius_for

SIGNAL = load_scenario(SCENARIOS / "paper.toml").signal
# DIS_min above 1 m, so the I_max plateau and the 1/d branch do not meet at DIS_min
OFFSET = SignalModel(i_max=100.0, i_min=0.5, dis_min_m=2.0, dis_max_m=30.0, notice=3.4, lock=40.0)
JUST_ABOVE_MIN = math.nextafter(OFFSET.dis_min_m, math.inf)
JUST_ABOVE_MAX = math.nextafter(OFFSET.dis_max_m, math.inf)


@pytest.mark.parametrize(
    ("d", "s"),
    [
        (0.0, 100.0),  # at the source
        (2.0, 100.0),  # d = DIS_min: the plateau
        (JUST_ABOVE_MIN, 100.0 / JUST_ABOVE_MIN),  # the 1/d branch starts right after
        (10.0, 10.0),
        (30.0, 100.0 / 30.0),  # d = DIS_max: still 1/d
        (JUST_ABOVE_MAX, 0.5),  # beyond DIS_max: I_min
        (1e6, 0.5),
    ],
)
def test_eq1_at_its_edges(d, s):
    assert intensity_at(d, OFFSET) == s
    assert OFFSET.at(d) == s
    assert intensity([d], OFFSET)[0] == s


def test_array_form_is_the_scalar_form_elementwise():
    d = np.random.default_rng(0).uniform(0.0, 60.0, (7, 3))
    d[0, :2] = SIGNAL.dis_min_m, SIGNAL.dis_max_m
    got = intensity(d, SIGNAL)
    assert got.shape == d.shape and got.dtype == np.float64
    assert got.tolist() == [[intensity_at(x, SIGNAL) for x in row] for row in d.tolist()]
    assert intensity(12.5, SIGNAL).shape == ()


@pytest.mark.parametrize(
    ("level", "r"),
    [
        (0.5, math.inf),  # <= I_min: met everywhere
        (0.4, math.inf),
        (0.6, 30.0),  # just above I_min: as far as the 1/d branch goes, DIS_max
        (100.0 / 30.0, 30.0),
        (10.0, 10.0),
        (50.0, 2.0),  # I_max / level inside DIS_min: the plateau's edge
        (100.0, 2.0),  # = I_max
        (100.5, 0.0),  # above I_max: nowhere
    ],
)
def test_radius_at_its_edges(level, r):
    assert radius_for(level, OFFSET) == pytest.approx(r)
    assert OFFSET.radius(level) == radius_for(level, OFFSET)


def test_radius_inverts_eq1_between_the_edges():
    for level in np.linspace(SIGNAL.notice, SIGNAL.lock, 17):
        r = radius_for(float(level), SIGNAL)
        assert intensity_at(r, SIGNAL) == pytest.approx(level)
        assert intensity_at(r * 1.01, SIGNAL) < level
