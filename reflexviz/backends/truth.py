"""What the simulator knows and the controller never sees: each fingertip's true contact with
the object, beside the sensed one (c_i, n_i and φ_i of eq. 10 as the physics has them).

Read from MuJoCo's contacts between a tip's geom and the object's geoms only (the table is
not the object, though the emulated sensor feels it too). The true contact is the point on
the object's surface, force-weighted over several contacts; the true normal is the tip
sphere's outward normal through that point, the convention of the sensed n_i (pointing into
the object).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from reflexviz.grasp import ANTIPODAL


@dataclass(frozen=True)
class ContactTruth:
    """One instant's true contacts; NaN rows where a tip does not touch the object."""

    contacts: np.ndarray  # (m, 3) world, on the object's surface
    normals: np.ndarray  # (m, 3) unit, the tip's outward normal there
    angles: np.ndarray  # φ_i (m,), NaN unless every tip touches the object
    forces: np.ndarray  # (m,) normal force between tip and object (N)

    @property
    def touching(self) -> np.ndarray:
        return np.isfinite(self.contacts).all(axis=1)

    @property
    def mean_angle(self) -> float:
        """½(φ₁+φ₂) (the mean φ_i), NaN unless every tip touches."""
        return float(np.mean(self.angles))

    @staticmethod
    def none(m: int) -> "ContactTruth":
        nan = np.full((m, 3), np.nan)
        return ContactTruth(nan, nan.copy(), np.full(m, np.nan), np.zeros(m))


def contact_truth(m: mujoco.MjModel, d: mujoco.MjData, tip_geoms: list[int], tip_centres: np.ndarray,
                  is_object: np.ndarray) -> ContactTruth:
    """Each tip's true contact with the object's geoms (``is_object``: (ngeom,) bool).

    MuJoCo puts a contact at the midpoint between the two surfaces, its frame normal pointing
    from geom1 to geom2 and ``dist`` < 0 in penetration, so the object's own surface point is
    pos ± dist/2 · normal (+ when the object is geom2)."""
    k_tips = len(tip_geoms)
    contacts, forces = np.full((k_tips, 3), np.nan), np.zeros(k_tips)
    row = {g: i for i, g in enumerate(tip_geoms)}
    weighted = np.zeros((k_tips, 3))
    wrench = np.zeros(6)
    c = d.contact
    for k in range(d.ncon):  # a handful of contacts: a Python loop beats numpy's overhead
        g1, g2 = int(c.geom1[k]), int(c.geom2[k])
        if g1 in row and is_object[g2]:
            i, side = row[g1], 0.5
        elif g2 in row and is_object[g1]:
            i, side = row[g2], -0.5
        else:
            continue
        mujoco.mj_contactForce(m, d, k, wrench)
        fn = abs(wrench[0])
        forces[i] += fn
        weighted[i] += fn * (c.pos[k] + side * c.dist[k] * c.frame[k, :3])
    touching = forces > 0
    contacts[touching] = weighted[touching] / forces[touching, None]
    offset = contacts - tip_centres
    norm = np.linalg.norm(offset, axis=1, keepdims=True)
    normals = np.where(norm > 1e-12, offset / np.where(norm > 1e-12, norm, 1.0), np.nan)
    angles = ANTIPODAL.angles(contacts, normals) if touching.all() else np.full(k_tips, np.nan)
    return ContactTruth(contacts, normals, angles, forces)
