"""Gripper-closing velocity fields (eq. 2 and eq. 3)."""

from __future__ import annotations

import numpy as np

from reflexviz.grasp._checks import as_points, finite_scalar


def closing_velocities(x: object, speed: float, retained_normals: object | None = None) -> np.ndarray:
    """Desired fingertip linear velocities in gripper-closing mode.

    Before a finger has touched anything it moves toward the fingertip centroid,
    eq. 2: ẋ_i = V_c (x_c − x_i)/‖x_c − x_i‖. Once it has had contact, it moves
    along its last contact normal, eq. 3: ẋ_i = V_c n_i. ``retained_normals`` has
    one row per fingertip, NaN rows for fingers that have not touched yet.
    """
    x_ = as_points("fingertip positions x", x)
    vc = finite_scalar("speed", speed)
    to_centre = np.mean(x_, axis=-2, keepdims=True) - x_
    dist = np.linalg.norm(to_centre, axis=-1, keepdims=True)
    v = np.where(dist > 1e-12, vc * to_centre / np.maximum(dist, 1e-12), 0.0)
    if retained_normals is None:
        return v
    nr = np.asarray(retained_normals, dtype=float)
    if nr.shape != x_.shape:
        raise ValueError(f"retained_normals must have shape {x_.shape}, got {nr.shape}")
    known = np.all(np.isfinite(nr), axis=-1, keepdims=True)
    return np.where(known, vc * np.where(known, nr, 0.0), v)
