"""The lock's test: is the robot inside the lock radius, given readings that fade?

Without fading one reading at the lock level locks (the paper's rule). With log-normal
fading of σ dB a reading is the level times a factor whose log is normal, so the mean log
of readings taken at one place estimates the level there, and the test asks that its
one-sided lower confidence bound clear the lock level.

A robot hovering near a target looks again with every reading over the level. A bound of
fixed confidence is then crossed by chance sooner or later by a robot just outside the
radius (3 of the Bayesian filter's 43 locks at 2 dB lay beyond it). So the confidence is
spent over the looks: the k-th look of an episode tests at α / (k (k + 1)), which sums to
α over every look there can be, and it takes the readings since the first look, so the
bound narrows as the sample grows. An episode is one alliance, or the cruise between two.

Measured at the radius itself, 1 500 hovers of 400 readings each: a false lock in 7% of
hovers at 1 dB and 3% at 2 and 3 dB, against all of them with a fixed 95%. It is a
little over α at 1 dB because a look is called by a reading over the level, and
there the first looks' samples are little more than that reading. Counting every reading
as a look would bound it strictly, but an alliance's looks would then start at the count
of all its readings so far, and a robot arriving at the target would need to come much
closer to lock.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Hashable
from statistics import NormalDist

from firmware_py.search.types import Vec

LOCK_ALPHA = 0.05  # spent over an episode's looks: near its chance of a false lock
WINDOW = 4  # readings kept, in units of the first look's sample


def look_z(k: int) -> float:
    """The bound's z at the k-th look (1-based): one-sided at α / (k (k + 1))."""
    return NormalDist().inv_cdf(1.0 - LOCK_ALPHA / (k * (k + 1)))


class LockTest:
    """Readings in, a verdict at each reading over the level."""

    def __init__(self, level: float, fading_db: float, confirm: int, near_m: float) -> None:
        self.level = level
        self.sigma = fading_db * math.log(10.0) / 10.0  # of a reading's natural log
        self._readings: deque[tuple[Vec, float]] = deque()
        self._episode: Hashable = None
        self._looks = 0
        self.configure(confirm, near_m)

    def configure(self, confirm: int, near_m: float) -> None:
        """The first look's sample, and the distance within which readings count as taken
        in one place; the readings so far are kept (new settings, the same robot)."""
        self.confirm, self.near_m = confirm, near_m
        self._readings = deque(self._readings, maxlen=WINDOW * confirm)

    def add(self, p: Vec, s: float) -> None:
        self._readings.append((p, s))

    def confirms(self, p: Vec, episode: Hashable) -> bool:
        """Does the latest reading (taken at p, at the level) lock? ``episode`` names the
        alliance the robot is in (None: cruising); the looks are counted within it."""
        if self.sigma == 0.0:
            return True  # the reading that reached the lock level is enough
        here = [s for q, s in self._readings if math.dist(q, p) <= self.near_m]
        if len(here) < self.confirm:
            return False
        if episode != self._episode:
            self._episode, self._looks = episode, 0
        self._looks += 1
        sample = here[-(self.confirm + self._looks - 1) :]
        mean_log = sum(math.log(max(s, 1e-6)) for s in sample) / len(sample)
        bound = mean_log - look_z(self._looks) * self.sigma / math.sqrt(len(sample))
        return bound >= math.log(self.level)

    def locked(self) -> None:
        """A lock ends the episode: the next one starts afresh."""
        self._episode, self._looks = None, 0
