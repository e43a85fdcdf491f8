"""The particle-filter capture (bayes.py): the prior is the capture box, readings move the
posterior onto the target (noise-free, with fading, with the believed Eq. 1 wrong),
Thompson draws follow the weights, a peer's reading counts once, and it is deterministic."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from brains import PAPER_SIGNAL

from firmware_py.search.bayes import BayesCapture, BayesParams, eq1
from firmware_py.search.knowledge import Knowledge
from firmware_py.search.types import SearchParams, SignalModel
from protocol.scenario.signal_model import intensity

CENTRE = np.array([50.0, 50.0, 50.0])
TARGET = np.array([58.0, 44.0, 53.0])  # 10.8 m from CENTRE: inside the capture box
NOTICE_R = PAPER_SIGNAL.radius(PAPER_SIGNAL.notice)  # 29.4 m


def make(signal=PAPER_SIGNAL, seed=0, centre=CENTRE, search=None, **bayes):
    know = Knowledge((100.0, 100.0, 100.0), 0.125)
    return BayesCapture(
        1, know, search or SearchParams(), np.random.default_rng(seed), signal,
        np.array(centre, dtype=float), signal.radius(signal.notice), BayesParams(**bayes),
    )  # fmt: skip


def reading(p, truth=PAPER_SIGNAL, rng=None, noise=0.0, fading_db=0.0, target=TARGET):
    """What the world's sensor reads at p: max(0, S 10^(F/10) + N)."""
    s = truth.at(float(np.linalg.norm(p - target)))
    if rng is not None:
        s = s * 10 ** (rng.normal(0.0, fading_db) / 10) + rng.normal(0.0, noise)
    return max(s, 0.0)


def spread_positions(rng, n, target=TARGET, near=3.0, far=25.0):
    """N positions around the target, 3 to 25 m from it (on Eq. 1's 1/d branch)."""
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    return target + v * rng.uniform(near, far, size=n)[:, None]


def feed(cap, positions, **kw):
    for q in positions:
        cap.observe(q, reading(q, **kw))
    cap.flush()


def error(cap, target=TARGET):
    mean, spread = cap.estimate()
    return float(np.linalg.norm(mean - target)), spread


def mass_within(cap, point, radius):
    w = cap.weights()
    return float(w[np.linalg.norm(cap.particles - point, axis=1) <= radius].sum())


# --- the model
def test_eq1_vectorised_is_the_protocols_eq1():
    d = np.array([0.0, 0.5, 1.0, 1.0001, 2.0, 10.0, 29.999, 30.0, 30.0001, 80.0, 200.0])
    for sig in (PAPER_SIGNAL, replace(PAPER_SIGNAL, i_min=0.7, dis_min_m=2.0, dis_max_m=25.0)):
        assert eq1(d, sig) == pytest.approx(intensity(d, sig), rel=1e-12)


def test_the_prior_is_the_capture_box_cut_by_the_world():
    cap = make(centre=(5.0, 5.0, 5.0), particles=2000)  # a corner: most of the ball is outside
    x = cap.particles
    r = cap.knowledge.radius
    assert np.all(x >= r) and np.all(x <= 100.0 - r)
    dist = np.linalg.norm(x - np.array([5.0, 5.0, 5.0]), axis=1)
    assert np.all(dist <= NOTICE_R + 1e-9)
    assert np.quantile(dist, 0.9) > 0.8 * NOTICE_R  # uniform in volume: most of it far out
    g = cap.log_gain
    assert np.all(np.abs(g) <= np.log(1.5) + 1e-12) and np.ptp(g) > 0.5  # the gain's prior
    assert np.allclose(cap.weights(), 1 / 2000)


def test_a_zero_reading_pushes_the_posterior_beyond_dis_max_within_the_floor():
    cap = make(particles=1000)
    p = np.array([40.0, 50.0, 50.0])
    before = mass_within(cap, p, 25.0)
    cap.observe(p, 0.0)  # nothing heard here: the target is more than DIS_max away
    cap.flush()
    once = mass_within(cap, p, 25.0)
    assert before > 0.3
    assert 0.01 * before < once < 0.25 * before  # one reading weighs, but only so much
    cap.observe(p + np.array([1.0, 0.0, 0.0]), 0.0)
    cap.observe(p + np.array([0.0, 1.0, 0.0]), 0.0)
    cap.flush()
    assert mass_within(cap, p, 25.0) < 0.05 * before


# --- convergence
def test_the_posterior_mean_converges_on_the_target_noise_free():
    errs = []
    for seed in range(8):
        rng = np.random.default_rng(100 + seed)
        cap = make(seed=seed)
        feed(cap, spread_positions(rng, 20))
        err, spread = error(cap)
        errs.append(err)
        assert err < 5.0
        assert err < 2 * spread + 0.5  # where it is unsure, it says so
    assert np.median(errs) < 1.0


def test_with_3_db_fading_the_mean_still_converges():
    errs = []
    sig = replace(PAPER_SIGNAL, noise=0.05, fading_db=3.0)  # the robots know their sensor
    for seed in range(10):
        rng = np.random.default_rng(200 + seed)
        cap = make(signal=sig, seed=seed)
        feed(cap, spread_positions(rng, 20), rng=rng, noise=0.05, fading_db=3.0)
        errs.append(error(cap)[0])
    assert np.median(errs) < 5.0
    assert max(errs) < 10.0


@pytest.mark.parametrize("believed", [70.0, 130.0])
def test_a_wrong_i_max_is_learnt_as_a_gain(believed):
    """The robots believe I_max 30% off: the gain absorbs it and the mean stays close."""
    sig = replace(PAPER_SIGNAL, i_max=believed, noise=0.05)
    errs, gains = [], []
    for seed in range(6):
        rng = np.random.default_rng(300 + seed)
        cap = make(signal=sig, seed=seed)
        feed(cap, spread_positions(rng, 25), rng=rng, noise=0.05)
        errs.append(error(cap)[0])
        gains.append(cap.gain())
    assert np.median(errs) < 3.0
    assert np.median(gains) == pytest.approx(100.0 / believed, rel=0.15)


@pytest.mark.parametrize("believed", [70.0, 130.0])
def test_a_wrong_i_max_without_the_gain_does_not_collapse_far_away(believed):
    """No gain to learn (gain_range 0): only the floor and the tempering keep the filter
    honest. The mean stays well inside the notice radius and the posterior's mass with it."""
    sig = replace(PAPER_SIGNAL, i_max=believed, noise=0.05)
    for seed in range(6):
        rng = np.random.default_rng(400 + seed)
        cap = make(signal=sig, seed=seed, gain_range=0.0)
        feed(cap, spread_positions(rng, 25), rng=rng, noise=0.05)
        err, spread = error(cap)
        assert err < 0.5 * NOTICE_R
        assert mass_within(cap, TARGET, NOTICE_R) > 0.9
        assert err < 3 * spread + 3.0  # not a confident point far from the target


def test_readings_on_the_way_are_thinned_by_spacing():
    cap = make(spacing_m=0.5)
    start = np.array([40.0, 50.0, 50.0])
    for i in range(40):  # 4 m in steps of 0.1 m
        cap.observe(start + np.array([0.1 * i, 0.0, 0.0]), 5.0)
    cap.flush()
    assert cap.fused == 8  # one every 0.5 m


def test_batched_fusion_is_sequential_fusion():
    rng = np.random.default_rng(7)
    pts = spread_positions(rng, 12, near=15.0)
    caps = [make(seed=3, batch=b, resample_below=0.0, reset_fraction=0.0) for b in (1, 5)]
    for cap in caps:
        feed(cap, pts)
    assert caps[0].fused == caps[1].fused == 12
    assert caps[0].weights() == pytest.approx(caps[1].weights(), abs=1e-12)


# --- resampling and resetting
def test_resampling_keeps_particles_in_the_world_and_gains_in_range():
    target = np.array([0.5, 50.0, 0.3])  # in the corner of a wall and the surface
    rng = np.random.default_rng(5)
    cap = make(centre=(10.0, 50.0, 8.0), jitter=1.0)  # a wide jitter that would leave
    pts = np.clip(spread_positions(rng, 60, target=target, near=1.5, far=15.0), 0.2, 99.8)
    feed(cap, pts, target=target)
    assert cap.resamples > 3
    r = cap.knowledge.radius
    assert np.all(cap.particles >= r) and np.all(cap.particles <= 100.0 - r)
    assert np.all(np.abs(cap.log_gain) <= np.log(1.5) + 1e-12)
    assert error(cap, target)[0] < 3.0


def test_a_strong_peer_reading_the_belief_cannot_explain_resets_part_of_it():
    q = np.array([70.0, 50.0, 50.0])  # 20 m from the centre
    got = {}
    for frac in (0.0, 0.2):
        cap = make(particles=500, reset_fraction=frac)
        cap.on_share(2, tuple(q), 40.0, 0, 1.0)  # 2.5 m from the target, says the peer
        cap.flush()
        got[frac] = (cap.resets, np.sum(np.linalg.norm(cap.particles - q, axis=1) < 4.0))
    assert got[0.0][0] == 0 and got[0.2][0] == 1
    assert got[0.2][1] >= 0.15 * 500 > 5 * max(got[0.0][1], 1)


# --- deciding
def test_thompson_draws_follow_the_posterior_weights():
    cap = make(search=SearchParams(abc_step_m=200.0))  # no step box: the draw itself
    cap.start(CENTRE, 1.0, 0.0)
    heavy = 17
    cap.logw = np.full(len(cap.logw), np.log(0.1 / (len(cap.logw) - 1)))
    cap.logw[heavy] = np.log(0.9)
    _, spread = cap.estimate()
    assert spread > cap.lock_radius()  # loose: Thompson, not the mean
    draws = np.array([cap.next_candidate(CENTRE, 1.0) for _ in range(2000)])
    assert cap.role == "thompson"
    hits = np.all(draws == cap.particles[heavy], axis=1).mean()
    assert hits == pytest.approx(0.9, abs=0.03)
    others = draws[~np.all(draws == cap.particles[heavy], axis=1)]
    assert len({tuple(d) for d in others}) > 100  # the rest spread over the other particles


def test_after_readings_the_draws_concentrate_on_the_target():
    rng = np.random.default_rng(11)
    cap = make(search=SearchParams(abc_step_m=200.0))
    cap.start(CENTRE, 1.0, 0.0)
    prior_near = mass_within(cap, TARGET, 5.0)
    feed(cap, spread_positions(rng, 20))
    draws = np.array([cap.next_candidate(CENTRE, 1.0) for _ in range(300)])
    near = np.mean(np.linalg.norm(draws - TARGET, axis=1) < 5.0)
    assert prior_near < 0.02
    assert near > 0.8


def test_a_tight_posterior_sends_the_robot_to_its_mean():
    rng = np.random.default_rng(12)
    cap = make(search=SearchParams(abc_step_m=200.0))
    cap.start(CENTRE, 1.0, 0.0)
    feed(cap, spread_positions(rng, 80, near=1.5, far=8.0))
    mean, spread = cap.estimate()
    assert spread < cap.lock_radius()
    q = cap.next_candidate(CENTRE, 1.0)
    assert cap.role == "mean"
    assert q == pytest.approx(mean)
    assert np.linalg.norm(q - TARGET) < cap.lock_radius()  # S there would lock


def test_candidates_stay_in_the_one_step_box():
    cap = make()
    cap.start(CENTRE, 1.0, 0.0)
    cap.step = 3.0
    for _ in range(50):
        q = cap.next_candidate(CENTRE, 1.0)
        assert np.max(np.abs(q - CENTRE)) <= 3.0 + 1e-9


# --- what is shared and kept
def test_shared_is_the_latest_reading_and_best_is_the_best_measured():
    cap = make()
    p0 = np.array([45.0, 50.0, 50.0])
    cap.start(p0, 4.0, 0.0)
    assert cap.shared() == (cap.own, 0)  # no reading yet: its source
    cap.observe(p0, 4.0)
    cap.observe(p0 + np.array([0.1, 0.0, 0.0]), 4.2)  # thinned away, but the latest
    src, whose = cap.shared()
    assert whose == 0 and src.trials == 0
    assert src.fitness == 4.2 and np.array_equal(src.position, p0 + np.array([0.1, 0.0, 0.0]))
    cap.measured(p0 + np.array([3.0, 0.0, 0.0]), 9.0, 5.0)
    cap.measured(p0 + np.array([6.0, 0.0, 0.0]), 2.0, 10.0)
    assert cap.own.fitness == 9.0 and cap.own.trials == 1  # greedy: the best measured
    cap.on_share(2, (60.0, 50.0, 50.0), 20.0, 0, 11.0)
    cap.on_share(2, (61.0, 50.0, 50.0), 12.0, 0, 12.0)  # a later, weaker reading
    assert cap.best(12.0) == (2, cap.peers[2])
    assert cap.peers[2].fitness == 20.0  # a peer's best for best(); each reading fused


def test_a_peers_reading_moves_the_posterior_once():
    cap = make()
    cap.start(CENTRE, 1.0, 0.0)
    w0 = cap.weights().copy()
    cap.on_share(1, (60.0, 50.0, 50.0), 10.0, 0, 1.0)  # its own SHARE, heard back: nothing
    assert np.array_equal(cap.weights(), w0) and cap.fused == 0
    cap.on_share(2, (60.0, 50.0, 50.0), 10.0, 0, 1.0)
    w1, x1 = cap.weights().copy(), cap.particles.copy()
    assert cap.fused == 1
    assert not np.allclose(w1, w0) or cap.resamples + cap.resets > 0
    cap.on_share(2, (60.0, 50.0, 50.0), 10.0, 0, 30.0)  # the same reading again
    assert cap.fused == 1
    assert np.array_equal(cap.weights(), w1) and np.array_equal(cap.particles, x1)
    cap.on_share(3, (60.0, 50.0, 50.0), 10.0, 0, 30.0)  # another robot's reading there
    cap.flush()
    assert cap.fused == 2


def test_it_is_deterministic_given_the_seed():
    def run(seed):
        rng = np.random.default_rng(99)
        cap = make(seed=seed, signal=replace(PAPER_SIGNAL, noise=0.05, fading_db=3.0))
        cap.start(CENTRE, 1.0, 0.0)
        p, out = CENTRE.copy(), []
        for i, q in enumerate(spread_positions(rng, 30)):
            cap.observe(q, reading(q, rng=rng, noise=0.05, fading_db=3.0))
            if i % 5 == 4:
                cap.on_share(2, tuple(q + 1.0), reading(q + 1.0), 0, float(i))
                p = cap.next_candidate(p, float(i))
                out.append(p)
        return np.array(out), cap.particles.copy(), cap.weights()

    a, b, c = run(4), run(4), run(5)
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x, y)
    assert not np.array_equal(a[0], c[0])


# --- end to end
def test_a_paper_run_with_bayes_capture_locks_both_targets(monkeypatch):
    import sim_bridge.study.run as run_mod
    from firmware_py.search import _capture, _walk
    from firmware_py.search.brain import Brain
    from protocol.scenario import load_scenario

    monkeypatch.setattr(
        run_mod, "make_brain", lambda method, cfg: Brain(cfg, _walk, _capture(BayesCapture))
    )
    r = run_mod.run_one(load_scenario("scenarios/paper.toml"), "bayes", 100)
    assert r.success
    assert r.time_to_all_locked_s < 1800.0


def test_the_knobs_have_defaults_a_scenario_can_override():
    bp = BayesParams()
    assert 200 <= bp.particles <= 1000 and 0 < bp.temper <= 1 and 0 < bp.outlier < 1
    cap = make(particles=300)
    assert len(cap.particles) == 300
    with pytest.raises(AttributeError):
        bp.particles = 10  # type: ignore[misc]
    assert isinstance(cap.signal, SignalModel)
    for bad in ({"particles": 1}, {"temper": 0.0}, {"outlier": 1.0}, {"reset_fraction": 1.0}):
        with pytest.raises(ValueError):
            BayesParams(**bad)
