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


def opposition(groups: tuple[int, ...]) -> np.ndarray:
    """W[j, i] = ∂d_j/∂c_i / I for d_j = c̄_{B(j)} − c̄_{A(j)}, the centroid of the group opposing
    finger j less the centroid of j's own group A(j) (j included): −1/|A(j)| over A(j), 1/|B(j)|
    over B(j). ``groups``: each finger's side, 0 or 1, both present. For two fingers it is
    ``_chain(2)``, [[−1, 1], [1, −1]]: eq. 10's d₁ = c₂ − c₁. Read-only, one per grouping."""
    return _opposition(tuple(int(g) for g in groups))


@functools.cache
def _opposition(groups: tuple[int, ...]) -> np.ndarray:
    g = np.array(groups)
    if g.ndim != 1 or g.size < 2 or not set(groups) == {0, 1}:
        raise ValueError(f"finger groups must be 0 or 1 for each finger, both sides present, got {groups}")
    same = g[:, None] == g[None, :]
    size = np.array([(g == g[j]).sum() for j in range(g.size)], dtype=float)[:, None]
    w = np.where(same, -1.0 / size, 1.0 / (g.size - size))
    w.flags.writeable = False
    return w


def cross_finger_mask(groups: tuple[int, ...] | None, m: int) -> np.ndarray:
    """M[j, i] = 1 where finger i descends φ_j in the cross-finger field (eq. 11): j on the side
    opposing i (for two fingers, the other finger: 1 − I), or, without groups, every j ≠ i."""
    if groups is None:
        mask = 1.0 - np.eye(m)
    else:
        g = np.array(groups)
        mask = (g[:, None] != g[None, :]).astype(float)
    mask.flags.writeable = False
    return mask


class AntipodalStability:
    """The antipodal stability function of eq. 10: f = φ₁ + φ₂ with
    φ₁ = ∠(n₁, c₂ − c₁) and φ₂ = ∠(n₂, c₁ − c₂).

    The normals n_i are the fingertips' outward surface normals at the contacts,
    so at an antipodal grasp each points along the chord toward the other contact
    and f = 0. Coincident contacts have no direction and count as φ = π/2 each (unstable).

    For m > 2 fingers with ``groups`` (each finger's side of the hand, 0 or 1, :func:`opposition`)

        φ_j = ∠(n̄_{A(j)}, d_j),   d_j = c̄_{B(j)} − c̄_{A(j)} = Σ_i W[j, i] c_i,

    n̄_A the unit mean of side A's normals, c̄ a side's centroid: each side's normals against
    the line between the sides' centroids. Two tips against one on a flat face score zero when
    the one faces the pair's midpoint along the face normal, and a pair on a curved face when it
    straddles the line symmetrically (their own normals differ by their spread there, which no
    placement of separate fingertips removes). Without groups d_j runs from c_j to the centroid
    of the other contacts and n̄ is n_j (a pair on one face then scores at least the angle their
    own spread makes). Both are eq. 10 exactly when m = 2, where each side is one finger.
    The gradients hold the normals fixed, as for two fingers.
    """

    def __init__(self, groups: tuple[int, ...] | None = None):
        self.groups = None if groups is None else tuple(int(g) for g in groups)
        if self.groups is not None:
            opposition(self.groups)  # checked now

    def chain(self, m: int) -> np.ndarray:
        """W (m, m): d_j = Σ_i W[j, i] c_i."""
        if self.groups is None:
            return _chain(m)
        if len(self.groups) != m:
            raise ValueError(f"this stability function has {len(self.groups)} finger groups, the contacts are {m}")
        return opposition(self.groups)

    def side_normals(self, n: np.ndarray) -> np.ndarray:
        """n̄_{A(j)} for each finger j: the unit mean of its side's normals (n_j itself on a side of one)."""
        if self.groups is None:
            return n
        same = (self.chain(n.shape[-2]) < 0).astype(float)
        if (same.sum(axis=1) == 1).all():
            return n
        mean = same @ n
        mean = mean / np.maximum(np.linalg.norm(mean, axis=-1, keepdims=True), 1e-300)
        return np.where((same.sum(axis=1) == 1)[:, None], n, mean)

    def angles(self, c: np.ndarray, n: np.ndarray) -> np.ndarray:
        d = self.chain(c.shape[-2]) @ c
        phi = angle(self.side_normals(n), d)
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
        W = self.chain(c.shape[-2])
        d = W @ c
        n = self.side_normals(n)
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
        # d_j = Σ_i W[j, i] c_i, so ∂d_j/∂c_i = W[j, i] I.
        return phi, W[..., :, :, None] * g[..., :, None, :]


ANTIPODAL = AntipodalStability()


def mean_angle_label(m: int) -> str:
    """The mean of the m angles φ_i, as labels, plots and logs name it: ½(φ₁+φ₂) for two fingers."""
    return "½(φ₁+φ₂)" if m == 2 else "mean of φᵢ"


def sum_label(m: int) -> str:
    """f = Σ φ_i (eq. 1) as the f plot names it: φ₁+φ₂ for two fingers."""
    return "φ₁+φ₂" if m == 2 else "Σφᵢ"


def stability_angles(c: object, n: object, function: StabilityFunction = ANTIPODAL) -> np.ndarray:
    """φ_j for each fingertip (eq. 10 for two fingers); c and n of shape (..., m, 3)."""
    return function.angles(*contacts_and_normals(c, n))


def stability_value(c: object, n: object, function: StabilityFunction = ANTIPODAL) -> np.ndarray:
    """f = Σ_j φ_j (eq. 1, eq. 10)."""
    return np.sum(stability_angles(c, n, function), axis=-1)


def stability_gradients(c: object, n: object, function: StabilityFunction = ANTIPODAL) -> np.ndarray:
    """∇_{c_i} φ_j as G[..., j, i, :] (normals held fixed)."""
    return function.angle_gradients(*contacts_and_normals(c, n))
