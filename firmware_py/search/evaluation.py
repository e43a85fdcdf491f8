"""The evaluation functions: E(P) of the cruise (Eq. 5) and FIT(P) of the capture (Eq. 8).

Both are S(P) minus a crash cost. FIT exists only where a robot has been and measured
(DESIGN.md §3). E must also judge a candidate the robot has not reached yet, so its S
term is predicted from the robot's own recent readings: a least-squares plane through
them (the local gradient), or the latest reading when they do not span space.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from firmware_py.search.knowledge import Knowledge
from firmware_py.search.types import SearchParams, Vec


class SignalHistory:
    """The robot's recent (position, measured S) pairs.

    The least-squares plane depends only on the pairs, so it is fitted once per change of
    them, however many candidates the cruise asks ``predict`` about in between.
    """

    def __init__(self, size: int = 16, spacing_m: float = 1.0) -> None:
        self._buf: deque[tuple[Vec, float]] = deque(maxlen=size)
        self.spacing_m = spacing_m
        self.latest = 0.0
        self._plane: tuple[float, Vec, Vec] | None = None  # (S, position, gradient) at the newest

    def add(self, p: Vec, s: float) -> None:
        self.latest = s
        if self._buf:
            d = self._buf[-1][0] - p
            if not math.sqrt(d.dot(d)) >= self.spacing_m:  # np.linalg.norm(d), without checks
                return
        self._buf.append((np.array(p, dtype=np.float64), s))
        self._plane = None

    def clear(self) -> None:
        self._buf.clear()
        self._plane = None

    def predict(self, p: Vec) -> float:
        if len(self._buf) < 4:
            return self.latest
        if self._plane is None:
            self._plane = self._fit()
        if self._plane is _NO_PLANE:
            return self.latest
        s_last, pos_last, grad = self._plane
        return float(s_last + grad @ (p - pos_last))

    def _fit(self) -> tuple[float, Vec, Vec]:
        """The plane through the pairs, or _NO_PLANE when they do not span space."""
        pos = np.array([q for q, _ in self._buf])
        s = np.array([v for _, v in self._buf])
        if np.ptp(s) == 0.0:
            return _NO_PLANE
        a = np.hstack([np.ones((len(pos), 1)), pos - pos[-1]])
        coef, _, rank, _ = np.linalg.lstsq(a, s, rcond=None)
        if rank < 4:
            return _NO_PLANE
        return s[-1], pos[-1], coef[1:]


_NO_PLANE: tuple[float, Vec, Vec] = (0.0, np.zeros(3), np.zeros(3))


def evaluation(
    p: Vec, t: float, history: SignalHistory, knowledge: Knowledge, params: SearchParams
) -> float:
    """E(P) = S(P) - CrashCheck(P), Eq. 5, with S predicted from own readings."""
    crash = knowledge.crash_cost(p, t, params.safety_margin_m, params.peer_memory_s)
    return history.predict(p) - crash


def fitness(p: Vec, t: float, measured: float, knowledge: Knowledge, params: SearchParams) -> float:
    """FIT(P) = S measured at P - crashCost(P), Eq. 8 (S is the sum over targets).

    Eq. 9 asks whether an obstacle or a robot is *at* P, so the hazard margin here is a
    robot's diameter plus a little, not the cruise's wider safety margin: the alliance's
    robots close in on one point and must not penalise each other for it.
    """
    margin = 4 * knowledge.radius + 0.25
    return measured - knowledge.crash_cost(p, t, margin, params.peer_memory_s)
