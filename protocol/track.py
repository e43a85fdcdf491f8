"""A track in bounded memory: the time series the mission and ground-station reports keep.

A whole mission's record is kept by processes that run for hours (the launcher, the
ground station), so its memory must not grow with the run. A ``Track`` holds at most
``capacity`` points spread over the whole run: a point is kept when it comes at least
``period_s`` after the last one kept, and when the track is full every other point is
dropped and the period doubles. A 6-inch plot cannot show more than a few thousand
points a line anyway; the full-rate record is on disk (the tlog, the CAN logs).

The arrays are allocated up front, so a track's size is fixed from its first point.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

CAPACITY = 4096  # points: 34 min at 2 Hz before the first halving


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
        """Keep the point if it is due; whether it was kept."""
        n = self._n
        if n and t < self._t[n - 1] + self.period_s - 1e-9:
            return False
        if n == len(self._t):
            self._halve()
            n = self._n
            if t < self._t[n - 1] + self.period_s - 1e-9:
                return False
        self._t[n] = t
        self._xyz[n] = xyz
        self._n = n + 1
        return True

    def _halve(self) -> None:
        keep = (self._n + 1) // 2
        self._t[:keep] = self._t[: self._n : 2]
        self._xyz[:keep] = self._xyz[: self._n : 2]
        self._n = keep
        self.period_s *= 2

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
