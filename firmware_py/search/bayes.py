"""A model-based capture: a particle filter over the target's position (the strong baseline
of the source-seeking literature).

Each member keeps its own belief of where the alliance's target is: particles drawn
uniformly in the capture box (the ball of ``reach_m`` around where the target was noticed,
inside the world), weighted by every reading the robot takes on its way (thinned by
spacing) and by the one reading each peer's SHARE carries.

The model. What the robots believe of Eq. 1 is ``self.signal``; it may differ from the
world's (a model mismatch). A particle is a target position x and a gain G: the reading
a robot at p takes is modelled as s = max(0, G m 10^(F/10) + N), m = Eq. 1(|p - x|) as
believed, F ~ N(0, fading_db), N ~ N(0, noise). G stands for what the robot cannot know
of the level: a believed I_max that is off (by 30%, say) is a G of 1/1.3 to be learnt,
not an error that biases the position. Readings at several distances fix it: their
ratios do not depend on it. G's prior is log-uniform over [1/(1+r), 1+r] (``gain_range``).

The likelihood. s = max(0, G m 10^(F/10) + N) has no closed form; we use a Gaussian in
the log domain, u = ln(s + c) with a small offset c > 0 (so that s = 0, and I_min = 0,
stay finite). By the delta method u ~ N(ln(Gm + c), sigma^2),

    sigma^2 = (Gm / (Gm + c))^2 (sigma_F^2 + kappa^2) + (noise / (Gm + c))^2,
    sigma_F = fading_db ln(10) / 10.

The first term is the multiplicative error: the fading, and ``kappa`` (``model_error``),
what a gain does not absorb of the believed Eq. 1 being wrong (its shape). In the log
domain a relative error costs the same at every level, where a Gaussian in s would punish
it more the stronger the signal. The second is the additive noise, which matters only
where Gm is small. Robustness to a model still more wrong: a floor on the likelihood, as
a mixture with a broad outlier density (weight ``outlier``, uniform in u over [ln c,
ln(I_max + c)]). One reading the model cannot explain (a second target's glow, a wrong
DIS_max, a fade deeper than Gaussian) costs a particle at most a bounded factor, so the
posterior never collapses on a few inconsistent readings. The log-likelihood is also
tempered (times ``temper`` <= 1): readings a step apart share their model error, so they
are not fully independent evidence.

Resampling is systematic, when the effective sample size falls below ``resample_below``
N, with a Gaussian jitter of a fraction of the spread (a regularised filter). When the
particles explain a reading far worse than its likelihood's peak (a peer's strong reading
near a target this robot's belief has not found yet) part of them is redrawn from the
shell that reading implies (sensor resetting): a prior far wider than one reading's
likelihood otherwise starves the filter.

Where to go next is Thompson sampling: draw one particle from the posterior and head for
it (the one-step box shortens the move). It balances exploring and closing in by itself,
and, with each member drawing its own particle, spreads the alliance over the plausible
positions, where their readings discriminate best. Once the posterior is tight (its
spread below ``tight`` lock radii) a draw adds nothing but noise: the robot heads for the
posterior mean.

Cost: readings are fused in batches (``batch``, and always before a decision), so each
numpy call runs over batch x N values rather than N: a reading costs a few microseconds.

What the robot keeps as its food source is still the best position it measured (the
base's greedy bookkeeping, which the brain's ``best()`` reads); what it shares is its
latest reading, position and S, which the peers fuse as one reading.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from firmware_py.search.capture import Capture, Source
from firmware_py.search.knowledge import Knowledge
from firmware_py.search.types import SearchParams, SignalModel, Vec

Arr = NDArray[np.float64]
_LOG_SQRT_2PI = 0.5 * math.log(2 * math.pi)


@dataclass(frozen=True)
class BayesParams:
    particles: int = 500
    spacing_m: float = 0.5  # own readings closer than this to the last fused one are skipped
    batch: int = 8  # readings fused at once (the posterior is brought up to date to decide)
    gain_range: float = 0.5  # the level may be off by up to this factor: G in [1/1.5, 1.5]
    model_error: float = 0.1  # kappa: relative error of the believed Eq. 1 a gain leaves
    outlier: float = 0.05  # the likelihood floor: weight of the broad outlier density
    temper: float = 0.5  # the log-likelihood's weight (<= 1)
    jitter: float = 0.2  # regularisation after resampling, as a fraction of the spread
    jitter_min_m: float = 0.05  # and at least this (m, standard deviation)
    resample_below: float = 0.5  # resample when the effective sample size falls below this
    tight: float = 1.0  # head for the mean when the spread is below tight x lock radius
    draws: int = 1  # Thompson draws per decision; the robot heads for the nearest of them
    # sensor resetting: when the particles explain a reading this much worse than its
    # likelihood's peak, this fraction of them is redrawn from the shell the reading implies
    reset_below: float = 0.05
    reset_fraction: float = 0.2

    def __post_init__(self) -> None:
        if self.particles < 2 or self.batch < 1 or self.draws < 1:
            raise ValueError("particles must be at least 2, batch and draws at least 1")
        if not (0 < self.temper <= 1 and 0 < self.outlier < 1 and self.gain_range >= 0):
            raise ValueError("temper in (0, 1], outlier in (0, 1), gain_range >= 0")
        if not (0 <= self.reset_fraction < 1 and 0 <= self.resample_below <= 1):
            raise ValueError("reset_fraction in [0, 1), resample_below in [0, 1]")


def eq1(d: Arr, signal: SignalModel) -> Arr:
    """Eq. 1 element-wise, vectorised (``protocol.scenario.signal_model.intensity`` loops)."""
    inner = np.where(d <= signal.dis_min_m, signal.i_max, signal.i_max / np.maximum(d, 1e-9))
    return np.where(d > signal.dis_max_m, signal.i_min, inner)


class BayesCapture(Capture):
    """Capture by a particle filter over the target's position and gain, and Thompson
    sampling (see the module docstring)."""

    def __init__(
        self,
        robot_id: int,
        knowledge: Knowledge,
        params: SearchParams,
        rng: np.random.Generator,
        signal: SignalModel,
        centre: Vec,
        reach_m: float,
        bayes: BayesParams | None = None,
    ) -> None:
        super().__init__(robot_id, knowledge, params, rng, signal, centre, reach_m)
        self.bp = bp = bayes or BayesParams()
        self.role = "thompson"
        self.fused = 0  # readings fused (own and peers')
        self.resamples = 0
        self.resets = 0
        # the reading model's constants
        self._c = c = max(signal.noise, 1e-3 * signal.i_max, 1e-6)
        f = signal.fading_db * math.log(10.0) / 10.0
        self._mult_var = max(f * f + bp.model_error**2, 1e-6)
        # the additive noise, at least a tenth of c: a noise-free model must not divide by 0
        self._noise2 = max(signal.noise, 0.1 * c) ** 2
        self._log_keep = math.log1p(-bp.outlier) - _LOG_SQRT_2PI
        # the floor: eps times a uniform density of u over [ln c, ln(I_max + c)]
        self._floor = bp.outlier / math.log((signal.i_max + c) / c)
        # the best a ranged reading can score (the Gaussian's peak, where Gm >> c)
        self._peak = math.exp(self._log_keep - 0.5 * math.log(self._mult_var)) + self._floor
        self._lo = np.full(3, knowledge.radius)
        self._hi = knowledge.size - knowledge.radius
        self._log_gain_max = math.log1p(max(bp.gain_range, 0.0))
        n = bp.particles
        g = self.rng.uniform(-self._log_gain_max, self._log_gain_max, n)
        self._set(self._prior(n), g)
        self._pending: list[tuple[Vec, float]] = []
        self._last_own: Vec | None = None
        self._latest: tuple[Vec, float] | None = None
        self._seen: deque[tuple[float, ...]] = deque(maxlen=256)

    def _prior(self, n: int) -> Arr:
        """N points uniform in the ball of reach_m around centre, inside the world."""
        out: list[Arr] = []
        have = 0
        for _ in range(32):
            v = self.rng.normal(size=(2 * n, 3))
            v /= np.linalg.norm(v, axis=1, keepdims=True)
            r = self.reach_m * self.rng.random(2 * n) ** (1.0 / 3.0)
            pts = self._inside(self.centre + v * r[:, None])
            out.append(pts)
            have += len(pts)
            if have >= n:
                break
        pts = np.concatenate(out)[:n]
        if len(pts) < n:  # a sliver of a box: clamp the rest in
            extra = self.centre + self.rng.uniform(-self.reach_m, self.reach_m, (n - len(pts), 3))
            pts = np.concatenate([pts, np.clip(extra, self._lo, self._hi)])
        return pts

    def _inside(self, pts: Arr) -> Arr:
        return pts[np.all((pts >= self._lo) & (pts <= self._hi), axis=1)]

    def _set(self, x: Arr, log_gain: Arr) -> None:
        """New particles (positions, ln G), all of equal weight."""
        self._x = np.ascontiguousarray(x)
        self._xm2 = np.ascontiguousarray(-2.0 * x.T)  # (3, N): -2 x, for p @ (-2 x)
        self._sq = np.einsum("ij,ij->i", x, x)  # |x|^2
        self._g = np.clip(log_gain, -self._log_gain_max, self._log_gain_max)
        self._gain = np.exp(self._g)
        self.logw = np.zeros(len(x))

    # --- the belief (each brought up to date with the readings pending)
    @property
    def particles(self) -> Arr:
        """The particles' positions, one row per particle."""
        self.flush()
        return self._x

    @property
    def log_gain(self) -> Arr:
        """Each particle's ln G."""
        self.flush()
        return self._g

    def weights(self) -> Arr:
        self.flush()
        w = np.exp(self.logw - self.logw.max())
        return w / w.sum()

    def estimate(self) -> tuple[Vec, float]:
        """The posterior mean position and its spread (root of the covariance's trace, m)."""
        w = self.weights()
        mean = w @ self._x
        spread = math.sqrt(max(float(w @ self._sq) - float(mean @ mean), 0.0))
        return mean, spread

    def gain(self) -> float:
        """The posterior mean of G."""
        return float(self.weights() @ self._gain)

    # --- fusing
    def loglik(self, p: Arr, s: Arr) -> Arr:
        """ln L(s_b | particle) for readings S (B,) at P (B, 3): (B, N), not tempered."""
        d2 = p @ self._xm2
        d2 += self._sq
        d2 += np.einsum("ij,ij->i", p, p)[:, None]
        np.maximum(d2, 0.0, out=d2)
        gm = eq1(np.sqrt(d2), self.signal)
        gm *= self._gain
        a = gm + self._c
        q = gm / a
        var = self._mult_var * q * q
        var += self._noise2 / (a * a)
        r = np.log(np.maximum(s, 0.0) + self._c)[:, None] - np.log(a)
        z = self._log_keep - 0.5 * (r * r / var + np.log(var))
        return np.log(np.exp(z) + self._floor)

    def flush(self) -> None:
        """Fuse the readings pending, in order. The batch's weights are computed at once;
        where a reading would leave the effective sample size below ``resample_below`` N,
        or the particles cannot explain it (``reset_below``), the filter resamples (or
        resets) there and fuses the rest with the new particles."""
        bp = self.bp
        n = len(self.logw)
        while self._pending:
            p = np.array([q for q, _ in self._pending])
            s = np.array([v for _, v in self._pending])
            self._pending = []
            ll = self.loglik(p, s)
            cum = np.cumsum(ll, axis=0)
            cum *= bp.temper
            cum += self.logw
            cum -= cum.max(axis=1, keepdims=True)
            w = np.exp(cum)  # the weights after each reading
            total = w.sum(axis=1)
            degenerate = total * total < bp.resample_below * n * np.einsum("ij,ij->i", w, w)
            if bp.reset_fraction > 0:
                before = np.vstack([np.exp(self.logw - self.logw.max()), w[:-1]])
                explained = np.einsum("ij,ij->i", np.exp(ll), before)
                explained /= before.sum(axis=1) * self._peak
                ranged = s > self.signal.i_max / self.signal.dis_max_m
                unexplained = ranged & (explained < bp.reset_below)
            else:
                unexplained = np.zeros(len(s), dtype=bool)
            events = np.flatnonzero(degenerate | unexplained)
            if len(events) == 0:
                self.logw = cum[-1].copy()
                self.fused += len(s)
                return
            k = int(events[0])
            self.logw = cum[k].copy()
            self.fused += k + 1
            if unexplained[k]:
                self._reset(p[k], float(s[k]))
            else:
                self._resample(w[k] / total[k])
            self._pending = [(p[j], float(s[j])) for j in range(k + 1, len(s))]

    def _systematic(self, w: Arr, n: int) -> NDArray[np.intp]:
        """N indices by systematic resampling of the normalised weights W."""
        u = (self.rng.random() + np.arange(n)) / max(n, 1)
        return np.minimum(np.searchsorted(np.cumsum(w), u), len(w) - 1)

    def _resample(self, w: Arr) -> None:
        """Systematic resampling, then a small Gaussian jitter (a regularised filter)."""
        n = len(w)
        x, g = self._x, self._g
        mean = w @ x
        std = np.sqrt(np.maximum(w @ (x * x) - mean * mean, 0.0))
        g_std = math.sqrt(max(float(w @ (g * g)) - float(w @ g) ** 2, 0.0))
        idx = self._systematic(w, n)
        sigma = np.maximum(self.bp.jitter * std, self.bp.jitter_min_m)
        x = np.clip(x[idx] + self.rng.normal(size=(n, 3)) * sigma, self._lo, self._hi)
        g = g[idx] + self.rng.normal(size=n) * max(self.bp.jitter * g_std, 1e-3)
        self._set(x, g)
        self.resamples += 1

    def _reset(self, p: Vec, s: float) -> None:
        """Sensor resetting (Lenser and Veloso): resample the posterior down to (1 - f) N
        particles and draw the other f N from the shell the reading S at P implies, each
        with a gain of a particle drawn from the posterior, all of equal weight."""
        n = len(self.logw)
        k = max(1, round(self.bp.reset_fraction * n))
        w = np.exp(self.logw)
        w /= w.sum()
        kept = self._systematic(w, n - k)
        g = self._g[self._systematic(w, 2 * k)][self.rng.permutation(2 * k)]
        sig = self.signal
        u = math.log(s + self._c) + math.sqrt(self._mult_var) * self.rng.normal(size=2 * k)
        m = (np.exp(u) - self._c) / np.exp(g)  # what Eq. 1, as believed, would read
        d = np.where(
            m >= sig.i_max,
            sig.dis_min_m * self.rng.random(2 * k) ** (1 / 3),
            np.clip(sig.i_max / np.maximum(m, 1e-9), sig.dis_min_m, sig.dis_max_m),
        )
        v = self.rng.normal(size=(2 * k, 3))
        shell = p + v / np.linalg.norm(v, axis=1, keepdims=True) * d[:, None]
        ok = np.all((shell >= self._lo) & (shell <= self._hi), axis=1)
        new_x, new_g = shell[ok][:k], g[ok][:k]
        more = self._systematic(w, k - len(new_x))  # the shell leaves the world: keep more
        self._set(
            np.concatenate([self._x[kept], new_x, self._x[more]]),
            np.concatenate([self._g[kept], new_g, self._g[more]]),
        )
        self.resets += 1

    # --- the readings
    def _add(self, p: Vec, s: float) -> None:
        self._pending.append((p, s))
        if len(self._pending) >= self.bp.batch:
            self.flush()

    def observe(self, p: Vec, s: float) -> None:
        """Every reading on the way: the latest is what SHARE carries; those at least
        ``spacing_m`` apart are fused."""
        p = np.array(p, dtype=np.float64)
        self._latest = (p, float(s))
        last = self._last_own
        if last is not None and float((p - last) @ (p - last)) < self.bp.spacing_m**2:
            return
        self._last_own = p
        self._add(p, float(s))

    def shared(self) -> tuple[Source, int]:
        """The latest reading (fitness = S, trials 0); the own source until there is one."""
        assert self.own is not None
        if self._latest is None:
            return self.own, 0
        p, s = self._latest
        return Source(p, s, 0, self.own.t), 0

    def on_share(
        self, src: int, position: Vec, fitness: float, trials: int, t: float, source: int = 0
    ) -> None:
        """A peer's SHARE: one reading (position, S), fused once however often it is heard."""
        if src == self.id:
            return
        pos = np.asarray(position, dtype=np.float64)
        key = (float(src), *(round(float(v), 1) for v in pos), round(float(fitness), 2))
        if key not in self._seen:
            self._seen.append(key)
            self._add(pos.copy(), float(fitness))
        old = self.peers.get(src)
        if old is None or fitness >= old.fitness or t - old.t > self.params.share_max_age_s:
            self.peers[src] = Source(pos, fitness, trials, t)  # the peer's best, for best()
        else:
            self.peers[src] = Source(old.position, old.fitness, old.trials, t)

    # --- where next
    def lock_radius(self) -> float:
        """Within this of the target S reaches lock, as the posterior gain puts it."""
        return self.signal.radius(self.signal.lock / self.gain())

    def _draw(self, p: Vec, t: float) -> Vec:
        """Thompson sampling: one particle drawn by weight; the mean once the posterior is
        tighter than the lock radius."""
        mean, spread = self.estimate()
        if spread < self.bp.tight * self.lock_radius():
            self.role = "mean"
            return mean
        self.role = "thompson"
        cdf = np.cumsum(np.exp(self.logw))
        u = self.rng.random(self.bp.draws) * cdf[-1]
        j = np.minimum(np.searchsorted(cdf, u), len(cdf) - 1)
        # of several draws, the nearest: the plausible target it reaches soonest
        k = int(np.argmin(np.sum((self._x[j] - p) ** 2, axis=1))) if len(j) > 1 else 0
        return self._x[j[k]].copy()

    def _propose(self, p: Vec, t: float, n: int) -> list[Vec]:
        """One draw whatever ``n``: no pre-screen ranks it, the posterior already is the
        signal model."""
        return [self._draw(p, t)]

    def _update(self, q: Vec, fit: float, t: float) -> None:
        self.greedy(q, fit, t)  # the food source stays the best measured position
