"""Boltzmann acceptance for the cruise walk (III-A, Eq. 6 and 7), sign fixed for maximising.

E is maximised, so a better move has dE = E(new) - E(old) >= 0 and is always taken; a
worse one is taken with probability exp(dE / T) < 1. The paper's exp(-dE / T) would be
greater than one for every worse move and accept it always (DESIGN.md §3).
"""

from __future__ import annotations

import math


def acceptance_probability(delta_e: float, temperature: float) -> float:
    """U(dE) for maximisation: 1 for dE >= 0, exp(dE / T) otherwise."""
    if delta_e >= 0:
        return 1.0
    return math.exp(delta_e / temperature)


def accept(delta_e: float, temperature: float, u: float) -> bool:
    """Eq. 7 with a uniform draw ``u`` in [0, 1)."""
    return u < acceptance_probability(delta_e, temperature)


class TemperatureSchedule:
    """Geometric cooling T_k = max(t_min, t0 * decay^k); k counts accepted steps.

    Early in a cruise the walk still steps towards walls and peers now and then (it
    explores); as it cools it keeps clear of them. ``reset`` starts a new cruise hot.
    """

    def __init__(self, t0: float, decay: float, t_min: float) -> None:
        self.t0, self.decay, self.t_min = t0, decay, t_min
        self.k = 0

    @property
    def temperature(self) -> float:
        return max(self.t_min, self.t0 * self.decay**self.k)

    def cool(self) -> None:
        self.k += 1

    def reset(self) -> None:
        self.k = 0
