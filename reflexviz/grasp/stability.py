"""Grasp stability functions f(c₁…c_m, n₁…n_m) (eq. 1) and their per-finger terms.

A stability function is a sum of per-finger angles φ_j; the velocity fields need
those angles and the gradients ∇_{c_i} φ_j, so that is the interface.
"""

from __future__ import annotations

import functools
from typing import Protocol

import numpy as np

from reflexviz.grasp._checks import contacts_and_normals
from reflexviz.grasp.geometry import angle, cross

COINCIDENT = 1e-9
"""Contacts closer than this (m) give no direction: each angle is then π/2."""


class StabilityFunction(Protocol):
    """f = Σ_j φ_j(c, n); lower is more stable, 0 is ideal.

    Its methods take arrays already validated by the public functions below.
    """

    def angles(self, c: np.ndarray, n: np.ndarray) -> np.ndarray:
        """φ_j for each finger j: shape (..., m)."""
        ...

    def angle_gradients(self, c: np.ndarray, n: np.ndarray) -> np.ndarray:
        """G[..., j, i, :] = ∇_{c_i} φ_j with the normals held fixed: shape (..., m, m, 3)."""
        ...

    def angles_and_gradients(self, c: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Both of the above from one evaluation of the contact geometry."""
        ...


@functools.cache
def _chain(m: int) -> np.ndarray:
    """W[j, i] = ∂d_j/∂c_i / I: −1 on the diagonal, 1/(m−1) elsewhere (read-only, one per m)."""
    w = np.full((m, m), 1.0 / (m - 1))
    np.fill_diagonal(w, -1.0)
    w.flags.writeable = False
    return w


def _others_direction(c: np.ndarray) -> np.ndarray:
    """d_j = (mean of the other contacts) − c_j = Σ_i W[j, i] c_i; for two fingers d₁ = c₂ − c₁, d₂ = c₁ − c₂."""
    return _chain(c.shape[-2]) @ c


class AntipodalStability:
    """The antipodal stability function of eq. 10: f = φ₁ + φ₂ with
    φ₁ = ∠(n₁, c₂ − c₁) and φ₂ = ∠(n₂, c₁ − c₂).

    The normals n_i are the fingertips' outward surface normals at the contacts,
    so at an antipodal grasp each points along the chord toward the other contact
    and f = 0. For m > 2 fingers φ_j is the angle between n_j and the direction to
    the centroid of the other contacts, which is eq. 10 exactly when m = 2.
    Coincident contacts have no direction and count as φ = π/2 each (unstable).
    """

    def angles(self, c: np.ndarray, n: np.ndarray) -> np.ndarray:
        d = _others_direction(c)
        phi = angle(n, d)
        apart = np.vecdot(d, d) > COINCIDENT**2
        return phi if apart.all() else np.where(apart, phi, np.pi / 2)

    def angle_gradients(self, c: np.ndarray, n: np.ndarray) -> np.ndarray:
        return self.angles_and_gradients(c, n)[1]

    def angles_and_gradients(self, c: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """φ_j = ∠(n_j, d_j) = atan2(‖x_j‖, n_j·d_j) with x_j = n_j × d_j, and

            ∂φ_j/∂d_j = −(I − d̂_j d̂_jᵀ) n_j / (‖d_j‖ ‖(I − d̂_j d̂_jᵀ) n_j‖) = (x_j × d_j) / (‖d_j‖² ‖x_j‖)

        (for unit n_j, d × (n × d) = ‖d‖² (I − d̂d̂ᵀ) n and ‖(I − d̂d̂ᵀ) n‖ = ‖x‖/‖d‖): both cross
        products stay accurate as φ → 0, where n − (n·d̂)d̂ would cancel. Where it is undefined
        (n ∥ d, a cone-shaped minimum or maximum, or coincident contacts) the gradient is zero."""
        m = c.shape[-2]
        d = _others_direction(c)
        x = cross(n, d)
        xx, dd = np.vecdot(x, x), np.vecdot(d, d)
        s = np.sqrt(xx)
        phi = np.arctan2(s, np.vecdot(n, d))
        g = cross(x, d)
        defined = (xx > 1e-18 * dd) & (dd > COINCIDENT**2)  # sin φ > 1e-9, contacts apart
        if defined.all():
            g /= (dd * s)[..., None]
        else:
            np.divide(g, (dd * s)[..., None], out=g, where=defined[..., None])
            g[~defined] = 0.0
            phi = np.where(dd > COINCIDENT**2, phi, np.pi / 2)
        # d_j = (Σ_{k≠j} c_k)/(m−1) − c_j, so ∂d_j/∂c_i = −I if i = j else I/(m−1).
        return phi, _chain(m)[..., :, :, None] * g[..., :, None, :]


ANTIPODAL = AntipodalStability()


def stability_angles(c: object, n: object, function: StabilityFunction = ANTIPODAL) -> np.ndarray:
    """φ_j for each fingertip (eq. 10 for two fingers); c and n of shape (..., m, 3)."""
    return function.angles(*contacts_and_normals(c, n))


def stability_value(c: object, n: object, function: StabilityFunction = ANTIPODAL) -> np.ndarray:
    """f = Σ_j φ_j (eq. 1, eq. 10)."""
    return np.sum(stability_angles(c, n, function), axis=-1)


def stability_gradients(c: object, n: object, function: StabilityFunction = ANTIPODAL) -> np.ndarray:
    """∇_{c_i} φ_j as G[..., j, i, :] (normals held fixed)."""
    return function.angle_gradients(*contacts_and_normals(c, n))
