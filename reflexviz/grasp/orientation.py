"""Keeping the contact inside the fingertip's valid sensing area (eq. 5).

θ_i = ∠(x_{i,r} − x_i, c_i − x_i), where x_i is the fingertip centre and
x_{i,r} − x_i = R_i a_i for the reference direction a_i fixed in the tip frame.
"""

from __future__ import annotations

import numpy as np

from reflexviz.grasp._checks import as_points, finite_scalar
from reflexviz.grasp.geometry import angle, cross


def _rotations(R: object, m: int) -> np.ndarray:
    R_ = np.asarray(R, dtype=float)
    if R_.shape[-3:] != (m, 3, 3):
        raise ValueError(f"fingertip rotations R must have shape (..., {m}, 3, 3), got {R_.shape}")
    if not np.isfinite(R_).all():
        raise ValueError("fingertip rotations R contain NaN or infinite values")
    return R_


def _reference_world(x: object, R: object, c: object, ref_dir: object) -> tuple[np.ndarray, np.ndarray]:
    x_ = as_points("fingertip positions x", x)
    c_ = as_points("contacts c", c, x_.shape[-2])
    R_ = _rotations(R, x_.shape[-2])
    a = np.broadcast_to(np.asarray(ref_dir, dtype=float), x_.shape)
    if not (np.linalg.norm(a, axis=-1) > 1e-12).all():
        raise ValueError("reference direction must be non-zero")
    a_world = (R_ @ a[..., None])[..., 0]
    return a_world / np.linalg.norm(a_world, axis=-1, keepdims=True), c_ - x_


def sensing_angles(x: object, R: object, c: object, ref_dir: object) -> np.ndarray:
    """θ_i between the reference direction R_i a_i and the contact direction c_i − x_i."""
    a, b = _reference_world(x, R, c, ref_dir)
    return angle(a, b)


def sensing_angle_gradients(x: object, R: object, c: object, ref_dir: object) -> np.ndarray:
    """∇_ω θ_i: the derivative of θ_i under a world-frame rotation R_i ↦ exp([ω]) R_i.

    With â = R_i a_i/‖a_i‖ and b̂ the unit contact direction, ∇_ω θ = −(â × b̂)/sin θ,
    a unit vector. This equals 2 [skew(∂θ/∂R_i R_iᵀ)]_vec, the paper's eq. 5 operator,
    the factor 2 being the Frobenius metric on skew matrices. At θ = π the
    direction is any axis perpendicular to â; a fixed one is chosen.
    """
    return sensing_angles_and_gradients(x, R, c, ref_dir)[1]


def sensing_angles_and_gradients(x: object, R: object, c: object, ref_dir: object) -> tuple[np.ndarray, np.ndarray]:
    """θ_i and ∇_ω θ_i together, from one evaluation of the contact geometry."""
    return angles_and_gradients_from_directions(*_reference_world(x, R, c, ref_dir))


def angles_and_gradients_from_directions(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """θ_i and ∇_ω θ_i from unit reference directions â (m, 3) and contact offsets
    b = c_i − x_i (m, 3), both in one frame (the world, or each tip's own: θ does not change
    under a rotation of both, and the gradient turns with them). Unchecked: for callers whose
    arrays are finite by construction (the controller's own kinematics); others use the functions above."""
    axis = cross(a, b)
    s = np.sqrt(np.vecdot(axis, axis))
    theta = np.arctan2(s, np.vecdot(a, b))
    defined = s > 1e-9 * np.sqrt(np.vecdot(b, b))
    if defined.all():
        return theta, axis / -s[..., None]
    # θ ∈ {0, π}: any axis perpendicular to â; a fixed one is chosen.
    helper = np.where(np.abs(a[..., :1]) < 0.9, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
    perp = cross(a, helper)
    perp /= np.linalg.norm(perp, axis=-1, keepdims=True)
    return theta, -np.where(defined[..., None], axis / np.maximum(s, 1e-300)[..., None], perp)


def orientation_velocities(
    x: object, R: object, c: object, ref_dir: object, speed: float, delta: float
) -> np.ndarray:
    """ω_{i,des} = −W ∇_ω θ_i (eq. 5) where θ_i > δ, else 0; |ω_{i,des}| = W where active."""
    return orientation_field(*sensing_angles_and_gradients(x, R, c, ref_dir), speed, delta)


def orientation_field(theta: np.ndarray, gradients: np.ndarray, speed: float, delta: float) -> np.ndarray:
    """eq. 5 from θ_i and ∇_ω θ_i already at hand: −W ∇_ω θ_i where θ_i > δ, else 0."""
    w = finite_scalar("speed", speed)
    d = finite_scalar("delta", delta)
    return np.where((np.asarray(theta) > d)[..., None], -w * np.asarray(gradients), 0.0)
