"""Method names: a base method, an optional pre-screen switch, then an optional modem off."""

from __future__ import annotations

import pytest
from brains import KEYS, Net, config

from firmware_py.search import METHODS, BrainInput, make_brain, modem_on, parse_method
from firmware_py.search.cruise import Lawnmower
from firmware_py.search.types import RobotFlag
from protocol import acoustic as ac


@pytest.mark.parametrize(
    ("name", "parsed", "modem"),
    [
        ("iabc", ("iabc", None), True),
        ("solo", ("solo", None), False),
        ("lawnmower+solo", ("lawnmower", None), False),
        ("abc+prescreen+solo", ("abc", True), False),
        ("abc+noprescreen", ("abc", False), True),
    ],
)
def test_a_name_gives_its_method_switch_and_modem(name, parsed, modem):
    assert parse_method(name) == parsed
    assert modem_on(name) is modem


@pytest.mark.parametrize(
    "name", ["solo+solo", "iabc+solo+solo", "iabc+solo+prescreen", "nope+solo", "+solo", ""]
)
def test_a_bad_name_is_refused_naming_the_choices(name):
    with pytest.raises(ValueError, match=r"unknown method .*one of iabc-paper, iabc.*\+solo"):
        parse_method(name)


@pytest.mark.parametrize("method", [m for m in METHODS if METHODS[m].modem])
def test_with_its_modem_off_a_method_sends_nothing_and_hears_nothing(method):
    sends = Net({1: (10.0, 10.0, 10.0), 2: (12.0, 10.0, 10.0)}, method=method)
    deaf = Net({1: (10.0, 10.0, 10.0), 2: (12.0, 10.0, 10.0)}, method=method + "+solo")
    for net in (sends, deaf):
        net.run(30.0, intensity={1: 4.0})  # robot 1 notices: an auction opens
    assert sends.sent and not deaf.sent
    status = KEYS.encode(
        ac.Status(1, 0, (10.0, 10.0, 10.0), ac.Stage.CRUISE, ac.StatusFlag(0)), 0.0
    )
    for net, counted in ((sends, 1), (deaf, 0)):
        brain = make_brain(method + ("" if net is sends else "+solo"), config(2, [1, 2]))
        brain.step(BrainInput(t=0.0, position=(12.0, 10.0, 10.0), yaw_rad=0.0, intensity=0.0,
                              sonar=None, sonar_max_m=10.0, frames=(status,)))  # fmt: skip
        assert brain.counters.frames_in == counted


def test_with_its_modem_off_a_noticer_waits_for_no_bids():
    """Nobody can bid to a robot whose modem is off: it forms alliances of one, starting
    its capture at once instead of waiting out a bid window and re-opening auctions."""
    flags = {}
    for method in ("iabc", "solo"):
        net = Net({1: (10.0, 10.0, 10.0), 2: (12.0, 10.0, 10.0)}, method=method)
        assert net.brains[1].cfg.params.alliance_size == 3
        net.run(1.5, intensity={1: 4.0})  # robot 1 notices; the bid window is 3 s
        flags[method] = net.brains[1].flag
    assert flags == {"iabc": RobotFlag.FOUND, "solo": RobotFlag.SEARCHING}


def test_the_modem_off_keeps_the_method_s_cruise_and_capture():
    brain = make_brain("lawnmower+solo", config(1, [1, 2]))
    assert isinstance(brain.cruise, Lawnmower) and not brain.modem
