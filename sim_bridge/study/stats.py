"""The study's statistics: bootstrap intervals of medians and paired tests over seeds.

Pure functions of the values given. Run i of every method uses the same seed (the same
placement and noise stream), so two methods are compared seed by seed, never as two
independent samples.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np
from scipy import stats

ALPHA = 0.05
# The exact two-sided signed-rank test cannot go below 2 / 2**n: 0.0625 with 5 pairs, so
# fewer than 6 pairs can never reach ALPHA.
MIN_PAIRS = 6


@dataclass(frozen=True)
class PairedResult:
    ratio: float  # median(b) / median(a) over the paired seeds
    p_value: float  # two-sided Wilcoxon signed-rank test of b - a
    pairs: int  # seeds both had

    @property
    def significant(self) -> bool:
        return self.p_value < ALPHA

    @property
    def low_power(self) -> bool:
        """Too few pairs for the test ever to be significant."""
        return self.pairs < MIN_PAIRS


def bootstrap_median_ci(
    values: Iterable[float], *, level: float = 0.95, resamples: int = 10_000, seed: int = 0
) -> tuple[float, float]:
    """Percentile bootstrap interval of the median, a function of the values and the seed.

    Percentile rather than BCa: times sit on the step grid and failed runs all at the time
    limit, and with so many ties BCa's jackknife acceleration degenerates.
    """
    x = np.sort(np.asarray(list(values), dtype=float))  # sorted: the order given is moot
    if x.size == 0:
        raise ValueError("no values")
    idx = np.random.default_rng(seed).integers(0, x.size, (resamples, x.size))
    return _interval(np.median(x[idx], axis=1), level)


def median_ratio(a: Mapping[int, float], b: Mapping[int, float]) -> float:
    """median(b) / median(a) over the seeds both have."""
    x, y = _paired(a, b)
    return float(np.median(y) / np.median(x))


def paired_test(a: Mapping[int, float], b: Mapping[int, float]) -> PairedResult:
    """b against a over the seeds both have: the ratio of medians and the Wilcoxon p-value."""
    x, y = _paired(a, b)
    d = y - x
    if not d.any():
        p = 1.0  # no difference on any seed; scipy would divide by a zero variance
    else:
        # zsplit keeps a zero difference (both methods at the time limit, say) in the test,
        # half a rank each way, as a seed with no difference, so every paired seed counts;
        # "wilcox" would drop it and test the other seeds alone.
        p = float(stats.wilcoxon(d, zero_method="zsplit", alternative="two-sided").pvalue)
    return PairedResult(float(np.median(y) / np.median(x)), p, int(d.size))


def ratio_ci(
    a: Mapping[int, float],
    b: Mapping[int, float],
    *,
    level: float = 0.95,
    resamples: int = 10_000,
    seed: int = 0,
) -> tuple[float, float]:
    """Percentile bootstrap interval of median(b) / median(a), resampling seeds: a seed's
    two values are drawn together, which keeps the pairing."""
    x, y = _paired(a, b)
    idx = np.random.default_rng(seed).integers(0, x.size, (resamples, x.size))
    return _interval(np.median(y[idx], axis=1) / np.median(x[idx], axis=1), level)


def _paired(a: Mapping[int, float], b: Mapping[int, float]) -> tuple[np.ndarray, np.ndarray]:
    seeds = sorted(a.keys() & b.keys())
    if not seeds:
        raise ValueError("no seed in common")
    x = np.array([a[s] for s in seeds], dtype=float)
    y = np.array([b[s] for s in seeds], dtype=float)
    return x, y


def _interval(estimates: np.ndarray, level: float) -> tuple[float, float]:
    tail = (1.0 - level) / 2.0
    low, high = np.quantile(estimates, [tail, 1.0 - tail])
    return float(low), float(high)
