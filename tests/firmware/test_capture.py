"""Cooperative capture (III-C): greedy selection, the Limit rule, Eq. 12, Eq. 11, the
paper's I-ABC as written, Karaboga's ABC on robots, constriction PSO, homing, and the
signal-model pre-screen every method may take."""

from __future__ import annotations

import math

import numpy as np
import pytest
from brains import PAPER_SIGNAL
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_py.search import roulette
from firmware_py.search.capture import (
    Homing,
    ImprovedABC,
    PaperABC,
    ParticleSwarm,
    StandardABC,
    karaboga_fit,
)
from firmware_py.search.knowledge import Knowledge
from firmware_py.search.surrogate import Readings
from firmware_py.search.types import SearchParams

CENTRE = np.array([50.0, 50.0, 50.0])
REACH = 29.4  # the paper signal's notice radius


def make(cls=ImprovedABC, robot_id=1, seed=0, members=None, **params):
    know = Knowledge((100.0, 100.0, 100.0), 0.125)
    rng = np.random.default_rng(seed)
    cap = cls(robot_id, know, SearchParams(**params), rng, PAPER_SIGNAL, CENTRE, REACH)
    cap.members = tuple(members or (robot_id,))
    return cap


def feed_target(cap, target, n=30, seed=1):
    """Noise-free readings of one target from points around it."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        p = target + rng.normal(0, 8, 3)
        cap.observe(p, PAPER_SIGNAL.at(float(np.linalg.norm(p - target))))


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


@pytest.mark.parametrize("cls", [PaperABC, ImprovedABC, StandardABC])
def test_onlookers_follow_a_source_chosen_by_eq12(cls):
    # Robot 4 holds the worst source: an onlooker. The sources it may follow are 1's and
    # 2's (I-ABC: the top half by fitness; ABC: the employed, the first half by id).
    cap = make(cls, robot_id=4, abc_candidates=1, limit=10_000, members=(1, 2, 3, 4))
    cap.start(np.array([50.0, 50.0, 50.0]), 0.5, 0.0)
    if cls is PaperABC:
        cap._random_start = False  # past its random start point
    for src, x, fit in ((1, 20.0, 9.0), (2, 80.0, 1.0), (3, 50.0, 0.8)):
        cap.on_share(src, (x, 50.0, 50.0), fit, 0, 0.0)
    n = 4000
    xs = []
    for _ in range(n):
        xs.append(cap._propose(cap.own.position, 1.0, 1)[0][0])
        assert cap.role == "onlooker"
    # Eq. 11 moves a candidate symmetrically about the source it follows, so the mean
    # candidate is the roulette's mean source: near 1's (x = 20), not midway as a
    # uniform choice would put it.
    w = [9.0, 1.0] if cls is not StandardABC else [karaboga_fit(9.0), karaboga_fit(1.0)]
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
        q = cap._propose(base, 1.0, 1)[0]
        lo = np.minimum(base - np.abs(base - partner), base + np.abs(base - partner))
        hi = np.maximum(base - np.abs(base - partner), base + np.abs(base - partner))
        assert np.all(q >= lo - 1e-9) and np.all(q <= hi + 1e-9), i


def test_standard_abc_perturbs_one_dimension():
    cap = make(StandardABC, abc_step_m=100.0, members=(1, 2, 3))
    cap.step = 100.0
    base = np.array([50.0, 50.0, 50.0])
    cap.start(base, 10.0, 0.0)
    cap.on_share(2, (54.0, 47.0, 41.0), 1.0, 0, 0.0)
    for _ in range(100):
        q = cap._propose(base, 1.0, 1)[0]
        assert np.count_nonzero(q != base) <= 1


def test_karaboga_fitness_mapping():
    assert karaboga_fit(5.0) == pytest.approx(6.0)  # cost f = -5 < 0: 1 + |f|
    assert karaboga_fit(-1.0) == pytest.approx(0.5)  # cost f = 1: 1 / (1 + f)


def test_pso_uses_the_constriction_weights_and_keeps_the_move_it_made():
    prm = SearchParams()
    assert (prm.pso_inertia, prm.pso_acceleration) == (0.7298, 1.4962)
    cap = make(ParticleSwarm, abc_step_m=3.0)
    p = np.array([50.0, 50.0, 50.0])
    cap.start(p, 1.0, 0.0)
    cap.on_share(2, (80.0, 50.0, 50.0), 9.0, 0, 0.0)  # gbest far: the move is clipped
    for i in range(20):
        q = cap.next_candidate(p, 1.0 + i)
        assert cap.velocity == pytest.approx(q - p)  # never the stale, unclipped velocity
        cap.measured(q, 1.0, 1.0 + i)
        p = q


def test_candidates_stay_within_one_step():
    cap = make(abc_step_m=4.0)
    cap.start(np.array([50.0, 50.0, 50.0]), 4.0, 0.0)
    cap.on_share(2, (90.0, 10.0, 50.0), 9.0, 0, 0.0)
    p = np.array([50.0, 50.0, 50.0])
    for i in range(100):
        q = cap.next_candidate(p, 1.0 + i)
        assert np.max(np.abs(q - p)) <= cap.step + 1e-9


def test_paper_abc_starts_at_a_random_eq10_point_and_keeps_a_fixed_box():
    cap = make(PaperABC, abc_step_m=6.0, limit=10_000)
    p = np.array([50.0, 50.0, 50.0])
    cap.start(p, 20.0, 0.0)
    cap.adapt_step(2.0)
    assert cap.step == 6.0  # as written: the box is what one step reaches, always
    q = cap.next_candidate(p, 1.0)
    assert cap.role == "start" and np.max(np.abs(q - p)) <= 6.0 + 1e-9
    cap.measured(q, 3.0, 1.0)
    assert cap.own.fitness == 3.0  # the random start point is the source, worse or not
    cap.next_candidate(q, 2.0)
    assert cap.role == "employed"


@pytest.mark.parametrize(("cls", "kept"), [(PaperABC, 0.5), (ImprovedABC, 5.0)])
def test_a_backup_bee_keeps_its_find_only_if_it_beats_the_source_it_chose(cls, kept):
    cap = make(cls, robot_id=3, abc_candidates=1, limit=10_000, members=(1, 2, 3))
    p = np.array([50.0, 50.0, 50.0])
    cap.start(p, 0.5, 0.0)
    cap._random_start = False
    cap.on_share(1, (55.0, 50.0, 50.0), 9.0, 0, 0.0)
    cap.on_share(2, (45.0, 50.0, 50.0), 8.0, 0, 0.0)
    q = cap.next_candidate(p, 1.0)
    assert cap.role == "onlooker"
    cap.measured(q, 5.0, 1.0)  # better than its own source, worse than the chosen one
    assert cap.own.fitness == kept  # the paper: unchanged; ours: greedy against its own


def test_abc_limit_is_sn_times_d_by_default():
    assert make(StandardABC, members=(1, 2, 3)).limit == 2 * 3
    assert make(StandardABC, members=(1, 2, 3, 4, 5, 6)).limit == 3 * 3
    assert make(StandardABC, members=(1, 2, 3), limit=4).limit == 4
    assert make(ImprovedABC).limit == 4


def test_an_abc_onlooker_improves_the_source_it_chose_and_tells_its_owner():
    onlooker = make(StandardABC, robot_id=3, members=(1, 2, 3), abc_step_m=20.0)
    owner = make(StandardABC, robot_id=1, members=(1, 2, 3))
    owner.start(np.array([55.0, 50.0, 50.0]), 9.0, 0.0)
    onlooker.start(np.array([50.0, 50.0, 50.0]), 0.5, 0.0)
    onlooker.on_share(1, (55.0, 50.0, 50.0), 9.0, 0, 0.0)
    q = onlooker.next_candidate(np.array([50.0, 50.0, 50.0]), 1.0)
    assert onlooker.role == "onlooker" and onlooker._target == 1
    onlooker.measured(q, 12.0, 1.0)
    src, whose = onlooker.shared()
    assert whose == 1 and src.fitness == 12.0 and src.trials == 0
    assert src.position == pytest.approx(q)
    owner.on_share(3, tuple(src.position), src.fitness, src.trials, 1.5, source=whose)
    assert owner.own.fitness == 12.0 and owner.own.position == pytest.approx(q)
    # a failed try: the owner's source stays, with one more trial
    q = onlooker.next_candidate(q, 2.0)
    onlooker.measured(q, 1.0, 2.0)
    src, whose = onlooker.shared()
    assert (whose, src.fitness, src.trials) == (1, 12.0, 1)
    owner.on_share(3, tuple(src.position), src.fitness, src.trials, 2.5, source=whose)
    assert owner.own.fitness == 12.0 and owner.own.trials == 1


def test_an_abc_onlookers_own_measurements_are_no_food_source():
    cap = make(StandardABC, robot_id=1, members=(1, 2, 3))
    cap.start(np.array([50.0, 50.0, 50.0]), 1.0, 0.0)
    cap.on_share(3, (60.0, 50.0, 50.0), 30.0, 0, 0.0)  # robot 3 is an onlooker
    assert [i for i, _ in cap.pool(0.0)] == [1]


def test_an_abc_scout_reseeds_anywhere_in_the_capture_box():
    cap = make(StandardABC, robot_id=1, members=(1, 2, 3), abc_step_m=1.0, limit=2)
    cap.step = 1.0
    p = np.array([50.0, 50.0, 50.0])
    cap.start(p, 1.0, 0.0)
    cap.on_share(2, (52.0, 50.0, 50.0), 5.0, 0, 0.0)
    far = []
    for i in range(40):
        q = cap.next_candidate(p, 1.0 + i)
        if cap.role == "scout":
            assert np.all(np.abs(q - CENTRE) <= REACH + 1e-9)
            far.append(float(np.max(np.abs(q - p))))
            cap.measured(q, 0.0, 1.0 + i)
            assert cap.sources[1].trials == 0  # the re-seeded source starts afresh
        else:
            cap.measured(q, 0.0, 1.0 + i)  # never better
    assert far and max(far) > 1.0  # not within one step


def test_only_the_source_with_most_trials_scouts():
    cap = make(StandardABC, robot_id=1, members=(1, 2, 3), limit=1)
    p = np.array([50.0, 50.0, 50.0])
    cap.start(p, 1.0, 0.0)
    cap.sources[1] = cap.sources[1].__class__(p, 1.0, 3, 0.0)
    cap.on_share(2, (52.0, 50.0, 50.0), 5.0, 5, 0.0)  # more trials than mine
    cap.next_candidate(p, 1.0)
    assert cap.role == "employed"


@pytest.mark.parametrize("cls", [PaperABC, ImprovedABC, StandardABC, ParticleSwarm])
def test_the_prescreen_brings_every_method_nearer_the_estimate(cls):
    target = np.array([58.0, 52.0, 47.0])

    def mean_miss(prescreen):
        misses = []
        for seed in range(30):
            cap = make(cls, seed=seed, prescreen=prescreen, members=(1, 2), limit=10_000)
            p = np.array([50.0, 50.0, 50.0])
            cap.start(p, 2.0, 0.0)
            cap.on_share(2, (55.0, 45.0, 50.0), 5.0, 0, 0.0)  # gbest: PSO's draws differ
            if cls is PaperABC:
                cap._random_start = False
            feed_target(cap, target)
            q = cap.next_candidate(p, 1.0)
            misses.append(float(np.linalg.norm(q - target)))
        return np.mean(misses)

    assert make(cls).prescreen is (cls is ImprovedABC)
    with_it, without = mean_miss(True), mean_miss(False)
    assert with_it < 0.9 * without, (with_it, without)


def test_iabc_steps_on_when_the_alliances_sources_have_met():
    """Eq. 11's move is a fraction of the gap between two sources: once a recruit's source
    is next to this one it shrinks to nothing, and an alliance crawled where a robot alone
    strode. I-ABC's pre-screen also ranks whole-box Eq. 10 draws, so the step stays long."""
    target = np.array([62.0, 50.0, 50.0])
    p = np.array([50.0, 50.0, 50.0])
    for cls, strides in ((ImprovedABC, True), (PaperABC, False)):
        gains = []
        for seed in range(20):
            cap = make(cls, seed=seed, members=(1, 2), abc_step_m=6.0, prescreen=True)
            cap.start(p, 8.0, 0.0)
            cap._random_start = False
            cap.on_share(2, (50.2, 49.9, 50.1), 7.9, 0, 0.0)  # met: 0.2 m apart
            feed_target(cap, target)
            q = cap.next_candidate(p, 1.0)
            gains.append(float(np.linalg.norm(p - target) - np.linalg.norm(q - target)))
        # a stride: most of the 6 m step made good towards the target; a crawl: about the
        # 1 m split of sources that met, in a random direction
        assert bool(np.median(gains) > 3.0) == strides, (cls.__name__, np.median(gains))


def test_homing_heads_for_the_estimate_and_explores_until_there_is_one():
    cap = make(Homing, abc_step_m=6.0)
    p = np.array([50.0, 50.0, 50.0])
    cap.start(p, 2.0, 0.0)
    q = cap.next_candidate(p, 1.0)
    assert np.max(np.abs(q - p)) <= 6.0 + 1e-9  # no estimate yet: a random Eq. 10 point
    target = np.array([53.0, 51.0, 49.0])
    feed_target(cap, target)
    q = cap.next_candidate(p, 2.0)
    assert np.linalg.norm(q - target) < 0.5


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
