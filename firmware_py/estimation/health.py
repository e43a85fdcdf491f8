"""Is the navigation EKF fit to steer by? Feeds the agent's "EKF unhealthy" failsafe.

Unhealthy when any of: the covariance is not finite or not positive definite; the
position standard deviation (square root of the trace of the position block) exceeds
``max_position_sd_m``; a sensor's updates were refused by the innovation gate
``max_rejected_in_a_row`` times in a row (the filter disagrees with what it measures).
"""

from __future__ import annotations

import math

import numpy as np

from firmware_py.estimation.ekf import POS, NavEkf


class EkfHealth:
    def __init__(self, *, max_position_sd_m: float = 5.0, max_rejected_in_a_row: int = 5) -> None:
        self.max_position_sd_m = max_position_sd_m
        self.max_rejected_in_a_row = max_rejected_in_a_row
        self.reason: str | None = None  # why it is unhealthy; None when healthy
        self.last_healthy_t: float | None = None  # what failsafe.Rule.update takes
        self.unhealthy_since: float | None = None

    def update(self, t: float, ekf: NavEkf) -> bool:
        """Check ``ekf`` at time t; True when healthy."""
        self.reason = self._check(ekf)
        if self.reason is None:
            self.last_healthy_t, self.unhealthy_since = t, None
        elif self.unhealthy_since is None:
            self.unhealthy_since = t
        return self.reason is None

    def unhealthy_for_s(self, t: float) -> float:
        """How long it has been unhealthy at t; 0 when healthy."""
        return 0.0 if self.unhealthy_since is None else t - self.unhealthy_since

    def _check(self, ekf: NavEkf) -> str | None:
        P = ekf.covariance
        if not np.all(np.isfinite(P)):
            return "covariance not finite"
        try:
            np.linalg.cholesky(P)
        except np.linalg.LinAlgError:
            return "covariance not positive definite"
        sd = math.sqrt(float(np.trace(P[POS, POS])))
        if sd > self.max_position_sd_m:
            return f"position sd {sd:.1f} m"
        for sensor, n in ekf.rejected_in_a_row.items():
            if n >= self.max_rejected_in_a_row:
                return f"{sensor} rejected {n} in a row"
        return None
