"""Constraint families of the joint-space QP (eq. 12), each returning its own rows
lower ≤ A q̇ ≤ upper with a sparsity pattern fixed at construction."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reflexviz.robot.collision import Distances


@dataclass(frozen=True)
class Rows:
    A: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    constant: bool = False
    """A is the same (unmodified) array every time: the QP copies it once."""


class VelocityLimit:
    """q̇_min ≤ q̇ ≤ q̇_max."""

    def __init__(self, vmax: np.ndarray):
        self.vmax = np.asarray(vmax, dtype=float)
        self.pattern = np.eye(self.vmax.size, dtype=bool)
        self._A = np.eye(self.vmax.size)

    def rows(self, scale: float) -> Rows:
        v = scale * self.vmax
        return Rows(self._A, -v, v, constant=True)


class PositionLimit:
    """q_min ≤ q + q̇ H ≤ q_max, its bounds clipped into the velocity box so that a
    configuration already past a limit asks for the fastest allowed return, never an
    infeasible problem. Unlimited joints (±inf) get ±inf rows."""

    def __init__(self, q_min: np.ndarray, q_max: np.ndarray, vmax: np.ndarray):
        self.q_min, self.q_max, self.vmax = q_min, q_max, np.asarray(vmax, dtype=float)
        self.pattern = np.eye(q_min.size, dtype=bool)
        self._A = np.eye(q_min.size)

    def rows(self, q: np.ndarray, horizon: float, scale: float) -> Rows:
        v = scale * self.vmax
        # np.minimum/np.maximum rather than np.clip: the same here, several times cheaper.
        lo = np.minimum((self.q_min - q) / horizon, v)
        hi = np.maximum((self.q_max - q) / horizon, -v)
        return Rows(self._A, lo, hi, constant=True)


class CollisionLimit:
    """Γ(q) + dΓ/dq q̇ H ≥ ε_Γ for every collision pair closer than ``activation``;
    farther pairs keep their rows with an open bound (fixed sparsity)."""

    def __init__(self, pattern: np.ndarray, activation: float = 0.05):
        self.pattern = pattern.astype(bool)
        self.activation = activation
        self._upper = np.full(self.pattern.shape[0], np.inf)

    def rows(self, d: Distances, horizon: float, margin: float, activation: float | None = None) -> Rows:
        near = d.values < (self.activation if activation is None else activation)
        lower = np.where(near, (margin - d.values) / horizon, -np.inf)
        return Rows(np.where(near[:, None], d.jacobian, 0.0), lower, self._upper[: d.values.size])
