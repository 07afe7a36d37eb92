"""What the simulator knows and the controller never sees: each fingertip's true contact with
the object, beside the sensed one (c_i, n_i and φ_i of eq. 10 as the physics has them).

Read from MuJoCo's contacts between a tip's geom and the object's geoms only (the table is
not the object, though the emulated sensor feels it too). The true contact is the point on
the object's surface, force-weighted over several contacts; the true normal is the tip
sphere's outward normal through that point, the convention of the sensed n_i (pointing into
the object).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from reflexviz.grasp.stability import COINCIDENT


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
                  is_object: np.ndarray, opposition: np.ndarray | None = None) -> ContactTruth:
    """Each tip's true contact with the object's geoms (``is_object``: (ngeom,) bool), and the
    true φ_i with the robot's ``opposition`` of its fingers (:func:`stability_angles`).

    MuJoCo puts a contact at the midpoint between the two surfaces, its frame normal pointing
    from geom1 to geom2 and ``dist`` < 0 in penetration, so the object's own surface point is
    pos ± dist/2 · normal (+ when the object is geom2)."""
    nan = [math.nan] * 3
    sums = [[0.0, 0.0, 0.0, 0.0] for _ in tip_geoms]  # Σ f·p (x, y, z) and Σ f per tip
    row = {g: i for i, g in enumerate(tip_geoms)}
    wrench = np.zeros(6)
    c = d.contact
    # Plain floats throughout: every field access on the contacts builds an array, and a grasp has
    # a handful of contacts, fewer than numpy's overhead is worth.
    first, second, pos, frame, dist = c.geom1.tolist(), c.geom2.tolist(), None, None, None
    for k in range(d.ncon):
        g1, g2 = first[k], second[k]
        if g1 in row and is_object[g2]:
            i, side = row[g1], 0.5
        elif g2 in row and is_object[g1]:
            i, side = row[g2], -0.5
        else:
            continue
        if pos is None:
            pos, frame, dist = c.pos.tolist(), c.frame.tolist(), c.dist.tolist()
        mujoco.mj_contactForce(m, d, k, wrench)
        fn, s = abs(float(wrench[0])), side * dist[k]
        acc = sums[i]
        for j in range(3):
            acc[j] += fn * (pos[k][j] + s * frame[k][j])
        acc[3] += fn
    contacts, normals = [], []
    for (x, y, z, f), centre in zip(sums, tip_centres.tolist()):
        if f > 0:
            p = [x / f, y / f, z / f]
            o = [p[0] - centre[0], p[1] - centre[1], p[2] - centre[2]]
            r = math.sqrt(o[0] * o[0] + o[1] * o[1] + o[2] * o[2])
            contacts.append(p)
            normals.append([o[0] / r, o[1] / r, o[2] / r])
        else:
            contacts.append(nan)
            normals.append(nan)
    forces = [acc[3] for acc in sums]
    angles = stability_angles(contacts, normals, opposition) if min(forces) > 0 else [math.nan] * len(sums)
    return ContactTruth(np.array(contacts), np.array(normals), np.array(angles), np.array(forces))


def stability_angles(c: list[list[float]], n: list[list[float]], opposition: np.ndarray | None = None) -> list[float]:
    """φ_i of eq. 10 as :class:`reflexviz.grasp.AntipodalStability` defines them — the angle between
    n_i and d_i, π/2 where the contacts coincide — on plain floats (a tenth of the numpy form's
    cost on two points; a test holds them equal). For the robot's ``opposition`` W of more than
    two fingers, against n̄_i, the unit mean of the normals of i's side (W[i, k] < 0), with
    d_i = Σ_k W[i, k] c_k; else against n_i with the direction to the centroid of the others (for
    two fingers the same, c_other − c_i)."""
    m = len(c)
    total = [sum(p[j] for p in c) for j in range(3)]
    W = opposition.tolist() if opposition is not None and m > 2 else None
    out = []
    for i, (p, (a, b, e)) in enumerate(zip(c, n)):
        if W is None:
            x, y, z = ((total[j] - p[j]) / (m - 1) - p[j] for j in range(3))
        else:
            x, y, z = (sum(W[i][k] * c[k][j] for k in range(m)) for j in range(3))
            side = [k for k in range(m) if W[i][k] < 0]
            if len(side) > 1:
                mean = [sum(n[k][j] for k in side) for j in range(3)]
                norm = max(math.sqrt(sum(v * v for v in mean)), 1e-300)
                a, b, e = (v / norm for v in mean)
        cross = math.sqrt((b * z - e * y) ** 2 + (e * x - a * z) ** 2 + (a * y - b * x) ** 2)
        coincident = math.sqrt(x * x + y * y + z * z) <= COINCIDENT
        out.append(math.pi / 2 if coincident else math.atan2(cross, a * x + b * y + e * z))
    return out
