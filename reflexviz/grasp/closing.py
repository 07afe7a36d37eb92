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
    if retained_normals is None:
        return closing_field(x_, vc)
    nr = np.asarray(retained_normals, dtype=float)
    if nr.shape != x_.shape:
        raise ValueError(f"retained_normals must have shape {x_.shape}, got {nr.shape}")
    return closing_field(x_, vc, nr)


def closing_field(x: np.ndarray, speed: float, retained_normals: np.ndarray | None = None,
                  centre: np.ndarray | None = None) -> np.ndarray:
    """:func:`closing_velocities` on inputs already checked (finite x, a finite speed, retained
    normals of x's shape): the controller's hot path.

    ``centre``: where the tips close to (default: their centroid x_c, eq. 2). With more than two
    tips each closes at a speed in proportion to its distance from it, the farthest at V_c, so
    that all arrive together: a two-against-one hand closing on the midpoint between its sides'
    centroids (:meth:`reflexviz.robot.model.Kinematics.centre`) brings both sides to an object
    centred there at once, where one speed for all let the pair touch first and push the object.
    Two tips are equally far from their midpoint, and close at V_c each, as eq. 2 writes it."""
    if retained_normals is not None:
        known = np.isfinite(retained_normals).all(axis=-1, keepdims=True)
        if known.all():  # every finger has touched: eq. 3 alone
            return speed * retained_normals
    to_centre = (x.sum(axis=-2, keepdims=True) / x.shape[-2] if centre is None else centre) - x
    # A tip at the centroid has nowhere to go: its to_centre is 0, and so is its velocity.
    distance = np.sqrt(np.vecdot(to_centre, to_centre))
    if x.shape[-2] > 2:
        speed = speed * distance / np.maximum(distance.max(axis=-1, keepdims=True), 1e-12)
    v = to_centre * (speed / np.maximum(distance, 1e-12))[..., None]
    return v if retained_normals is None else np.where(known, speed * retained_normals, v)
