"""Angles between vectors and their gradients, robust at the ends of arccos."""

from __future__ import annotations

import numpy as np

EPS = 1e-12


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b over the last axis; np.cross costs several times more on the small arrays used here."""
    if a.shape != b.shape:
        a, b = np.broadcast_arrays(a, b)
    out = np.empty(a.shape)
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """∠(a, b) = arccos(aᵀb / ‖a‖‖b‖) over the last axis, computed as atan2(‖a×b‖, aᵀb).

    The atan2 form is exact near 0 and π where arccos loses precision and its
    derivative blows up. A zero vector gives 0 (callers treat that case).
    """
    return np.arctan2(np.linalg.norm(cross(a, b), axis=-1), np.sum(a * b, axis=-1))


def angle_gradient_b(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """∂∠(a, b)/∂b for a fixed unit ``a``: −(I − b̂b̂ᵀ)a / (‖b‖ ‖(I − b̂b̂ᵀ)a‖).

    Its norm is 1/‖b‖ wherever it is defined. Where it is not (a ∥ b, where the
    angle has a cone-shaped minimum or maximum, or b = 0) it is zero.
    """
    bn = np.linalg.norm(b, axis=-1, keepdims=True)
    bhat = b / np.maximum(bn, EPS)
    w = a - np.sum(a * bhat, axis=-1, keepdims=True) * bhat
    wn = np.linalg.norm(w, axis=-1, keepdims=True)
    ok = (wn > 1e-9) & (bn > EPS)
    return np.where(ok, -w / np.maximum(wn * bn, EPS), 0.0)


def tangent_projection(v: np.ndarray, n: np.ndarray) -> np.ndarray:
    """(I − n nᵀ) v for unit normals ``n`` over the last axis."""
    return v - np.sum(v * n, axis=-1, keepdims=True) * n
