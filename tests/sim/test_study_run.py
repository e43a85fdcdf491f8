"""The figures a study run reports of itself, against the truth it ran on."""

from __future__ import annotations

from pathlib import Path

import msgspec
import numpy as np

from protocol.scenario import Robot, load_scenario, radius_for
from sim_bridge.study.run import RunOptions, run_one

PAPER = Path(__file__).resolve().parents[2] / "scenarios" / "paper.toml"


def test_a_target_is_in_range_when_a_robot_first_comes_within_the_notice_radius():
    sc = load_scenario(PAPER)
    r = run_one(sc, "iabc", 1, RunOptions(dt_s=1.0, trace_every_s=1.0))
    assert r.success
    notice_r = radius_for(sc.signal.notice, sc.signal)
    trace = np.asarray(r.trace)  # one row a second, from t = 0
    for k, target in enumerate(sc.targets):
        near = np.linalg.norm(trace - target.position_m, axis=2).min(axis=1) <= notice_r
        first = float(np.argmax(near))
        assert near.any() and r.in_range_at_s[k] == first
        assert r.in_range_at_s[k] <= r.locked_at_s[k]  # noticed and locked only after


def test_a_robot_launched_near_a_target_has_it_in_range_at_once():
    sc = load_scenario(PAPER)
    x, y, z = sc.targets[0].position_m
    robots = (Robot(id=sc.robots[0].id, position_m=(x + 5.0, y, z)), *sc.robots[1:])
    r = run_one(msgspec.structs.replace(sc, robots=robots), "iabc", 1, RunOptions(dt_s=1.0))
    assert r.in_range_at_s[0] == 0.0
    assert r.in_range_at_s[1] is None or r.in_range_at_s[1] > 0.0
