"""Where the readings say the target is: Eq. 1 inverted and multilaterated.

Between DIS_min and DIS_max a reading S means the target is d = I_max / S away. Given
readings at several positions, the least-squares point T minimising
sum_m w_m (|T - P_m| - d_m)^2 (Gauss-Newton, weights w_m = S_m^2 because a reading's
distance error grows as d^2) is the alliance's estimate of the target. It is used only
to rank candidate positions; what a robot keeps is always what it measured.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from firmware_py.search.types import SignalModel, Vec


class Readings:
    """Recent (position, S) pairs usable for multilateration (on Eq. 1's 1/d branch)."""

    def __init__(self, signal: SignalModel, size: int = 64, spacing_m: float = 0.5) -> None:
        self.signal = signal
        self.spacing_m = spacing_m
        self._buf: deque[tuple[Vec, float]] = deque(maxlen=size)

    def add(self, p: Vec, s: float) -> None:
        sig = self.signal
        if not sig.i_max / sig.dis_max_m < s < sig.i_max:
            return  # outside the 1/d branch a reading gives no distance
        if self._buf and np.linalg.norm(self._buf[-1][0] - p) < self.spacing_m:
            return
        self._buf.append((np.array(p, dtype=np.float64), float(s)))

    def __len__(self) -> int:
        return len(self._buf)

    def locate(self, guess: Vec, iterations: int = 12) -> Vec | None:
        """The least-squares target position, or None when the readings cannot fix one."""
        if len(self._buf) < 4:
            return None
        pts = np.array([p for p, _ in self._buf])
        s = np.array([v for _, v in self._buf])
        d = self.signal.i_max / s
        w = np.sqrt(s**2 / np.max(s**2))
        if np.linalg.matrix_rank(pts - pts.mean(axis=0), tol=0.5) < 2:
            return None  # all on one line: the target could be anywhere on a circle
        t = np.array(guess, dtype=np.float64)
        for _ in range(iterations):
            diff = t - pts
            dist = np.maximum(np.linalg.norm(diff, axis=1), 1e-6)
            r = (dist - d) * w
            jac = diff / dist[:, None] * w[:, None]
            step, *_ = np.linalg.lstsq(jac, r, rcond=None)
            t = t - step
            if np.linalg.norm(step) < 1e-3:
                break
        rms = float(np.sqrt(np.mean((np.linalg.norm(t - pts, axis=1) - d) ** 2)))
        return t if np.isfinite(rms) and rms < 1.0 + 0.05 * float(np.max(d)) else None
