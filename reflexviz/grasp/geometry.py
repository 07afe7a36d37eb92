"""Angles between vectors and their gradients, robust at the ends of arccos.

Written for batches and for one sample alike (the controller's per-tick forms are compiled, in
reflexviz.control.kernels): on the (m, 3) arrays of one tactile sample each numpy call costs
about a microsecond whatever it computes, so these functions make few calls (``np.vecdot`` for
dot products, a matmul and a matvec for a cross product).
"""

from __future__ import annotations

import numpy as np

_LEVI_CIVITA = np.zeros((3, 3, 3))
_LEVI_CIVITA[0, 1, 2] = _LEVI_CIVITA[1, 2, 0] = _LEVI_CIVITA[2, 0, 1] = 1.0
_LEVI_CIVITA[0, 2, 1] = _LEVI_CIVITA[2, 1, 0] = _LEVI_CIVITA[1, 0, 2] = -1.0
_SKEW = np.ascontiguousarray(_LEVI_CIVITA.transpose(1, 0, 2).reshape(3, 9))
"""[a]ₓ = a @ this (3, 9) matrix, flattened: ([a]ₓ)_ik = Σ_j ε_ijk a_j."""


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b = [a]ₓ b over the last axis: one matmul builds [a]ₓ (its entries are ±a_j or 0, so
    each (a × b)_i is a_j b_k − a_k b_j, to np.cross's rounding), one matvec applies it; np.cross
    costs several times more on the small arrays used here."""
    return np.matvec((a @ _SKEW).reshape(a.shape[:-1] + (3, 3)), b)


def norm(v: np.ndarray) -> np.ndarray:
    """‖v‖ over the last axis."""
    return np.sqrt(np.vecdot(v, v))


def angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """∠(a, b) = arccos(aᵀb / ‖a‖‖b‖) over the last axis, computed as atan2(‖a×b‖, aᵀb).

    The atan2 form is exact near 0 and π where arccos loses precision and its
    derivative blows up. A zero vector gives 0 (callers treat that case).
    """
    return np.arctan2(norm(cross(a, b)), np.vecdot(a, b))


def tangent_projection(v: np.ndarray, n: np.ndarray) -> np.ndarray:
    """(I − n nᵀ) v for unit normals ``n`` over the last axis."""
    return v - np.vecdot(v, n)[..., None] * n
