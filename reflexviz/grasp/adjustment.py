"""Grasp-adjustment velocity fields: PGD (eq. 4), CFGD (eq. 11) and the normal bias (eq. 14).

Every field lies in the contact tangent planes: ẋ_i · n_i = 0. The gradients have
norm 1/‖c_j − c_i‖, so V_a has units of m²/(s·rad): at a grasp width w the
tangential speed is at most V_a / w.
"""

from __future__ import annotations

import functools

import numpy as np

from reflexviz.grasp._checks import contacts_and_normals, finite_scalar
from reflexviz.grasp.geometry import tangent_projection
from reflexviz.grasp.stability import ANTIPODAL, StabilityFunction, cross_finger_mask


def pgd_velocities(c: object, n: object, speed: float, function: StabilityFunction = ANTIPODAL) -> np.ndarray:
    """Projected gradient descent, eq. 4: ẋ_i = −V_a (I − n_i n_iᵀ) ∇_{c_i} f."""
    c_, n_ = contacts_and_normals(c, n)
    return pgd_field(function.angle_gradients(c_, n_), n_, finite_scalar("speed", speed))


def pgd_field(gradients: np.ndarray, n: np.ndarray, speed: float) -> np.ndarray:
    """eq. 4 from the gradients G[..., j, i] = ∇_{c_i} φ_j at hand, ∇_{c_i} f = Σ_j G[j, i]
    (unchecked: unit normals and a finite speed)."""
    return -speed * tangent_projection(gradients.sum(axis=-3), n)


def cfgd_velocities(c: object, n: object, speed: float, function: StabilityFunction = ANTIPODAL) -> np.ndarray:
    """Cross-finger gradient descent, eq. 11: each finger descends the *other* finger's angle,

        ẋ₁ = −V_a (I − n₁n₁ᵀ) ∇_{c₁} φ₂(c₁, c₂, n₂),
        ẋ₂ = −V_a (I − n₂n₂ᵀ) ∇_{c₂} φ₁(c₁, c₂, n₁).

    The printed eq. 11 writes φ₂(c₁, c₂, n₁) and φ₁(c₁, c₂, n₂); but φ_j is a function
    of n_j (eq. 10), and taken literally the printed form is gradient *ascent* of
    each finger's own angle (∠(n₁, c₁ − c₂) = π − φ₁). ``reflexviz table1`` runs
    both: this reading reproduces Table I (CFGD ≈ 100 %), the literal one does not
    (see ``reflexviz.studies.table1.cfgd_literal_velocities``). For m > 2 fingers
    finger i descends the angles of the fingers on the other side of the hand when ``function``
    has finger groups (:class:`~reflexviz.grasp.AntipodalStability`), of every other finger
    otherwise: Σ_j M[j, i] ∇_{c_i} φ_j with :func:`~reflexviz.grasp.stability.cross_finger_mask`.
    """
    c_, n_ = contacts_and_normals(c, n)
    mask = cross_finger_mask(getattr(function, "groups", None), c_.shape[-2])
    return cfgd_field(function.angle_gradients(c_, n_), n_, finite_scalar("speed", speed), mask)


def cfgd_field(gradients: np.ndarray, n: np.ndarray, speed: float, mask: np.ndarray | None = None) -> np.ndarray:
    """eq. 11 from the gradients G[..., j, i] = ∇_{c_i} φ_j at hand: finger i descends
    Σ_j M[j, i] G[j, i], M = ``mask`` (default: every j ≠ i; unchecked: unit normals and a finite speed)."""
    others = (gradients * _mask(gradients.shape[-2], mask)).sum(axis=-3)
    return -speed * tangent_projection(others, n)


def _mask(m: int, mask: np.ndarray | None) -> np.ndarray:
    """(m, m, 1) selecting G[j, i] for finger i's sum."""
    return _others(m) if mask is None else np.asarray(mask, dtype=float)[..., None]


@functools.cache
def _others(m: int) -> np.ndarray:
    """(m, m, 1): 1 where j ≠ i, selecting G[j, i] for finger i's sum over the other fingers."""
    mask = cross_finger_mask(None, m)[..., None]
    mask.flags.writeable = False
    return mask


def with_normal_bias(v: object, n: object, normal_speed: object) -> np.ndarray:
    """Sticky-skin correction of Sec. IV-D, eq. 14: ẋ_i ↦ ẋ_i − V_n n_i.

    n_i is the fingertip's outward normal (toward the object), so V_n > 0 eases each
    tip back off the object, relieving the friction that tangential sliding drags
    along; V_n < 0 presses in. ``normal_speed``: one V_n, or one per finger
    (:func:`force_regulated_normal_speeds`).
    """
    n_ = np.asarray(n, dtype=float)
    v_ = np.asarray(v, dtype=float)
    if v_.shape != n_.shape:
        raise ValueError(f"velocities {v_.shape} and normals {n_.shape} must have the same shape")
    vn = np.asarray(normal_speed, dtype=float)
    if vn.ndim == 0:
        return v_ - finite_scalar("normal_speed", vn) * n_
    if vn.shape != n_.shape[:-1] or not np.all(np.isfinite(vn)):
        raise ValueError(f"normal_speed must be finite, one per finger {n_.shape[:-1]}, got {vn!r}")
    return v_ - vn[..., None] * n_


def force_regulated_normal_speeds(force: object, normal_speed: float, gain: float, reference: float) -> np.ndarray:
    """Each finger's V_n of eq. 14 while adjusting: V_n + k (F_i − F_a)⁺, F_i its sensed normal
    force, F_a ``reference``, k ``gain`` (m/(s·N); 0: eq. 14's V_n alone). Below F_a it is
    eq. 14's V_n; above, the tip eases off the faster the harder it presses.

    Why: the adjustment's tangential motion on a curved object needs the fingers to open as
    the tip slides (on an ellipsoid touched above its equator, down and out). A finger servo
    builds its torque only as its target runs ahead, the arm at once; so the arm carried the
    tips down while they stuck, pressing into the bulge, and the squeeze rose from 1 to 8.5 N
    in 0.7 s until the object squirted out (README, "Grasp adjustment on small ellipsoids").
    Bounded so, the squeeze stays near F_a, where the tips slide. Only above F_a: pressing in
    below it too (a regulator both ways) moved the tips along normals as noisy as the contacts,
    and at 2.5 mm of noise a box lifted at 11.6° true. A sensed force that is not finite counts
    as none."""
    f = np.nan_to_num(np.asarray(force, dtype=float), nan=0.0, posinf=0.0, neginf=0.0)
    return finite_scalar("normal_speed", normal_speed) + finite_scalar("gain", gain) * np.maximum(
        f - finite_scalar("reference", reference), 0.0)
