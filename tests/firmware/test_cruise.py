"""The cruise (III-A): Boltzmann acceptance, the memory list, and the baselines' walks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from brains import config
from hypothesis import given
from hypothesis import strategies as st

from firmware_py.search import make_brain
from firmware_py.search.boltzmann import TemperatureSchedule, accept, acceptance_probability
from firmware_py.search.cruise import ImprovedRandomWalk, Lawnmower, LevyWalk
from firmware_py.search.evaluation import SignalHistory
from firmware_py.search.knowledge import Knowledge
from firmware_py.search.memory import VisitedCells
from firmware_py.search.types import SearchParams


@given(st.floats(0, 100), st.floats(0.01, 10), st.floats(0, 0.999999))
def test_better_or_equal_moves_are_always_taken(delta, temperature, u):
    assert accept(delta, temperature, u)


@pytest.mark.parametrize(("delta", "temperature"), [(-1.0, 1.0), (-0.5, 0.25), (-2.0, 4.0)])
def test_worse_moves_taken_at_exp_de_over_t(delta, temperature):
    rng = np.random.default_rng(3)
    n = 10_000
    taken = sum(accept(delta, temperature, rng.random()) for _ in range(n))
    p = math.exp(delta / temperature)
    assert acceptance_probability(delta, temperature) == pytest.approx(p)
    assert abs(taken / n - p) < 4 * math.sqrt(p * (1 - p) / n)  # within 4 sigma
    assert taken < n  # the paper's exp(-dE/T) would be > 1 and accept every worse move


def test_temperature_schedule_cools_geometrically_to_its_floor():
    s = TemperatureSchedule(1.0, 0.5, 0.1)
    temps = []
    for _ in range(6):
        temps.append(s.temperature)
        s.cool()
    assert temps == [1.0, 0.5, 0.25, 0.125, 0.1, 0.1]
    s.reset()
    assert s.temperature == 1.0


def _walker(seed=0, cls=ImprovedRandomWalk, **params):
    prm = SearchParams(**params)
    know = Knowledge((100.0, 100.0, 100.0), 0.125)
    mem = VisitedCells((100.0, 100.0, 100.0), prm.memory_cell_m)
    return cls(know, mem, prm, np.random.default_rng(seed)), know, mem


def test_memory_list_is_never_revisited():
    walk, _, mem = _walker()
    p = np.array([50.0, 50.0, 50.0])
    hist = SignalHistory()
    mem.add(p)
    for _ in range(400):
        q = walk.next_goal(p, 0.0, hist)
        assert q not in mem, "a goal in a remembered cell"
        for s in np.linspace(0, 1, 20):  # the robot passes through cells on its way
            mem.add(p + s * (q - p))
        p = q
        if mem.full:
            break
    assert len(mem) > 0.4 * mem.shape[0] * mem.shape[1] * mem.shape[2]  # 400 steps cover much


def test_walk_keeps_clear_of_known_obstacles_as_it_cools():
    walk, know, _ = _walker(seed=5)
    # a wall of sonar returns at x = 55 in front of a robot at x = 50
    for y in np.arange(30, 70, 0.5):
        for z in np.arange(30, 70, 2.0):
            know.add_sonar(np.array([54.0, y, z]), 0.0, (1.0, 10, 10, 10, 10, 10), 10.0)
    p = np.array([50.0, 50.0, 50.0])
    walk.schedule.k = 10_000  # cold
    hist = SignalHistory()
    for _ in range(200):
        q = walk.next_goal(p, 0.0, hist)
        assert not know.path_blocked(p, q, know.radius + 0.5)
    assert walk.rejected > 0  # near-hazard proposals were refused


def test_the_walk_cools_by_t_decay_per_accepted_step_and_a_new_cruise_starts_hot():
    walk, _, mem = _walker(seed=4, t0=2.0, t_decay=0.8, t_min=0.1)
    p = np.array([50.0, 50.0, 50.0])
    temps = [walk.schedule.temperature]
    for _ in range(12):
        accepted = walk.proposed - walk.rejected
        q = walk.next_goal(p, 0.0, SignalHistory())
        if walk.proposed - walk.rejected > accepted:  # an accepted step, not a fallback
            temps.append(walk.schedule.temperature)
        mem.add(q)
        p = q
    assert len(temps) > 8
    assert temps == pytest.approx([max(0.1, 2.0 * 0.8**k) for k in range(len(temps))])
    walk.reset()
    assert walk.schedule.temperature == 2.0


def test_levy_steps_are_heavy_tailed():
    walk, _, _ = _walker(seed=2, cls=LevyWalk)
    p = np.array([50.0, 50.0, 50.0])
    steps = [
        float(np.linalg.norm(walk.next_goal(p, 0.0, SignalHistory()) - p)) for _ in range(2000)
    ]
    assert min(steps) >= SearchParams().step_min_m - 1e-9  # from mid-box no wall cuts one short
    assert np.percentile(steps, 99) > 3 * np.median(steps)


def test_lawnmower_lanes_cover_the_box_and_are_split_among_the_robots():
    prm = SearchParams()
    radius = 100 / 3.4
    roster = (1, 2, 3, 4, 5, 6)
    starts = []
    all_points = []
    for rid in roster:
        know = Knowledge((100.0, 100.0, 100.0), 0.125)
        mem = VisitedCells((100.0, 100.0, 100.0), 10.0)
        lm = Lawnmower(know, mem, prm, np.random.default_rng(0), robot_id=rid, roster=roster,
                       notice_radius_m=radius)  # fmt: skip
        starts.append(tuple(lm.waypoints[0][1:]))
        all_points = lm.waypoints
    assert len(set(starts)) == len(roster)  # each robot starts on its own lane
    # every point of the box's y-z section is within the notice radius of some lane
    lanes = {tuple(w[1:]) for w in all_points}
    grid = np.stack(np.meshgrid(np.linspace(0, 100, 21), np.linspace(0, 100, 21)), -1).reshape(
        -1, 2
    )
    d = np.min(np.linalg.norm(grid[:, None, :] - np.array(list(lanes))[None], axis=2), axis=1)
    assert d.max() <= radius


def test_cruising_brain_steps_without_frames_or_readings():
    b = make_brain("iabc", config(1, (1,)))
    from firmware_py.search import BrainInput

    out = b.step(BrainInput(0.0, np.array([10.0, 10.0, 10.0]), 0.0, None, None, 10.0))
    assert out.goal.shape == (3,)
    assert out.stage.name == "CRUISE"
