"""DESIGN.md §2 and §3: a brain knows only its sensors and its modem, and the study
hosts exactly that brain. A whole paper mission in fast time locks both targets."""

from __future__ import annotations

import dataclasses

import msgspec
import numpy as np
import pytest
from helpers import SCENARIOS

from firmware_py.search import BrainConfig, BrainInput, make_brain
from firmware_py.search.brain import Brain
from protocol.scenario import load_scenario
from sim_bridge.study.run import run_one

PAPER = load_scenario(SCENARIOS / "paper.toml")


def test_brain_input_is_only_what_a_robot_senses():
    assert {f.name for f in dataclasses.fields(BrainInput)} == {
        "t",
        "position",  # its own estimate
        "yaw_rad",
        "intensity",  # measured where it is
        "sonar",
        "sonar_max_m",
        "frames",  # what its modem received
    }


def test_brain_config_holds_no_targets_or_obstacles():
    names = {f.name for f in dataclasses.fields(BrainConfig)}
    assert not names & {"targets", "obstacles", "scenario", "truth"}
    assert "world_size_m" in names  # the search box is the mission's, not a secret


def test_brain_replays_identically_from_its_inputs_alone(monkeypatch):
    """Everything a brain does follows from its inputs: fed the same inputs, a fresh
    brain decides the same, so no other path (truth, targets) can reach it."""
    recorded: dict[int, list[tuple[BrainInput, tuple]]] = {}
    configs: dict[int, BrainConfig] = {}
    original = Brain.step

    def recording_step(self, inp):
        out = original(self, inp)
        configs[self.id] = self.cfg
        recorded.setdefault(self.id, []).append((inp, (out.goal.copy(), out.frames, out.stage)))
        return out

    monkeypatch.setattr(Brain, "step", recording_step)
    result = run_one(PAPER, "iabc", seed=3)
    monkeypatch.setattr(Brain, "step", original)
    assert result.success
    for rid in (1, 6):
        fresh = make_brain("iabc", configs[rid])
        for inp, (goal, frames, stage) in recorded[rid]:
            out = fresh.step(inp)
            assert np.array_equal(out.goal, goal) and out.frames == frames and out.stage == stage


@pytest.mark.parametrize("method", ["iabc", "abc", "pso", "lawnmower", "levy"])
def test_one_whole_paper_run_locks_both_targets(method):
    r = run_one(PAPER, method, seed=0)
    assert r.success, r.locked_at_s
    assert all(t is not None and 0 < t <= PAPER.limits.max_time_s for t in r.locked_at_s)
    assert r.capture_iterations > 0


def test_study_run_is_reproducible_by_seed():
    a, b = run_one(PAPER, "iabc", seed=11), run_one(PAPER, "iabc", seed=11)
    assert a.locked_at_s == b.locked_at_s and a.path_length_m == b.path_length_m


def test_the_study_gives_every_brain_the_scenarios_search_settings(monkeypatch):
    tuned = msgspec.structs.replace(
        PAPER,
        search=msgspec.structs.replace(PAPER.search, alliance_size=2, bid_window_s=4.0),
        limits=msgspec.structs.replace(PAPER.limits, max_time_s=5.0),
    )
    configs: list[BrainConfig] = []
    original = Brain.__init__

    def recording_init(self, config, *args, **kwargs):
        configs.append(config)
        original(self, config, *args, **kwargs)

    monkeypatch.setattr(Brain, "__init__", recording_init)
    run_one(tuned, "iabc", seed=0)
    assert len(configs) == len(PAPER.robots)
    assert all(c.params is tuned.search for c in configs)
