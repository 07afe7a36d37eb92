"""A stability decision that sees through the sensor's noise (not in the paper, whose rule
lifts on the first sample with f below the threshold).

A recursive estimate of f = Σ φ_j (eq. 10) with its variance, from the sensed angles alone:
each φ_j is averaged over time with the exponential weight α = 1 − exp(−Δt / τ) per sample,
keeping the sum of the squared weights ``w2`` (the factor by which the average's variance is
one sample's: α / (2 − α) in steady state) and a running estimate of one sample's variance of
f from the differences of consecutive samples (f moves little in one period, where residuals
against a lagging average would count its motion as noise). No sensor model is assumed: the
noise is the one the samples show. The grasp is judged stable when the upper bound
f̄ + t σ_f̄ is below the threshold, t the quantile of the confidence asked for, Student's for
the samples the noise estimate rests on (the normal one in the limit).

Why the angles and not the contacts: averaged in each tip's frame, the contacts lag where the
fingers' links turn as they slide, and the angles at the lagged contacts read 2–4° under the
true ones while CFGD adjusts on an ellipsoid (the lift then fired at 10.5° true on an average
of 8.6°). An average of the angles lags too, but while the adjustment descends f it lags
*above* the current value: the lift fires late, never early.

Pure numpy, no I/O; the controller updates an :class:`AngleAverage` once per tactile sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

WARM_WINDOWS = 1.0
"""The average is trusted once every finger's contact has lasted this many windows τ (its
noise estimate needs differences, and the first samples weigh the most)."""


@dataclass(frozen=True)
class AngleAverage:
    """The averaged angles φ̄_j (NaN: no sample yet), the sum of squared weights ``w2`` of the
    samples, one sample's variance of f ``noise`` (rad²), the samples averaged ``count``, when the
    contacts began ``since`` (s), the last sample's f ``last`` and when it came ``seen`` (s), and the
    last sample's weight ``alpha``."""

    angles: np.ndarray
    w2: float = 1.0
    noise: float = 0.0
    count: int = 0
    since: float = math.nan
    last: float = math.nan
    seen: float = math.nan
    stamp: float = math.nan
    alpha: float = 1.0

    @staticmethod
    def empty(m: int) -> "AngleAverage":
        return AngleAverage(np.full(m, np.nan))

    @property
    def f(self) -> float:
        """f̄ = Σ φ̄_j."""
        return math.fsum(self.angles.tolist())

    def update(self, angles: np.ndarray, now: float, tau: float, hold: float = 0.0) -> "AngleAverage":
        """One sample taken at ``now`` (s), averaged with time constant ``tau`` (s): ``angles``
        (m,), NaN unless every finger touches. The average is kept through a loss shorter than
        ``hold`` (s; the controller's contact debounce: a sensor near its force floor drops a
        contact for a tick or two) and restarts after a longer one. The difference of two
        consecutive samples has twice one sample's variance."""
        a = [float(v) for v in angles]  # plain floats: a handful of fingers, fewer than numpy's overhead
        f = math.fsum(a)
        if not math.isfinite(f):
            if self.count > 0 and now - self.seen < hold - 1e-9:
                return AngleAverage(self.angles, self.w2, self.noise, self.count, self.since, self.last, self.seen, now,
                                    self.alpha)
            return AngleAverage(np.full(len(a), np.nan), stamp=now)
        if self.count == 0:
            return AngleAverage(np.array(a), 1.0, 0.0, 1, now, f, now, now)
        alpha = 1.0 - math.exp(-(now - self.stamp) / tau)
        beta = max(alpha, 1.0 / self.count)  # the differences' own average: a plain mean until 1/α of them
        noise = (1 - beta) * self.noise + beta * 0.5 * (f - self.last) ** 2
        mean = np.array([(1 - alpha) * old + alpha * new for old, new in zip(self.angles.tolist(), a)])
        return AngleAverage(mean, (1 - alpha) ** 2 * self.w2 + alpha ** 2, noise, self.count + 1, self.since, f, now,
                            now, alpha)

    def warm(self, now: float, tau: float) -> bool:
        """Every finger's contact has lasted WARM_WINDOWS windows τ."""
        return self.count > 1 and now - self.since >= WARM_WINDOWS * tau - 1e-9

    def bound(self, confidence: float) -> float:
        """t σ_f̄: the margin by which f̄ must lie under the threshold. σ_f̄² = w2 · noise; t is
        Student's quantile for the differences the noise rests on: count − 1 of them, at most the
        2/α − 1 that an exponential average of weight α keeps, two thirds of that in effect (the
        squares of neighbouring differences, which share a sample, correlate by ρ² = 1/4)."""
        dof = max(1.0, min(self.count - 1.0, 2.0 / self.alpha - 1.0) / 1.5)
        return student_t(confidence, dof) * math.sqrt(self.w2 * self.noise)


def student_t(confidence: float, dof: float) -> float:
    """Student's t quantile, P(T < t) = confidence, by the Cornish–Fisher expansion in 1/ν
    about the normal quantile z (within 1 % of the exact value for ν ≥ 5 at 0.95)."""
    z = NormalDist().inv_cdf(confidence)
    return z + (z ** 3 + z) / (4 * dof) + (5 * z ** 5 + 16 * z ** 3 + 3 * z) / (96 * dof ** 2)
