"""The cruise (III-A): Boltzmann acceptance, the memory list, and the baselines' walks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from brains import config
from helpers import SCENARIOS
from hypothesis import given
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment

from firmware_py.search import make_brain
from firmware_py.search.boltzmann import TemperatureSchedule, accept, acceptance_probability
from firmware_py.search.cruise import ImprovedRandomWalk, Lawnmower, LevyWalk, PaperRandomWalk
from firmware_py.search.evaluation import SignalHistory
from firmware_py.search.knowledge import Knowledge
from firmware_py.search.memory import VisitedCells
from firmware_py.search.types import SearchParams
from protocol.scenario import load_scenario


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


NOTICE_M = 29.4  # the paper scenario's notice radius


def _walker(seed=0, cls=ImprovedRandomWalk, **params):
    prm = SearchParams(**params)
    know = Knowledge((100.0, 100.0, 100.0), 0.125)
    mem = VisitedCells((100.0, 100.0, 100.0), prm.memory_cell_m)
    return cls(know, mem, prm, np.random.default_rng(seed), notice_radius_m=NOTICE_M), know, mem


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


def _levy_steps(n, seed=2, size=10_000.0):
    """Step lengths from mid-box in a box so large that no wall or cap cuts the tail."""
    prm = SearchParams(memory_cell_m=100.0)
    know = Knowledge((size,) * 3, 0.125)
    walk = LevyWalk(know, VisitedCells((size,) * 3, 100.0), prm, np.random.default_rng(seed),
                    notice_radius_m=NOTICE_M)  # fmt: skip
    p = np.full(3, size / 2)
    return np.array([np.linalg.norm(walk.next_goal(p, 0.0, SignalHistory()) - p) for _ in range(n)])


def test_levy_steps_follow_mu_2():
    steps = _levy_steps(20_000)
    assert steps.min() >= SearchParams().step_min_m - 1e-9
    # P(l > x) ~ x^-(mu - 1): slope -1 on log-log over 5 to 150 step_min (mu = 2.5 gives
    # -1.5, mu = 1.5 gives -0.5)
    xs = SearchParams().step_min_m * np.geomspace(5, 150, 12)
    survival = [(steps > x).mean() for x in xs]
    slope = np.polyfit(np.log(xs), np.log(survival), 1)[0]
    assert -1.15 < slope < -0.85


def test_levy_steps_are_capped_at_the_box_diagonal():
    walk, know, _ = _walker(seed=2, cls=LevyWalk)
    longest = float(np.linalg.norm(know.size))
    draws = [walk._step() for _ in range(5000)]
    assert max(draws) == pytest.approx(longest)  # mu = 2 reaches the cap within 5000 draws


def test_levy_skips_remembered_cells_and_falls_back_to_the_nearest_unvisited():
    walk, _, mem = _walker(seed=3, cls=LevyWalk)
    p = np.array([50.0, 50.0, 50.0])
    mem.add_sensed(p, 30.0)
    for _ in range(200):
        assert walk.next_goal(p, 0.0, SignalHistory()) not in mem
    # every cell but one far corner remembered: any goal is in that cell
    free = np.array([95.0, 95.0, 5.0])
    for c in np.indices(mem.shape).reshape(3, -1).T:
        centre = (c + 0.5) * mem.cell_m
        if mem.cell(centre) != mem.cell(free):
            mem.add(centre)
    for _ in range(20):
        assert mem.cell(walk.next_goal(p, 0.0, SignalHistory())) == mem.cell(free)


def test_only_the_paper_walk_keeps_its_memory_to_itself():
    assert not PaperRandomWalk.shares_memory
    assert ImprovedRandomWalk.shares_memory and LevyWalk.shares_memory
    assert Lawnmower.shares_memory


def test_the_paper_walk_stays_put_when_every_draw_is_remembered():
    p = np.array([50.0, 50.0, 50.0])
    paper, know, mem = _walker(seed=1, cls=PaperRandomWalk)
    ours, know2, mem2 = _walker(seed=1)
    for k, m in ((know, mem), (know2, mem2)):
        m.add_sensed(p, SearchParams().step_max_m + 20.0)  # every draw of Eq. 4 remembered
        k.add_peer(2, 0.0, np.array([90.0, 90.0, 90.0]))  # a peer, which only ours consults
    for _ in range(5):
        assert np.array_equal(paper.next_goal(p, 0.0, SignalHistory()), p)  # Eq. 7: p stays p
    assert paper.proposed == 0
    q = ours.next_goal(p, 0.0, SignalHistory())
    assert q not in mem2 and np.linalg.norm(q - p) > SearchParams().step_max_m  # a new cell


def test_the_paper_walk_remembers_the_positions_it_was_at_and_never_steps_back_to_one():
    walk, _, mem = _walker(seed=2, cls=PaperRandomWalk)
    p = np.array([50.0, 50.0, 50.0])
    been = [mem.cell(p)]
    for _ in range(150):
        q = walk.next_goal(p, 0.0, SignalHistory())
        assert p in mem  # L gains each position p_i
        if not np.array_equal(q, p):
            assert mem.cell(q) not in been
            been.append(mem.cell(q))
        p = q
    assert len(been) > 60  # with L its own positions, Eq. 4 finds fresh cells
    walk.next_goal(p, 0.0, SignalHistory())
    assert len(mem) == len(been)  # L holds these and nothing else


def test_the_paper_walk_starts_its_list_afresh_when_it_holds_every_cell():
    walk, _, mem = _walker(cls=PaperRandomWalk)
    for c in np.indices(mem.shape).reshape(3, -1).T:
        mem.add((c + 0.5) * mem.cell_m)
    p = np.array([50.0, 50.0, 50.0])
    assert np.array_equal(walk.next_goal(p, 0.0, SignalHistory()), p)
    assert len(mem) == 0
    assert not np.array_equal(walk.next_goal(p, 0.0, SignalHistory()), p)


def test_the_paper_walk_accepts_at_one_temperature():
    walk, _, mem = _walker(seed=4, cls=PaperRandomWalk, t0=2.0, t_decay=0.5, t_min=0.1)
    p = np.array([50.0, 50.0, 50.0])
    for _ in range(10):
        q = walk.next_goal(p, 0.0, SignalHistory())
        mem.add(q)
        p = q
    assert walk.proposed - walk.rejected >= 8
    assert walk.schedule.temperature == 2.0  # the text names one T and no cooling


def test_the_paper_walk_draws_as_ours_does():
    ours, _, _ = _walker(seed=6)
    paper, _, _ = _walker(seed=6, cls=PaperRandomWalk)
    p = np.array([50.0, 50.0, 50.0])
    q = ours.next_goal(p, 0.0, SignalHistory())
    assert np.array_equal(paper.next_goal(p, 0.0, SignalHistory()), q)  # hot: same first step


# --- the lawnmower
RADIUS = 100 / 3.4  # the paper's notice radius: 3 x 3 lanes in a 100 m cube


def _mowers(starts, size=(100.0, 100.0, 100.0), radius=RADIUS, roster=None):
    roster = roster or tuple(range(1, len(starts) + 1))
    launch = tuple(tuple(map(float, s)) for s in starts)
    return [_mower(size, rid, roster, radius, launch) for rid in roster]


def _mower(size, rid, roster, radius=RADIUS, launch=()):
    return Lawnmower(
        Knowledge(size, 0.125), VisitedCells(size, 10.0), SearchParams(), np.random.default_rng(0),
        robot_id=rid, roster=roster, notice_radius_m=radius, launch_positions_m=launch,
    )  # fmt: skip


def _own(lm):
    """The lanes (y, z) of a robot's own block, in its sweep order."""
    n = len(lm.blocks[lm.block]) if lm.block >= 0 else 0
    return [tuple(w[1:]) for w in lm.waypoints[: 2 * n : 2]]


def _entry(p, block):
    ends = np.concatenate([block[0], block[-1]])
    return float(np.min(np.linalg.norm(ends - p, axis=1)))


def _launches(name):
    return [r.position_m for r in load_scenario(SCENARIOS / name).robots]


def test_lawnmower_gives_each_robot_of_a_row_the_block_at_its_feet():
    # a slab of six lanes along x (y = 8.3 ... 91.7, z = 5), three blocks of two lanes;
    # robots launched in a row along y, their ids not in the blocks' order
    size = (100.0, 100.0, 10.0)
    mowers = _mowers([(1.0, 91.0, 5.0), (1.0, 8.0, 5.0), (99.0, 42.0, 5.0)], size, radius=12.0)
    assert [lm.block for lm in mowers] == [2, 0, 1]
    x0, x1 = 0.125, 99.875
    ys = [8, 25, 42, 58, 75, 92]
    route = [[(w[0], round(w[1])) for w in lm.waypoints[:4]] for lm in mowers]
    assert route[0] == [(x0, ys[5]), (x1, ys[5]), (x1, ys[4]), (x0, ys[4])]  # block reversed
    assert route[1] == [(x0, ys[0]), (x1, ys[0]), (x1, ys[1]), (x0, ys[1])]
    assert route[2] == [(x1, ys[2]), (x0, ys[2]), (x0, ys[3]), (x1, ys[3])]  # from the x1 end


@pytest.mark.parametrize("name", ["paper.toml", "swarm12.toml"])
def test_lawnmower_own_blocks_cover_every_lane_once_at_least_total_distance(name):
    starts = _launches(name)
    mowers = _mowers(starts)
    lanes = [tuple(ends[0, 1:]) for ends in mowers[0].lanes]
    own = [lane for lm in mowers for lane in _own(lm)]
    assert sorted(own) == sorted(lanes)  # each lane once, in its owner's block
    owned = [lm.block for lm in mowers if lm.block >= 0]
    assert sorted(owned) == list(range(len(mowers[0].blocks)))
    # the assignment is optimal: no other brings the robots nearer their blocks in total
    cost = np.array([[_entry(s, b) for b in mowers[0].blocks] for s in np.asarray(starts)])
    rows, cols = linear_sum_assignment(cost)
    total = sum(cost[i, lm.block] for i, lm in enumerate(mowers) if lm.block >= 0)
    assert total == pytest.approx(cost[rows, cols].sum())


def test_lawnmower_first_waypoint_is_the_nearer_end_of_its_block():
    starts = np.asarray(_launches("paper.toml"))
    for s, lm in zip(starts, _mowers(starts), strict=True):
        block = lm.blocks[lm.block]
        assert np.linalg.norm(lm.waypoints[0] - s) == pytest.approx(_entry(s, block))
        assert tuple(lm.waypoints[0][1:]) in {tuple(block[0, 0, 1:]), tuple(block[-1, 0, 1:])}


def test_lawnmower_lanes_alternate_without_a_return_to_x0():
    for lm in _mowers(_launches("paper.toml")):
        for k in range(0, len(lm.waypoints), 2):
            a, b = lm.waypoints[k], lm.waypoints[k + 1]
            assert a[0] != b[0] and np.array_equal(a[1:], b[1:])  # a lane runs along x
        n = len(lm.blocks[lm.block])
        for k in range(1, 2 * n - 1, 2):  # within the block, lane k+1 starts where k ended
            assert lm.waypoints[k][0] == lm.waypoints[k + 1][0]
        # after its own block a robot sweeps every other block too
        assert len(lm.waypoints) == 2 * sum(len(b) for b in lm.blocks)


def test_lawnmower_then_helps_with_the_nearest_unswept_block():
    for lm in _mowers(_launches("paper.toml")):
        here, left, k = None, list(range(len(lm.blocks))), 0
        while left:  # walk the plan block by block
            block = next(b for b in left if tuple(lm.waypoints[k][1:]) in _ends(lm.blocks[b]))
            if here is not None:  # the block entered is the nearest one left
                nearest = min(_entry(here, lm.blocks[b]) for b in left)
                assert np.linalg.norm(lm.waypoints[k] - here) == pytest.approx(nearest)
            left.remove(block)
            k += 2 * len(lm.blocks[block])
            here = lm.waypoints[k - 1]


def _ends(block):
    return {tuple(block[0, 0, 1:]), tuple(block[-1, 0, 1:])}


def test_lawnmower_robots_launched_together_get_disjoint_blocks_in_roster_order():
    mowers = _mowers([(1.0, 1.0, 1.0)] * 6, roster=(4, 9, 2, 7, 1, 3))
    assert [lm.block for lm in mowers] == [0, 1, 2, 3, 4, 5]  # a tie: roster order decides
    assert len({lane for lm in mowers for lane in _own(lm)}) == 9


def test_lawnmower_without_launch_positions_splits_by_id_from_where_it_is():
    size = (100.0, 100.0, 100.0)
    lm = _mower(size, 8, (5, 2, 8))
    assert lm.block == 2  # the highest id, the last block
    p = np.array([99.0, 99.0, 99.0])
    first = lm.next_goal(p, 0.0, SignalHistory())
    assert np.linalg.norm(first - p) == pytest.approx(_entry(p, lm.blocks[2]))
    assert np.array_equal(lm.next_goal(p, 0.0, SignalHistory()), lm.waypoints[1])


def test_lawnmower_lanes_cover_the_box():
    # every point of the box's y-z section is within the notice radius of some lane
    lanes = [ends[0, 1:] for ends in _mowers([(1.0, 1.0, 1.0)])[0].lanes]
    grid = np.stack(np.meshgrid(np.linspace(0, 100, 21), np.linspace(0, 100, 21)), -1).reshape(
        -1, 2
    )
    d = np.min(np.linalg.norm(grid[:, None, :] - np.array(lanes)[None], axis=2), axis=1)
    assert d.max() <= RADIUS


def test_cruising_brain_steps_without_frames_or_readings():
    b = make_brain("iabc", config(1, (1,)))
    from firmware_py.search import BrainInput

    out = b.step(BrainInput(0.0, np.array([10.0, 10.0, 10.0]), 0.0, None, None, 10.0))
    assert out.goal.shape == (3,)
    assert out.stage.name == "CRUISE"


def test_our_walk_leaves_the_ground_a_peer_heads_for_and_the_paper_walk_does_not():
    p = np.array([50.0, 50.0, 50.0])
    goal = np.array([60.0, 50.0, 50.0])  # a peer heading 10 m off
    clearance = SearchParams().peer_goal_fraction * NOTICE_M
    for cls in (ImprovedRandomWalk, LevyWalk):
        walk, know, _ = _walker(seed=4, cls=cls)
        know.add_peer(2, 0.0, np.array([90.0, 90.0, 90.0]), goal)
        goals = [walk.next_goal(p, 1.0, SignalHistory()) for _ in range(100)]
        assert min(np.linalg.norm(q - goal) for q in goals) >= clearance, cls.__name__
        # once the report is older than peer_memory_s, that ground is free again
        late = 1.0 + SearchParams().peer_memory_s + 1.0
        again = [walk.next_goal(p, late, SignalHistory()) for _ in range(100)]
        assert min(np.linalg.norm(q - goal) for q in again) < clearance, cls.__name__
    walk, know, _ = _walker(seed=4, peer_goal_fraction=0.0)
    know.add_peer(2, 0.0, np.array([90.0, 90.0, 90.0]), goal)
    off = [walk.next_goal(p, 1.0, SignalHistory()) for _ in range(100)]
    assert min(np.linalg.norm(q - goal) for q in off) < clearance  # 0: the rule is off
    paper, know, _ = _walker(seed=4, cls=PaperRandomWalk)
    know.add_peer(2, 0.0, np.array([90.0, 90.0, 90.0]), goal)
    steps = [paper.next_goal(p, 1.0, SignalHistory()) for _ in range(100)]
    assert min(np.linalg.norm(q - goal) for q in steps) < clearance  # it heeds no peer
