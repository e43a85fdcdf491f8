"""Cooperative capture (III-C): greedy selection, the Limit rule, Eq. 12, Eq. 11, and
the readings-based location selection."""

from __future__ import annotations

import math

import numpy as np
import pytest
from brains import PAPER_SIGNAL
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_py.search import roulette
from firmware_py.search.capture import ImprovedABC, ParticleSwarm, StandardABC, karaboga_fit
from firmware_py.search.knowledge import Knowledge
from firmware_py.search.surrogate import Readings
from firmware_py.search.types import SearchParams


def make(cls=ImprovedABC, robot_id=1, seed=0, **params):
    know = Knowledge((100.0, 100.0, 100.0), 0.125)
    rng = np.random.default_rng(seed)
    centre = np.array([50.0, 50.0, 50.0])
    return cls(robot_id, know, SearchParams(**params), rng, PAPER_SIGNAL, centre, 29.4)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-3, 100), min_size=1, max_size=40), st.integers(0, 1000))
def test_greedy_selection_never_lowers_the_remembered_fitness(values, seed):
    cap = make(seed=seed, limit=10_000)  # no abandonment: greedy only
    cap.start(np.array([50.0, 50.0, 50.0]), 1.0, 0.0)
    best = 1.0
    p = np.array([50.0, 50.0, 50.0])
    for i, fit in enumerate(values):
        q = cap.next_candidate(p, float(i))
        cap.measured(q, fit, float(i))
        best = max(best, fit)
        assert cap.own.fitness == best
        p = q


def test_abandonment_after_exactly_limit_failures():
    limit = 3
    cap = make(limit=limit)
    cap.start(np.array([50.0, 50.0, 50.0]), 5.0, 0.0)
    cap.on_share(2, (60.0, 50.0, 50.0), 20.0, 0, 0.0)  # a better peer: mine is not the best
    cap.on_share(3, (40.0, 50.0, 50.0), 1.0, 0, 0.0)
    p = np.array([50.0, 50.0, 50.0])
    roles = []
    for i in range(limit + 1):
        q = cap.next_candidate(p, 1.0 + i)
        roles.append(cap.role)
        cap.measured(q, 0.0, 1.0 + i)  # never better
    assert cap.own.trials == 0  # the scout's measurement replaced the abandoned source
    assert roles[:limit] != ["scout"] * limit and "scout" not in roles[:limit]
    assert roles[limit] == "scout"


def test_the_best_source_is_never_abandoned():
    cap = make(limit=2)
    cap.start(np.array([50.0, 50.0, 50.0]), 30.0, 0.0)
    cap.on_share(2, (60.0, 50.0, 50.0), 5.0, 0, 0.0)
    p = np.array([50.0, 50.0, 50.0])
    for i in range(6):
        q = cap.next_candidate(p, 1.0 + i)
        assert cap.role != "scout"
        cap.measured(q, 0.0, 1.0 + i)
    assert cap.own.fitness == 30.0


def test_roulette_frequencies_follow_eq12():
    fit = [1.0, 2.0, 3.0, 4.0]
    rng = np.random.default_rng(0)
    n = 40_000
    counts = np.bincount([roulette.choose(fit, rng) for _ in range(n)], minlength=4)
    expected = np.array(fit) / sum(fit)
    assert roulette.probabilities(fit) == pytest.approx(expected)
    assert np.all(np.abs(counts / n - expected) < 4 * np.sqrt(expected * (1 - expected) / n))


@pytest.mark.parametrize("cls", [ImprovedABC, StandardABC])
def test_onlookers_follow_a_source_chosen_by_eq12(cls):
    # Robot 4 holds the worst source: an onlooker. The sources it may follow are 1's and
    # 2's (I-ABC: the top half by fitness; ABC: the employed, the first half by id).
    cap = make(cls, robot_id=4, abc_candidates=1, limit=10_000)
    cap.start(np.array([50.0, 50.0, 50.0]), 0.5, 0.0)
    for src, x, fit in ((1, 20.0, 9.0), (2, 80.0, 1.0), (3, 50.0, 0.8)):
        cap.on_share(src, (x, 50.0, 50.0), fit, 0, 0.0)
    n = 4000
    xs = []
    for _ in range(n):
        xs.append(cap._propose(cap.own.position, 1.0)[0])
        assert cap.role == "onlooker"
    # Eq. 11 moves a candidate symmetrically about the source it follows, so the mean
    # candidate is the roulette's mean source: near 1's (x = 20), not midway as a
    # uniform choice would put it.
    w = [9.0, 1.0] if cls is ImprovedABC else [karaboga_fit(9.0), karaboga_fit(1.0)]
    expected = (20.0 * w[0] + 80.0 * w[1]) / sum(w)
    assert abs(np.mean(xs) - expected) < 4 * np.std(xs) / math.sqrt(n)
    assert expected < 35.0


def test_roulette_with_non_positive_fitness_keeps_order_and_gives_everyone_a_chance():
    p = roulette.probabilities([-1.0, 0.0, 2.0])
    assert p[0] < p[1] < p[2]
    assert p[0] > 0
    assert roulette.probabilities([0.0, 0.0]) == pytest.approx([0.5, 0.5])


def test_roles_follow_fitness_each_iteration():
    cap = make(robot_id=1, abc_candidates=1)
    cap.start(np.array([50.0, 50.0, 50.0]), 2.0, 0.0)
    cap.on_share(2, (55.0, 50.0, 50.0), 10.0, 0, 0.0)
    cap.on_share(3, (45.0, 50.0, 50.0), 8.0, 0, 0.0)
    p = np.array([50.0, 50.0, 50.0])
    cap.next_candidate(p, 1.0)
    assert cap.role == "onlooker"  # lowest of three: a backup bee
    cap.measured(p, 12.0, 1.0)  # now the best
    cap.next_candidate(p, 2.0)
    assert cap.role == "employed"


def test_eq11_candidate_lies_between_base_and_mirror_of_partner():
    cap = make(abc_candidates=1, abc_step_m=100.0)
    cap.step = 100.0
    base, partner = np.array([50.0, 50.0, 50.0]), np.array([54.0, 47.0, 50.0])
    cap.start(base, 10.0, 0.0)
    cap.on_share(2, tuple(partner), 1.0, 0, 0.0)
    for i in range(200):
        q = cap._propose(base, 1.0)
        lo = np.minimum(base - np.abs(base - partner), base + np.abs(base - partner))
        hi = np.maximum(base - np.abs(base - partner), base + np.abs(base - partner))
        assert np.all(q >= lo - 1e-9) and np.all(q <= hi + 1e-9), i


def test_standard_abc_perturbs_one_dimension():
    cap = make(StandardABC, abc_step_m=100.0)
    cap.step = 100.0
    base = np.array([50.0, 50.0, 50.0])
    cap.start(base, 10.0, 0.0)
    cap.on_share(2, (54.0, 47.0, 41.0), 1.0, 0, 0.0)
    for _ in range(100):
        q = cap._propose(base, 1.0)
        assert np.count_nonzero(q != base) <= 1


def test_karaboga_fitness_mapping():
    assert karaboga_fit(5.0) == pytest.approx(6.0)  # cost f = -5 < 0: 1 + |f|
    assert karaboga_fit(-1.0) == pytest.approx(0.5)  # cost f = 1: 1 / (1 + f)


def test_pso_uses_the_constriction_weights():
    assert (ParticleSwarm.w, ParticleSwarm.c1, ParticleSwarm.c2) == (0.7298, 1.4962, 1.4962)


def test_candidates_stay_within_one_step():
    cap = make(abc_step_m=4.0)
    cap.start(np.array([50.0, 50.0, 50.0]), 4.0, 0.0)
    cap.on_share(2, (90.0, 10.0, 50.0), 9.0, 0, 0.0)
    p = np.array([50.0, 50.0, 50.0])
    for i in range(100):
        q = cap.next_candidate(p, 1.0 + i)
        assert np.max(np.abs(q - p)) <= cap.step + 1e-9


def test_readings_locate_the_target():
    target = np.array([42.0, 53.0, 10.0])
    rd = Readings(PAPER_SIGNAL)
    rng = np.random.default_rng(0)
    for _ in range(30):
        p = target + rng.normal(0, 8, 3)
        rd.add(p, PAPER_SIGNAL.i_max / np.linalg.norm(p - target) + rng.normal(0, 0.05))
    est = rd.locate(target + 10.0)
    assert est is not None and np.linalg.norm(est - target) < 1.0


def test_readings_on_one_line_fix_nothing():
    target = np.array([42.0, 53.0, 10.0])
    rd = Readings(PAPER_SIGNAL)
    for x in np.linspace(20, 30, 10):
        p = np.array([x, 53.0, 10.0])
        rd.add(p, PAPER_SIGNAL.i_max / math.dist(p, target))
    assert rd.locate(target) is None
