"""Signed distances Γ(q) and their Jacobians dΓ/dq over the scene's collision pairs (coal).

Robot geoms come from the robot MJCF through Pinocchio; environment obstacles are the
world geoms of the MuJoCo scene. The grasped object is not part of it: the controller
has no object model. As for the robot, the model is shared (:class:`CollisionModel`, one
per scene) and each user evaluates it into its own :class:`CollisionData`.
"""

from __future__ import annotations

import operator
from dataclasses import dataclass

import coal
import mujoco
import numpy as np
import pinocchio as pin
from numba import njit
from numba import types as nt

from reflexviz._compiled import arg, result
from reflexviz.robot.model import Kinematics, RobotModel
from reflexviz.robot.scene import SceneError


@dataclass(slots=True)  # not frozen: a frozen dataclass's __init__ costs 0.5 µs more, every tick
class Distances:
    """Γ (k,) signed distances (negative: penetration) over the k pairs; ``near``: the pairs
    closer than ``within`` (ascending indices), with their rows of dΓ/dq (len(near), n) and their
    witness points (len(near), 2, 3). The other pairs' rows are zero (open in the QP)."""

    values: np.ndarray
    near: np.ndarray
    rows: np.ndarray
    points: np.ndarray
    within: float = np.inf
    exact: bool = True
    """False: the values of the pairs not near are lower bounds (coal was asked only for the others)."""

    @property
    def jacobian(self) -> np.ndarray:
        """dΓ/dq (k, n), zero rows for the pairs not near."""
        jacobian = np.zeros((self.values.size, self.rows.shape[1]))
        jacobian[self.near] = self.rows
        return jacobian

    @property
    def witness(self) -> np.ndarray:
        """(k, 2, 3) witness points, NaN for the pairs not near."""
        w = np.full((self.values.size, 2, 3), np.nan)
        w[self.near] = self.points
        return w


# Compiled at import (cached on disk): 0.8 µs a call where numpy's calls on a few pairs' arrays took 5.
@njit(result(2)(arg(3), arg(2), arg(2), arg(1, nt.intp)), cache=True)
def _pair_rows(witness, J, relative, near):
    """The rows of dΓ/dq of the pairs ``near``, from their witness points p₁, p₂ and coal's normal n̂
    (``witness`` (k', 3, 3)). ḋ = n̂ᵀ(v(p₂) − v(p₁)); a point p on a body moves with
    Σ_j (v_j + ω_j × p) q̇_j over its supporting joints, the columns (v_j, ω_j) of Pinocchio's
    world-frame data.J, and n̂ᵀ(v_j + ω_j × p) = (n̂, p × n̂)ᵀ(v_j, ω_j). Both witness points
    have one moment, p₂ × n̂ = (p₁ + Γ n̂) × n̂ = p₁ × n̂, so each pair has one wrench (n̂, p₁ × n̂):
    its row is that wrench times J over the joints that move one body and not the other."""
    rows = np.empty((near.shape[0], J.shape[1]))
    for r in range(near.shape[0]):
        (p0, p1, p2), (n0, n1, n2) = witness[r, 0], witness[r, 2]
        wrench = (n0, n1, n2, p1 * n2 - p2 * n1, p2 * n0 - p0 * n2, p0 * n1 - p1 * n0)
        for c in range(J.shape[1]):
            dot = 0.0
            for a in range(6):
                dot += wrench[a] * J[a, c]
            rows[r, c] = dot * relative[near[r], c]
    return rows


_MIN_DISTANCE = operator.attrgetter("min_distance")
_NONE, _NO_POINTS = np.zeros(0, dtype=int), np.zeros((0, 2, 3))
_NONE.flags.writeable = _NO_POINTS.flags.writeable = False


def _coal_shape(geom_type: int, size: np.ndarray) -> coal.ShapeBase:
    t = mujoco.mjtGeom
    if geom_type == t.mjGEOM_BOX:
        return coal.Box(*(2 * size))
    if geom_type == t.mjGEOM_SPHERE:
        return coal.Sphere(size[0])
    if geom_type == t.mjGEOM_CAPSULE:
        return coal.Capsule(size[0], 2 * size[1])
    if geom_type == t.mjGEOM_CYLINDER:
        return coal.Cylinder(size[0], 2 * size[1])
    if geom_type == t.mjGEOM_PLANE:
        return coal.Halfspace(np.array([0.0, 0.0, 1.0]), 0.0)
    raise SceneError(f"environment geom type {mujoco.mjtGeom(geom_type).name} is not supported (box, sphere, capsule, cylinder, plane)")


class CollisionData:
    """One user's Pinocchio GeometryData (geom placements, coal's distance results) for a
    :class:`CollisionModel`."""

    __slots__ = ("collision", "pin", "results", "evaluated")

    def __init__(self, collision: CollisionModel):
        self.collision = collision
        self.pin = pin.GeometryData(collision.geom_model)
        for req in self.pin.distanceRequests:
            req.enable_signed_distance = True
            req.gjk_tolerance = 1e-9  # the default 1e-6 leaves distance noise that finite differences see
        # Proxies to the C++ results, which computeDistances overwrites in place.
        self.results = list(self.pin.distanceResults)
        self.evaluated: tuple[np.ndarray, np.ndarray] | None = None  # each pair's q (k, n) and Γ (k,) when last evaluated


class CollisionModel:
    """The collision pairs of a scene (never changed after construction, shared by every user),
    evaluated for the QP's Γ(q) + dΓ/dq q̇ H ≥ ε_Γ rows."""

    def __init__(self, robot: RobotModel):
        spec = robot.spec
        self.robot = robot
        self.geom_model = pin.buildGeomFromMJCF(robot.model, str(spec.robot), pin.COLLISION)
        try:
            scene = mujoco.MjModel.from_xml_path(str(spec.mjcf))
        except ValueError as e:
            raise SceneError(f"{spec.mjcf}: MuJoCo could not read this scene: {e}") from e
        data = mujoco.MjData(scene)
        mujoco.mj_kinematics(scene, data)
        for name in spec.environment:
            gid = mujoco.mj_name2id(scene, mujoco.mjtObj.mjOBJ_GEOM, name)
            if gid < 0 or scene.geom_bodyid[gid] != 0:
                raise SceneError(f"{spec.mjcf}: no world geom named '{name}' (collision.environment of {spec.path})")
            pose = pin.SE3(data.geom_xmat[gid].reshape(3, 3).copy(), data.geom_xpos[gid].copy())
            obj = pin.GeometryObject(name, 0, 0, pose, _coal_shape(scene.geom_type[gid], scene.geom_size[gid]))
            self.geom_model.addGeometryObject(obj)

        def gid(name: str) -> int:
            if not self.geom_model.existGeometryName(name):
                raise SceneError(f"{spec.robot}: no collision geom named '{name}' (named in {spec.path})")
            return self.geom_model.getGeometryId(name)

        pairs: list[tuple[int, int]] = []
        for group in spec.self_pairs:
            pairs += [(gid(a), gid(b)) for a in group.a for b in group.b if a != b]
        pairs += [(gid(link), gid(env)) for env in spec.environment for link in spec.environment_links]
        pairs = list(dict.fromkeys(tuple(sorted(p)) for p in pairs))
        for a, b in pairs:
            self.geom_model.addCollisionPair(pin.CollisionPair(a, b))
        self.pair_names = [(self.geom_model.geometryObjects[a].name, self.geom_model.geometryObjects[b].name) for a, b in pairs]
        # Which velocity columns move each geom: the supporting joints of its parent joint.
        model = robot.model
        support = np.zeros((model.njoints, model.nv))
        for j in range(1, model.njoints):
            for k in model.supports[j][1:]:
                support[j, model.joints[k].idx_v] = 1.0
        parents = np.array([[self.geom_model.geometryObjects[i].parentJoint for i in p] for p in pairs])
        mask = support[parents]  # (k, 2, n)
        self._relative = mask[:, 1] - mask[:, 0]  # +1: moves body 2 only, −1: body 1 only, 0: both or neither
        self._relative.flags.writeable = False
        self._lipschitz = self._distance_rates(pairs)
        self._no_rows = np.zeros((0, model.nv))  # the rows of dΓ/dq when no pair is near (read-only, shared)
        self._no_rows.flags.writeable = False
        self._pattern = mask.max(axis=1) > 0
        self._pattern.flags.writeable = False

    def _distance_rates(self, pairs: list[tuple[int, int]]) -> np.ndarray:
        """L (k, n): |∂Γ_k/∂q_j| ≤ L[k, j] at every configuration. A joint that moves both bodies of a
        pair (or neither) leaves Γ_k as it is; one that moves one body moves each of its points at most
        as fast as the point's distance from the joint's origin, bounded by the lengths of the links
        down to the geom plus the geom's bounding sphere (1 for a prismatic joint)."""
        model, geoms = self.robot.model, self.geom_model.geometryObjects
        reach = np.zeros((len(geoms), model.nv))  # reach[g, j]: a bound on ‖p − o_j‖ for p on geom g
        for g, obj in enumerate(geoms):
            obj.geometry.computeLocalAABB()
            radius = np.linalg.norm(obj.placement.translation) + np.linalg.norm(obj.geometry.aabb_center) + obj.geometry.aabb_radius
            j, length = obj.parentJoint, radius
            while j > 0:  # up the chain: the joints that move geom g, each farther from it by one more link
                joint = model.joints[j]
                reach[g, joint.idx_v] = length if joint.shortname().startswith("JointModelR") else 1.0
                length += np.linalg.norm(model.jointPlacements[j].translation)
                j = model.parents[j]
        rates = np.array([np.where(self._relative[k] > 0, reach[b], reach[a]) * np.abs(self._relative[k])
                          for k, (a, b) in enumerate(pairs)])
        rates.flags.writeable = False
        return rates

    @property
    def pattern(self) -> np.ndarray:
        """(k, n) bool: the joints that can change each pair's distance."""
        return self._pattern

    @property
    def num_pairs(self) -> int:
        return len(self.pair_names)

    def create_data(self) -> CollisionData:
        """A new geometry data for one user of this model."""
        return CollisionData(self)

    def distances(self, kin: Kinematics, data: CollisionData, within: float = np.inf, bound_far: bool = False) -> Distances:
        """Γ and dΓ/dq at the configuration of ``kin`` (its FK and joint Jacobians), computed in ``data``.

        Witness points and Jacobian rows are read only for pairs closer than ``within``
        (the QP's activation distance): reading the C++ results costs more than coal's
        own distance queries. ``bound_far`` (the controller's use): coal is asked only for the
        pairs that the distance-rate bound, from each pair's last evaluation in ``data``, cannot
        keep beyond ``within``; the others' values are those lower bounds (``exact`` False), and
        they can have no row in force."""
        if kin.robot is not self.robot or data.collision is not self:
            raise ValueError("kinematics or collision data of another model")
        model, robot_data = self.robot.model, kin.data
        results = data.results
        k = len(results)
        if bound_far and data.evaluated is not None:
            # Γ_k(q) ≥ Γ_k(q₀) − Σ_j L[k, j] |q_j − q₀_j|, q₀ where pair k was last evaluated (the
            # bound holds along the straight segment, whatever path the robot took).
            q0, values0 = data.evaluated
            values = values0 - np.vecdot(self._lipschitz, np.abs(kin.q - q0))
            ask = (values < within).nonzero()[0]
            if ask.size == 0:  # every pair provably beyond within: no row, and coal is not asked
                return Distances(values, _NONE, self._no_rows, _NO_POINTS, within, False)
            pin.updateGeometryPlacements(model, robot_data, self.geom_model, data.pin)
            asked = np.array([pin.computeDistance(self.geom_model, data.pin, i).min_distance for i in ask.tolist()])
            values[ask], values0[ask], q0[ask] = asked, asked, kin.q
            near, exact = ask[asked < within], False
        else:
            pin.updateGeometryPlacements(model, robot_data, self.geom_model, data.pin)
            pin.computeDistances(self.geom_model, data.pin)
            values = np.fromiter(map(_MIN_DISTANCE, results), float, k)  # no Python loop: 4.7 µs for 50 pairs, not 7.8
            data.evaluated = (np.tile(kin.q, (k, 1)), values.copy())
            near, exact = (values < within).nonzero()[0], True
        if near.size == 0:
            return Distances(values, _NONE, self._no_rows, _NO_POINTS, within, exact)
        read = []
        for i in near.tolist():
            r = results[i]
            read += (r.getNearestPoint1(), r.getNearestPoint2(), r.normal)  # coal's n̂: p₂ − p₁ = Γ n̂, either sign of Γ
        witness = np.array(read).reshape(-1, 3, 3)
        rows = _pair_rows(witness, robot_data.J, self._relative, near)
        return Distances(values, near, rows, witness[:, :2], within, exact)
