"""Eq. 1 of the paper, clipped in distance (DESIGN.md §3), and the radii it implies.

S(d) = I_max for d <= DIS_min, I_max / d for DIS_min < d <= DIS_max, I_min beyond.
The paper's middle branch is I_max / d with d in metres, so DIS_min is best at 1 m
(there the branches meet); the loader does not insist on it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from protocol.scenario.schema import Signal


def intensity(distance_m: ArrayLike, signal: Signal) -> NDArray[np.float64]:
    """S for one target at each distance (element-wise)."""
    d = np.asarray(distance_m, dtype=np.float64)
    mid = signal.i_max / np.maximum(d, 1e-12)
    s = np.where(d <= signal.dis_min_m, signal.i_max, mid)
    return np.where(d > signal.dis_max_m, signal.i_min, s)


def radius_for(level: float, signal: Signal) -> float:
    """The distance inside which one target alone gives S >= level (0 if it never does)."""
    if level <= signal.i_min:
        return float("inf")
    if level > signal.i_max:
        return 0.0
    return float(min(max(signal.i_max / level, signal.dis_min_m), signal.dis_max_m))
