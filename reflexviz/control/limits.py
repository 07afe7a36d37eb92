"""Constraint families of the joint-space QP (eq. 12): one box per joint (the velocity limits
and the horizon joint limits, both identity rows, merged) and the collision rows in force."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reflexviz.control import kernels
from reflexviz.robot.collision import Distances


@dataclass(slots=True)
class Rows:
    """lower ≤ A q̇ ≤ upper: the rows in force, ``active`` (ascending indices) out of the k rows
    that may come into force, A (len(active), n) theirs; the others are open and left out."""

    A: np.ndarray
    active: np.ndarray
    lower: np.ndarray
    upper: np.ndarray


class JointBox:
    """q̇_min ≤ q̇ ≤ q̇_max ∩ q_min ≤ q + q̇ H ≤ q_max, one box per joint:
    clip((q_min − q)/H, −v, v) ≤ q̇ ≤ clip((q_max − q)/H, −v, v), v = scale · q̇_max.
    A configuration already past a limit so asks for the fastest allowed return, never an
    infeasible problem; an unlimited joint (±inf) keeps its velocity box."""

    def __init__(self, q_min: np.ndarray, q_max: np.ndarray, vmax: np.ndarray):
        self.vmax = np.asarray(vmax, dtype=float)
        self._limits = np.stack([q_min, q_max]).astype(float)
        self._bounds = np.empty_like(self._limits)  # reused: the QP reads it before the next call
        self._scale, self._v = None, self.vmax

    def bounds(self, q: np.ndarray, horizon: float, scale: float) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper), each (n,), valid until the next call."""
        if scale != self._scale:
            if not scale >= 0:
                raise ValueError(f"the velocity scale must be non-negative, got {scale}")
            self._scale, self._v = scale, scale * self.vmax
        if not horizon > 0:
            raise ValueError(f"the horizon must be positive, got {horizon}")
        kernels.joint_box(self._limits, q, horizon, self._v, self._bounds)
        return self._bounds[0], self._bounds[1]


class CollisionLimit:
    """Γ(q) + dΓ/dq q̇ H ≥ ε_Γ for every collision pair closer than the activation distance;
    the farther pairs' rows would be open, so they are left out."""

    def __init__(self, pattern: np.ndarray, activation: float = 0.05):
        self.pattern = pattern.astype(bool)
        self.activation = activation
        self._upper = np.full(self.pattern.shape[0], np.inf)

    def rows(self, d: Distances, horizon: float, margin: float, activation: float | None = None) -> Rows:
        activation = self.activation if activation is None else activation
        if d.values.shape != (self.pattern.shape[0],):
            raise ValueError(f"distances of shape {d.values.shape}, the QP was set up for {self.pattern.shape[0]} pairs")
        if activation == d.within:  # the pairs the distances were read within are these rows
            active, A = d.near, d.rows
        elif activation < d.within:
            active = (d.values < activation).nonzero()[0]
            A = d.rows[np.searchsorted(d.near, active)]
        else:  # the pairs between the two have no rows (and, bounded, no exact values)
            raise ValueError(f"rows within {activation} m asked of distances read within {d.within} m")
        if not active.size:
            return Rows(A, active, self._upper[:0], self._upper[:0])
        lower = (margin - d.values[active]) / horizon
        return Rows(A, active, lower, self._upper[: active.size])
