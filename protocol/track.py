"""A track in bounded memory: the time series the mission and ground-station reports keep.

A whole mission's record is kept by processes that run for hours (the launcher, the
ground station), so its memory must not grow with the run. A ``Track`` holds at most
``capacity`` points spread over the whole run: the first point of each ``period_s`` slot
of time (slot k: k * period_s <= t < (k + 1) * period_s) is kept, and when the track is
full the period doubles and each new slot keeps its first point. Slots on a fixed grid,
not a period after the last point kept, so that two records of the same run that begin
a sample apart (a listener that missed the first) keep the same points after the first.
A 6-inch plot cannot show more than a few thousand points a line anyway; the full-rate
record is on disk (the tlog, the CAN logs).

The arrays are allocated up front, so a track's size is fixed from its first point.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

CAPACITY = 4096  # points: 34 min at 2 Hz before the first halving
_EPS = 1e-9  # of a slot: a time a float's error short of a slot's start is in that slot


class Track:
    """Points ``(t, x, y, z)`` with ``t`` non-decreasing (an earlier one is ignored)."""

    def __init__(self, period_s: float, capacity: int = CAPACITY) -> None:
        if not period_s > 0 or capacity < 2:
            raise ValueError(f"Track needs period_s > 0 and capacity >= 2, got {period_s}, "
                             f"{capacity}")  # fmt: skip
        self.period_s = period_s
        self._t = np.empty(capacity)
        self._xyz = np.empty((capacity, 3))
        self._n = 0

    def __len__(self) -> int:
        return self._n

    def add(self, t: float, xyz: Sequence[float]) -> bool:
        """Keep the point if it is the first of its slot; whether it was kept."""
        if self._n and not self._later_slot(t):
            return False
        while self._n == len(self._t):
            self._halve()
            if not self._later_slot(t):
                return False
        n = self._n
        self._t[n] = t
        self._xyz[n] = xyz
        self._n = n + 1
        return True

    def _later_slot(self, t: float) -> bool:
        last, p = float(self._t[self._n - 1]), self.period_s
        return t >= last and math.floor(t / p + _EPS) > math.floor(last / p + _EPS)

    def _halve(self) -> None:
        """Double the period; keep the first point of each new slot."""
        self.period_s *= 2
        slots = np.floor(self.t / self.period_s + _EPS)
        keep = np.flatnonzero(np.r_[True, slots[1:] > slots[:-1]])
        self._t[: len(keep)] = self._t[keep]
        self._xyz[: len(keep)] = self._xyz[keep]
        self._n = len(keep)

    @property
    def t(self) -> np.ndarray:
        """The kept times (a view: copy it to keep it past the next ``add``)."""
        return self._t[: self._n]

    @property
    def xyz(self) -> np.ndarray:
        """The kept positions, one row a point (a view, as ``t``)."""
        return self._xyz[: self._n]

    def nearest(self, t: float) -> tuple[float, float, float] | None:
        """The kept position nearest in time to ``t``; None if the track is empty."""
        if not self._n:
            return None
        times = self.t
        i = int(np.searchsorted(times, t))
        if i == self._n or (i > 0 and t - times[i - 1] <= times[i] - t):
            i -= 1
        x, y, z = self._xyz[i]
        return float(x), float(y), float(z)

    def as_json(self) -> dict[str, list]:
        """``{"t": [...], "xyz": [[x, y, z], ...]}``, as trace.json stores a track."""
        return {"t": self.t.tolist(), "xyz": self.xyz.tolist()}
