"""Failsafe rules: timeouts, actions by severity, trip and clear events."""

from __future__ import annotations

import pytest

from firmware_py.failsafe import Action, Failsafes
from protocol.messages import FailsafeCounts
from protocol.scenario import FailsafeTimeouts


def test_gcs_loss_trips_at_five_seconds_only_after_a_heartbeat_was_seen():
    fs = Failsafes.standard()
    assert fs.update(100.0, {"gcs_lost": None}) == []  # never heard: does not apply
    assert fs.update(1.0, {"gcs_lost": 0.0}) == []
    assert fs.update(4.99, {"gcs_lost": 0.0}) == []
    assert fs.update(5.0, {"gcs_lost": 0.0}) == [("gcs_lost", "tripped")]
    assert fs.action is Action.HOLD
    assert fs.update(6.0, {"gcs_lost": 5.9}) == [("gcs_lost", "cleared")]
    assert fs.action is Action.NONE


# The documented defaults (README, scenario [failsafe]): a change to any of them, in
# FailsafeTimeouts or in the rule table, fails here.
DEFAULTS = [
    ("gcs_lost", 5.0, Action.HOLD),
    ("ekf", 2.0, Action.SURFACE),
    ("esc", 0.5, Action.SURFACE),
    ("sensor", 1.0, Action.STOP),
    ("stall", 2.0, Action.STOP),
]


@pytest.mark.parametrize(("name", "timeout_s", "action"), DEFAULTS, ids=[d[0] for d in DEFAULTS])
def test_each_rule_trips_at_exactly_its_default_timeout_and_not_before(name, timeout_s, action):
    fs = Failsafes.standard()
    last_ok = 100.0
    assert fs.update(last_ok + timeout_s - 0.01, {name: last_ok}) == []
    assert fs.action is Action.NONE
    assert fs.update(last_ok + timeout_s, {name: last_ok}) == [(name, "tripped")]
    assert fs.active == [name] and fs.action is action


def test_the_timeouts_come_from_the_scenario_table():
    to = FailsafeTimeouts(ekf_timeout_s=7.0, esc_timeout_s=0.25, stall_timeout_s=3.5)
    rules = Failsafes.standard(timeouts=to).rules
    assert (rules["ekf"].timeout_s, rules["esc"].timeout_s, rules["stall"].timeout_s) == (
        7.0,
        0.25,
        3.5,
    )


def test_the_most_severe_action_wins():
    fs = Failsafes.standard(gcs_loss_action=Action.SURFACE)
    fs.update(10.0, {"gcs_lost": 0.0, "ekf": 10.0, "sensor": 8.5})
    assert set(fs.active) == {"gcs_lost", "sensor"}
    assert fs.action is Action.STOP
    fs.update(10.1, {"gcs_lost": 0.0, "ekf": 10.1, "sensor": 10.1})
    assert fs.action is Action.SURFACE


def test_each_trip_and_clear_is_reported_once():
    fs = Failsafes.standard()
    events = []
    for t, last_ok in ((3.0, 0.0), (3.1, 0.0), (3.2, 0.0), (4.0, 4.0), (7.0, 4.0), (7.1, 4.0)):
        events += fs.update(t, {"ekf": last_ok})
    assert events == [("ekf", "tripped"), ("ekf", "cleared"), ("ekf", "tripped")]


def test_a_rule_not_fed_keeps_its_state():
    # the loop feeds the rules on agent time, the stall watchdog feeds `stall` on wall time
    fs = Failsafes.standard()
    assert fs.update(1000.0, {"stall": 990.0}) == [("stall", "tripped")]
    assert fs.update(5.0, {"ekf": 5.0, "sensor": 5.0}) == []
    assert fs.active == ["stall"]
    assert fs.update(1000.1, {"stall": 1000.1}) == [("stall", "cleared")]


def test_the_rules_are_the_ones_the_status_contract_names():
    assert tuple(Failsafes.standard().rules) == FailsafeCounts.__struct_fields__
