"""The study's statistics against cases worked by hand."""

import math
import warnings

import numpy as np
import pytest

from sim_bridge.study import stats

TIMES = {seed: t for seed, t in enumerate([120.0, 95.5, 300.0, 210.0, 88.0, 150.5, 99.0, 400.0])}


def test_b_twice_a_on_every_seed_is_ratio_two_and_a_small_p():
    res = stats.paired_test(TIMES, {s: 2 * t for s, t in TIMES.items()})
    assert res.ratio == 2.0
    assert res.pairs == 8
    assert res.p_value == pytest.approx(2 / 2**8)  # every difference the same sign: exact
    assert res.significant and not res.low_power


def test_the_direction_is_against_over_method():
    res = stats.paired_test({s: 2 * t for s, t in TIMES.items()}, TIMES)
    assert res.ratio == 0.5
    assert res.p_value == pytest.approx(2 / 2**8)  # two-sided: the same p either way


def test_identical_sets_are_ratio_one_and_p_one_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = stats.paired_test(TIMES, dict(TIMES))
    assert (res.ratio, res.p_value, res.significant) == (1.0, 1.0, False)


def test_only_the_seeds_both_have_are_paired():
    a = {1: 10.0, 2: 20.0, 3: 30.0, 9: 1000.0}
    b = {1: 30.0, 2: 60.0, 3: 90.0, 7: 1.0}
    res = stats.paired_test(a, b)
    assert res.pairs == 3 and res.ratio == 3.0
    assert stats.median_ratio(a, b) == 3.0
    with pytest.raises(ValueError, match="no seed in common"):
        stats.paired_test({1: 1.0}, {2: 1.0})


def test_few_pairs_still_give_a_p_value_but_flag_low_power():
    res = stats.paired_test({1: 10.0, 2: 20.0, 3: 30.0}, {1: 20.0, 2: 40.0, 3: 60.0})
    assert res.p_value == pytest.approx(0.25)  # 2 / 2**3: the smallest three pairs allow
    assert res.low_power and not res.significant
    five = stats.paired_test(TIMES, {s: 2 * t for s, t in TIMES.items() if s < 5})
    assert five.p_value == pytest.approx(0.0625)  # 2 / 2**5: still above 0.05
    assert five.low_power and not five.significant


def test_seeds_tied_at_the_time_limit_stay_in_the_test_half_a_rank_each_way():
    # b slower on 10 seeds, then 10 seeds where both time out at the limit
    a = {s: 100.0 + s for s in range(10)}
    b = {s: 200.0 + 3 * s for s in range(10)}
    assert stats.paired_test(a, b).p_value == pytest.approx(2 / 2**10)  # exact, no ties
    limit = {s: 3600.0 for s in range(10, 20)}
    res = stats.paired_test(a | limit, b | limit)
    # by hand, zero split: the 10 zeros share ranks 1..10 (55, half to each side), the
    # differences take 11..20; W+ = 155 + 27.5 against a mean of 20 * 21 / 4 = 105, variance
    # (20 * 21 * 41 - (10**3 - 10) / 2) / 24 with the zeros' tie correction; normal, two-sided
    z = (182.5 - 105.0) / math.sqrt((20 * 21 * 41 - (10**3 - 10) / 2) / 24)
    assert res.pairs == 20
    assert res.p_value == pytest.approx(math.erfc(z / math.sqrt(2)), rel=1e-9)


def test_a_mixed_difference_is_not_significant():
    a = {s: 100.0 for s in range(8)}
    b = {s: 100.0 + d for s, d in enumerate([5, -4, 3, -6, 2, -1, 7, -8])}
    res = stats.paired_test(a, b)
    assert res.p_value > 0.5 and not res.significant


def test_median_ci_contains_the_median_and_narrows_with_n():
    rng = np.random.default_rng(3)
    small = rng.exponential(200.0, 10)
    large = rng.exponential(200.0, 200)
    lo_s, hi_s = stats.bootstrap_median_ci(small)
    lo_l, hi_l = stats.bootstrap_median_ci(large)
    assert lo_s <= np.median(small) <= hi_s
    assert lo_l <= np.median(large) <= hi_l
    assert hi_l - lo_l < (hi_s - lo_s) / 2


def test_median_ci_is_the_seeds_and_the_values_not_their_order():
    # few resamples, so that the interval moves with the draws
    values = list(np.random.default_rng(4).exponential(200.0, 30))
    ci = stats.bootstrap_median_ci(values, seed=5, resamples=200)
    assert stats.bootstrap_median_ci(values, seed=5, resamples=200) == ci
    assert stats.bootstrap_median_ci(values[::-1], seed=5, resamples=200) == ci
    assert stats.bootstrap_median_ci(values, seed=6, resamples=200) != ci


def test_median_ci_of_one_value_or_equal_values_is_the_value_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert stats.bootstrap_median_ci([42.5]) == (42.5, 42.5)
        assert stats.bootstrap_median_ci([3600.0] * 7) == (3600.0, 3600.0)
    with pytest.raises(ValueError):
        stats.bootstrap_median_ci([])


def test_a_wider_level_gives_a_wider_interval():
    values = list(TIMES.values())
    lo90, hi90 = stats.bootstrap_median_ci(values, level=0.90)
    lo99, hi99 = stats.bootstrap_median_ci(values, level=0.99)
    assert lo99 <= lo90 and hi90 <= hi99 and (lo99, hi99) != (lo90, hi90)


def test_ratio_ci_resamples_seeds_together():
    # b is exactly 2a on every seed, so any resample of whole seeds has ratio 2; resampling
    # a and b apart would mix seeds and spread the ratio
    b = {s: 2 * t for s, t in TIMES.items()}
    assert stats.ratio_ci(TIMES, b) == (2.0, 2.0)


def test_ratio_ci_contains_the_ratio_and_is_deterministic():
    rng = np.random.default_rng(1)
    a = {s: float(t) for s, t in enumerate(rng.exponential(300.0, 30))}
    b = {s: t * float(rng.uniform(1.2, 2.0)) for s, t in a.items()}
    lo, hi = stats.ratio_ci(a, b, seed=2)
    assert lo <= stats.median_ratio(a, b) <= hi
    assert 1.0 < lo < hi < 2.5
    assert stats.ratio_ci(a, b, seed=2) == (lo, hi)
