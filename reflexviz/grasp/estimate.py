"""A stability decision that sees through the sensor's noise (not in the paper, whose rule
lifts on the first sample with f below the threshold).

Each finger's contact direction is averaged in its tip's own frame, where the contact stays
nearly put while the tip moves: an exponential average with weight α = 1 − exp(−Δt / τ) per sample,
keeping, per finger, the sum of its squared weights (the factor by which the average's
variance is one sample's) and a running estimate of one sample's noise from the differences
of consecutive samples (a contact that moves on the tip moves little in one period, where
the residuals against a lagging average would count its motion as noise).
From the averaged contacts, f̂ = Σ φ̂_j (eq. 10) and its standard deviation σ_f by linear
propagation; the grasp is judged stable when the upper bound f̂ + z σ_f is below the
threshold, z the standard normal quantile of the confidence asked for. No sensor model is
assumed: the noise is the one the samples show (what a contact moves in a period shows as
noise too, which only makes the bound more cautious).

Pure numpy, no I/O; the controller updates a :class:`ContactAverage` once per tactile sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

WARM_WINDOWS = 1.0
"""A finger's average is trusted once its contact has lasted this many windows τ (its noise
estimate needs residuals, and the first samples weigh the most)."""


@dataclass(frozen=True)
class ContactAverage:
    """Each finger's averaged unit contact direction in its tip frame (NaN rows: no contact
    yet), the sum of squared weights ``w2`` of its samples, one sample's per-axis noise
    variance ``noise`` (rad², on the unit sphere), the samples averaged, ``count``, when its
    contact began, ``since`` (s), its last sample ``last`` and when that came, ``seen`` (s),
    and the last update's time ``stamp``."""

    direction: np.ndarray
    w2: np.ndarray
    noise: np.ndarray
    count: np.ndarray
    since: np.ndarray
    last: np.ndarray
    seen: np.ndarray
    stamp: float = math.nan

    @staticmethod
    def empty(m: int) -> "ContactAverage":
        return ContactAverage(np.full((m, 3), np.nan), np.ones(m), np.zeros(m), np.zeros(m, dtype=int),
                              np.full(m, np.nan), np.full((m, 3), np.nan), np.full(m, np.nan))

    def update(self, directions: np.ndarray, now: float, tau: float, hold: float = 0.0) -> "ContactAverage":
        """One sample taken at ``now`` (s), averaged with time constant ``tau`` (s):
        ``directions`` (m, 3), unit rows, NaN rows for fingers without contact. A finger's
        average is kept through a loss shorter than ``hold`` (s; the controller's contact
        debounce: a sensor near its force floor drops a contact for a tick or two) and
        restarts after a longer one. The difference of two consecutive samples has variance
        2σ² per axis; two axes lie in the tangent plane."""
        alpha = 1.0 - math.exp(-(now - self.stamp) / tau) if math.isfinite(self.stamp) else 1.0
        d = np.asarray(directions, dtype=float)
        touching = np.isfinite(d).all(axis=1)
        kept = ~touching & (self.count > 0) & (now - self.seen < hold - 1e-9)
        first = touching & (self.count == 0)
        more = touching & (self.count > 0)
        direction = np.where(first[:, None], d, self.direction)
        w2 = np.where(first, 1.0, self.w2)
        noise = np.where(first, 0.0, self.noise)
        if more.any():
            e = d[more] - self.last[more]
            sample = np.einsum("ij,ij->i", e, e) / 4.0
            k = self.count[more]
            beta = np.maximum(alpha, 1.0 / k)  # the differences' own average: a plain mean until 1/α of them
            noise[more] = (1 - beta) * self.noise[more] + beta * sample
            mean = (1 - alpha) * self.direction[more] + alpha * d[more]
            direction[more] = mean / np.linalg.norm(mean, axis=1, keepdims=True)
            w2[more] = (1 - alpha) ** 2 * self.w2[more] + alpha ** 2
        live = touching | kept
        count = np.where(touching, self.count + 1, np.where(kept, self.count, 0))
        since = np.where(first, now, np.where(live, self.since, np.nan))
        direction[~live] = np.nan
        return ContactAverage(direction, np.where(live, w2, 1.0), np.where(live, noise, 0.0), count, since,
                              np.where(touching[:, None], d, np.where(kept[:, None], self.last, np.nan)),
                              np.where(touching, now, np.where(kept, self.seen, np.nan)), float(now))

    def warm(self, now: float, tau: float) -> bool:
        """Every finger's contact has lasted WARM_WINDOWS windows τ (NaN: a finger without one)."""
        return bool(np.all(now - self.since >= WARM_WINDOWS * tau - 1e-9))


def stability_bound(gradients: np.ndarray, normals: np.ndarray, average: ContactAverage, radii: np.ndarray) -> float:
    """σ_f of f̂ = Σ φ̂_j at the averaged contacts. A tangent error δ_i of finger i's averaged
    direction (per-axis variance w2_i σ_i²) moves its normal by δ_i and its contact by r_i δ_i,
    so f moves by at most (r_i ‖(I − n_i n_iᵀ) Σ_j ∇_{c_i} φ_j‖ + 1) ‖δ_i‖ (‖∂φ_i/∂n_i‖ ≤ 1
    in the tangent plane); the fingers' errors are independent.
    ``gradients``: G[j, i] = ∇_{c_i} φ_j (:func:`reflexviz.grasp.angles_and_gradients`), (m, m, 3)."""
    g = gradients.sum(axis=0)  # Σ_j ∇_{c_i} φ_j, (m, 3)
    tangent = g - np.einsum("ij,ij->i", g, normals)[:, None] * normals
    slope = radii * np.linalg.norm(tangent, axis=1) + 1.0
    variance = 2.0 * average.w2 * average.noise  # two tangent axes
    return float(math.sqrt(float(np.sum(slope ** 2 * variance))))


def confidence_z(confidence: float) -> float:
    """The standard normal quantile: P(f < f̂ + z σ_f) = confidence."""
    return NormalDist().inv_cdf(confidence)
