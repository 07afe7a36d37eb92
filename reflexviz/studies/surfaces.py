"""Closed surfaces with closest-point projection, batched over trials (for Table I).

Each surface holds per-trial parameters (leading axis T) and projects query points
of shape (T, k, 3) onto itself, returning the points and the outward unit normals.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_TINY = 1e-12


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), _TINY)


@dataclass(frozen=True)
class Superquadric:
    """|x/a₁|^{2/ε₂} + |y/a₂|^{2/ε₂})^{ε₂/ε₁} + |z/a₃|^{2/ε₁} = 1; ε₁ = ε₂ = 1 is an ellipsoid.

    ``axes`` (T, 3), ``e1`` and ``e2`` (T,). Being star-shaped and homogeneous, the
    surface point on the ray through q is q·F(q)^{−ε₁/2} (the radial retraction).
    """

    axes: np.ndarray
    e1: np.ndarray
    e2: np.ndarray

    def _terms(self, p: np.ndarray) -> tuple[np.ndarray, ...]:
        s = np.maximum(np.abs(p) / self.axes[:, None, :], _TINY)
        e1, e2 = self.e1[:, None], self.e2[:, None]
        xy = s[..., 0] ** (2 / e2) + s[..., 1] ** (2 / e2)
        return s, e1, e2, xy

    def implicit(self, p: np.ndarray) -> np.ndarray:
        s, e1, e2, xy = self._terms(p)
        return xy ** (e2 / e1) + s[..., 2] ** (2 / e1)

    def outward_normals(self, p: np.ndarray) -> np.ndarray:
        """Unit ∇F, written to stay finite on the coordinate planes."""
        s, e1, e2, xy = self._terms(p)
        sign = np.where(p >= 0, 1.0, -1.0)
        a = self.axes[:, None, :]
        common = xy ** (e2 / e1 - 1)
        gx = common * s[..., 0] ** (2 / e2 - 1) / a[..., 0]
        gy = common * s[..., 1] ** (2 / e2 - 1) / a[..., 1]
        gz = s[..., 2] ** (2 / e1 - 1) / a[..., 2]
        return _unit(sign * np.stack([gx, gy, gz], axis=-1))

    def retract(self, q: np.ndarray) -> np.ndarray:
        q = np.where(np.linalg.norm(q, axis=-1, keepdims=True) > _TINY, q, np.array([0.0, 0.0, 1.0]))
        return q * self.implicit(q)[..., None] ** (-self.e1[:, None, None] / 2)

    def project(self, q: np.ndarray, tolerance: float = 1e-12, max_iterations: int = 50) -> tuple[np.ndarray, np.ndarray]:
        """Closest surface point to q near the surface: tangent steps plus radial retraction,
        iterated to the foot point where q − p is normal to the surface."""
        p = self.retract(q)
        for _ in range(max_iterations):
            n = self.outward_normals(p)
            r = q - p
            p_next = self.retract(p + r - np.sum(r * n, axis=-1, keepdims=True) * n)
            change = np.max(np.abs(p_next - p))
            p = p_next
            if change < tolerance:
                break
        return p, self.outward_normals(p)

    def random_points(self, rng: np.random.Generator, k: int) -> np.ndarray:
        u = _unit(rng.normal(size=(self.axes.shape[0], k, 3)))
        return self.retract(u)

    def scale(self) -> np.ndarray:
        return np.mean(self.axes, axis=-1)

    def subset(self, index: np.ndarray) -> "Superquadric":
        return Superquadric(self.axes[index], self.e1[index], self.e2[index])


@dataclass(frozen=True)
class Torus:
    """A torus about z with centre-circle radius ``major`` and tube radius ``minor`` (T,)."""

    major: np.ndarray
    minor: np.ndarray

    def project(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Exact closest point: nearest point k on the centre circle, then out to the tube."""
        radial = q * np.array([1.0, 1.0, 0.0])
        rho = np.linalg.norm(radial, axis=-1, keepdims=True)
        radial = np.where(rho > _TINY, radial / np.maximum(rho, _TINY), np.array([1.0, 0.0, 0.0]))
        k = self.major[:, None, None] * radial
        off = q - k
        dist = np.linalg.norm(off, axis=-1, keepdims=True)
        n = np.where(dist > _TINY, off / np.maximum(dist, _TINY), radial)
        return k + self.minor[:, None, None] * n, n

    def random_points(self, rng: np.random.Generator, k: int) -> np.ndarray:
        t = self.major.shape[0]
        u, v = rng.uniform(0, 2 * np.pi, size=(2, t, k))
        ring = self.major[:, None] + self.minor[:, None] * np.cos(v)
        return np.stack([ring * np.cos(u), ring * np.sin(u), self.minor[:, None] * np.sin(v)], axis=-1)

    def scale(self) -> np.ndarray:
        return self.major + self.minor

    def subset(self, index: np.ndarray) -> "Torus":
        return Torus(self.major[index], self.minor[index])


Surface = Superquadric | Torus

AXIS_RANGE = (0.5, 1.5)
EXPONENT_RANGE = (0.3, 1.5)
MAJOR_RANGE = (0.6, 1.2)
MINOR_FRACTION_RANGE = (0.2, 0.7)


def random_surfaces(kind: str, rng: np.random.Generator, trials: int) -> Surface:
    """Random shapes with the parameter ranges of the module constants."""
    if kind == "ellipsoid":
        ones = np.ones(trials)
        return Superquadric(rng.uniform(*AXIS_RANGE, size=(trials, 3)), ones, ones)
    if kind == "superquadric":
        return Superquadric(
            rng.uniform(*AXIS_RANGE, size=(trials, 3)),
            rng.uniform(*EXPONENT_RANGE, size=trials),
            rng.uniform(*EXPONENT_RANGE, size=trials),
        )
    if kind == "torus":
        major = rng.uniform(*MAJOR_RANGE, size=trials)
        return Torus(major, major * rng.uniform(*MINOR_FRACTION_RANGE, size=trials))
    raise ValueError(f"unknown shape {kind!r}; expected ellipsoid, superquadric or torus")
