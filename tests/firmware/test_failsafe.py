"""Failsafe rules: timeouts, actions by severity, trip and clear events."""

from __future__ import annotations

from firmware_py.failsafe import Action, Failsafes
from protocol.messages import FAILSAFE_RULES


def test_gcs_loss_trips_at_five_seconds_only_after_a_heartbeat_was_seen():
    fs = Failsafes.standard()
    assert fs.update(100.0, {"gcs_lost": None}) == []  # never heard: does not apply
    assert fs.update(1.0, {"gcs_lost": 0.0}) == []
    assert fs.update(4.99, {"gcs_lost": 0.0}) == []
    assert fs.update(5.0, {"gcs_lost": 0.0}) == [("gcs_lost", "tripped")]
    assert fs.action is Action.HOLD
    assert fs.update(6.0, {"gcs_lost": 5.9}) == [("gcs_lost", "cleared")]
    assert fs.action is Action.NONE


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


def test_the_rules_are_the_ones_the_status_contract_names():
    assert tuple(Failsafes.standard().rules) == FAILSAFE_RULES
