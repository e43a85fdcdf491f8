"""Eq. 1 of the paper, clipped in distance (DESIGN.md §3), and the radii it implies.

S(d) = I_max for d <= DIS_min, I_max / d for DIS_min < d <= DIS_max, I_min beyond.
The paper's middle branch is I_max / d with d in metres, so DIS_min is best at 1 m
(there the branches meet); the loader does not insist on it.

This is the one definition: the world's sensors, the study and the robots' brains
(``firmware_py.search.SignalModel``) all evaluate Eq. 1 and its inverse here.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray


class Eq1(Protocol):
    """Eq. 1's parameters: the scenario's ``[signal]`` table, or a robot's SignalModel."""

    @property
    def i_max(self) -> float: ...
    @property
    def i_min(self) -> float: ...
    @property
    def dis_min_m(self) -> float: ...
    @property
    def dis_max_m(self) -> float: ...


def intensity_at(distance_m: float, signal: Eq1) -> float:
    """S for one target at one distance."""
    if distance_m <= signal.dis_min_m:
        return signal.i_max
    if distance_m > signal.dis_max_m:
        return signal.i_min
    return signal.i_max / distance_m


def intensity(distance_m: ArrayLike, signal: Eq1) -> NDArray[np.float64]:
    """S for one target at each distance (element-wise ``intensity_at``).

    A loop rather than numpy branches: the arrays are robots x targets, a few dozen
    values, where the loop is the faster, and the branches stay written once.
    """
    d = np.asarray(distance_m, dtype=np.float64)
    s = [intensity_at(x, signal) for x in d.ravel().tolist()]
    return np.array(s, dtype=np.float64).reshape(d.shape)


def radius_for(level: float, signal: Eq1) -> float:
    """The distance inside which one target alone gives S >= level.

    Edges: a level at or below I_min is met everywhere (inf) and one above I_max nowhere
    (0); in between, I_max / level clipped into [DIS_min, DIS_max] (inside DIS_min S is
    I_max, beyond DIS_max it is I_min). The brain asks only for levels in [notice, lock],
    which the loader keeps inside (I_min, I_max].
    """
    if level <= signal.i_min:
        return float("inf")
    if level > signal.i_max:
        return 0.0
    return float(min(max(signal.i_max / level, signal.dis_min_m), signal.dis_max_m))
