"""Roulette-wheel choice, Eq. 12: P_i = FIT_i / sum_k FIT_k.

Eq. 12 needs positive fitness. When any fitness is <= 0 (a crash cost outweighing the
signal), the values are shifted so the worst gets a small positive weight and the order
is kept: w_i = FIT_i - min_k FIT_k + EPS. When every value is equal the choice is uniform.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

EPS = 1e-3


def probabilities(fitness: Sequence[float]) -> np.ndarray:
    f = np.asarray(fitness, dtype=np.float64)
    if f.size == 0:
        raise ValueError("roulette over no candidates")
    w = f if f.min() > 0 else f - f.min() + EPS
    return w / w.sum()


def choose(fitness: Sequence[float], rng: np.random.Generator) -> int:
    """Index drawn with the probabilities of Eq. 12."""
    p = probabilities(fitness)
    return int(min(np.searchsorted(np.cumsum(p), rng.random(), side="right"), len(p) - 1))
