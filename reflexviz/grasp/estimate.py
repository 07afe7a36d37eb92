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

The noise reads each φ_j high: φ_j is the norm of the deviation of n̄_j from the chord d_j (eq.
10), and E|v + e|² = |v|² + E|e|² for zero-mean noise e, so E φ_j is above the true φ_j, by about
σ²/(2φ_j) where the noise is small against it and by up to √(π/2) σ at a grasp the noise
swamps. The de-biased estimate (:class:`SquareAverage`) averages φ_j² too and subtracts the
noise's share of it, B_j = E|e_j|² = ½ E|Δu_j|² from the consecutive differences of each
finger's deviation vector u_j (:func:`deviations`, |u_j| = φ_j): still no sensor model, only
the noise the samples show.

Pure numpy, no I/O; the controller updates an :class:`AngleAverage` once per tactile sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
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
    squares: "SquareAverage | None" = None
    """The de-biased estimate's averages (None unless the samples came with deviation vectors)."""

    @staticmethod
    def empty(m: int) -> "AngleAverage":
        return AngleAverage(np.full(m, np.nan))

    @property
    def f(self) -> float:
        """f̄ = Σ φ̄_j."""
        return math.fsum(self.angles.tolist())

    def update(self, angles: np.ndarray, now: float, tau: float, hold: float = 0.0,
               deviations: np.ndarray | None = None) -> "AngleAverage":
        """One sample taken at ``now`` (s), averaged with time constant ``tau`` (s): ``angles``
        (m,), NaN unless every finger touches, and for the de-biased estimate each finger's
        deviation vector u_j (m, 3; :func:`deviations`). The average is kept through a loss shorter
        than ``hold`` (s; the controller's contact debounce: a sensor near its force floor drops a
        contact for a tick or two) and restarts after a longer one. The difference of two
        consecutive samples has twice one sample's variance. A sample no newer than the last
        (``now`` ≤ its time: a robot's tick that ran on the sample held) is no new information
        and leaves the average as it is; taken again, its difference would read no noise."""
        if now <= self.stamp:
            return self
        a = [float(v) for v in angles]  # plain floats: a handful of fingers, fewer than numpy's overhead
        f = math.fsum(a)
        if not math.isfinite(f):
            if self.count > 0 and now - self.seen < hold - 1e-9:
                return replace(self, stamp=now)
            return AngleAverage(np.full(len(a), np.nan), stamp=now)
        if self.count == 0:
            first = None if deviations is None else SquareAverage.first(np.array(a), deviations)
            return AngleAverage(np.array(a), 1.0, 0.0, 1, now, f, now, now, squares=first)
        alpha = 1.0 - math.exp(-(now - self.stamp) / tau)
        beta = max(alpha, 1.0 / self.count)  # the differences' own average: a plain mean until 1/α of them
        noise = (1 - beta) * self.noise + beta * 0.5 * (f - self.last) ** 2
        mean = np.array([(1 - alpha) * old + alpha * new for old, new in zip(self.angles.tolist(), a)])
        squares = None if deviations is None or self.squares is None else \
            self.squares.update(np.array(a), deviations, alpha, beta)
        return AngleAverage(mean, (1 - alpha) ** 2 * self.w2 + alpha ** 2, noise, self.count + 1, self.since, f, now,
                            now, alpha, squares)

    def warm(self, now: float, tau: float) -> bool:
        """Every finger's contact has lasted WARM_WINDOWS windows τ."""
        return self.count > 1 and now - self.since >= WARM_WINDOWS * tau - 1e-9

    def bound(self, confidence: float) -> float:
        """t σ_f̄: the margin by which f̄ must lie under the threshold. σ_f̄² = w2 · noise; t is
        Student's quantile for the differences the noise rests on: count − 1 of them, at most the
        2/α − 1 that an exponential average of weight α keeps, two thirds of that in effect (the
        squares of neighbouring differences, which share a sample, correlate by ρ² = 1/4)."""
        return self.quantile(confidence) * math.sqrt(self.w2 * self.noise)

    def quantile(self, confidence: float) -> float:
        """t: Student's quantile for the differences the noise estimates rest on (see :meth:`bound`)."""
        return student_t(confidence, max(1.0, min(self.count - 1.0, 2.0 / self.alpha - 1.0) / 1.5))

    def debiased(self, confidence: float) -> tuple[np.ndarray, float]:
        """The de-biased angles φ̂_j = √max(q_j, 0), q_j = mean φ_j² − B_j, and the margin on
        f̂ = Σ φ̂_j at ``confidence``: each finger's bound on q_j, q_j + t σ_q, taken back to an
        angle, √max(q_j + t σ_q, 0) − φ̂_j = δ_j, combined as √Σ δ_j² (the fingers' noises are
        independent). σ_q² = w2 V_j + 1.5 w2 B_j², V_j one sample's variance of φ_j² and the
        second term the noise estimate's own (its samples χ²-distributed, neighbours sharing
        one). In squares the bound stays finite at φ → 0, where a margin on √q would not.
        Needs :attr:`squares` (samples with deviation vectors)."""
        sq = self.squares
        if sq is None:
            raise ValueError("the de-biased estimate needs samples with deviation vectors")
        q = sq.squares - sq.spread
        spread = self.quantile(confidence) * np.sqrt(self.w2 * (sq.square_noise + 1.5 * sq.spread ** 2))
        phi = np.sqrt(np.maximum(q, 0.0))
        delta = np.sqrt(np.maximum(q + spread, 0.0)) - phi
        return phi, math.sqrt(float(delta @ delta))


@dataclass(frozen=True)
class SquareAverage:
    """The de-biased estimate's running averages, with the weights of :class:`AngleAverage`: of
    φ_j² (``squares``), of the noise's share of φ_j², B_j = ½ |Δu_j|² (``spread``), of one sample's
    variance of φ_j², ½ (Δφ_j²)² (``square_noise``), and the last sample's u_j and φ_j²."""

    squares: np.ndarray
    spread: np.ndarray
    square_noise: np.ndarray
    last_deviations: np.ndarray
    last_squares: np.ndarray

    @staticmethod
    def first(angles: np.ndarray, deviations: np.ndarray) -> "SquareAverage":
        sq = angles ** 2
        return SquareAverage(sq, np.zeros_like(sq), np.zeros_like(sq), np.array(deviations, dtype=float), sq)

    def update(self, angles: np.ndarray, deviations: np.ndarray, alpha: float, beta: float) -> "SquareAverage":
        """One more sample: φ_j² averaged with weight α, the differences with weight β."""
        u, sq = np.array(deviations, dtype=float), angles ** 2
        jump = 0.5 * np.sum((u - self.last_deviations) ** 2, axis=1)
        return SquareAverage((1 - alpha) * self.squares + alpha * sq, (1 - beta) * self.spread + beta * jump,
                             (1 - beta) * self.square_noise + beta * 0.5 * (sq - self.last_squares) ** 2, u, sq)


def deviations(c: np.ndarray, n: np.ndarray, opposition: np.ndarray) -> np.ndarray:
    """Each finger's deviation vector u_j (m, 3): the rotation vector φ_j (n̄_j × d̂_j) / ‖n̄_j × d̂_j‖,
    |u_j| = φ_j (eq. 10), zero where n̄_j ∥ d̂_j; d_j = Σ_i W[j, i] c_i, W = ``opposition``
    (:func:`reflexviz.grasp.stability.opposition`), n̄_j the unit mean normal of j's side (the i
    with W[j, i] < 0), as the angles are computed. Its consecutive differences show the noise on
    φ_j in both tangent directions (a scalar φ_j's show one, and less of it where the noise swamps
    φ_j); as a rotation vector rather than sin φ_j its noise adds to φ_j² as it does to |u_j|² up to
    large noise (at 2.5 mm on a 10 mm tip, 14° a direction, √(mean φ² − B) is within 5 % of φ, where
    the sine's reads 10 % low and the plain mean of φ 2.6 times high)."""
    W = np.asarray(opposition, dtype=float)
    d = W @ c
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
    side = np.where(W < 0.0, 1.0, 0.0) @ n
    side /= np.maximum(np.linalg.norm(side, axis=1, keepdims=True), 1e-300)
    axis = np.cross(side, d)
    sin = np.linalg.norm(axis, axis=1)
    phi = np.arctan2(sin, np.sum(side * d, axis=1))
    return axis * np.where(sin > 1e-12, phi / np.maximum(sin, 1e-12), 0.0)[:, None]


def student_t(confidence: float, dof: float) -> float:
    """Student's t quantile, P(T < t) = confidence, by the Cornish–Fisher expansion in 1/ν
    about the normal quantile z (within 1 % of the exact value for ν ≥ 5 at 0.95)."""
    z = NormalDist().inv_cdf(confidence)
    return z + (z ** 3 + z) / (4 * dof) + (5 * z ** 5 + 16 * z ** 3 + 3 * z) / (96 * dof ** 2)
