"""The robot as Pinocchio splits it: one immutable :class:`RobotModel` per scene, and a
:class:`RobotData` per user (the controller, the session's view, a replay) that
:meth:`RobotModel.kinematics` evaluates at one q into a :class:`Kinematics` — fingertip poses
and Jacobians J_i^x, J_i^R (LOCAL_WORLD_ALIGNED), the palm pose and its Jacobian."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from reflexviz.grasp.stability import AntipodalStability, cross_finger_mask
from reflexviz.robot.scene import SceneError, SceneSpec

WORLD = pin.LOCAL_WORLD_ALIGNED


class RobotData:
    """One user's Pinocchio data (FK, frame placements, joint Jacobians) for a :class:`RobotModel`.
    ``current`` is the :class:`Kinematics` it holds now; evaluating it again makes that one stale."""

    __slots__ = ("robot", "pin", "oMf", "current")

    def __init__(self, robot: RobotModel):
        self.robot = robot
        self.pin = robot.model.createData()
        self.oMf = self.pin.oMf  # the frame placements, a view held once (looking it up costs per call)
        self.current: Kinematics | None = None


class Kinematics:
    """The robot at one configuration q, from the :class:`RobotData` evaluated there: fingertip
    centres x (m, 3), tip frames R (m, 3, 3), and J^x, J^R (m, 3, n) with ẋ_i = J_i^x q̇ and
    ω_i = J_i^R q̇, in the world frame. q is held, not copied: it must not change."""

    __slots__ = ("robot", "q", "x", "R", "_J", "_data")

    def __init__(self, robot: RobotModel, data: RobotData, q: np.ndarray):
        self.robot, self.q, self._data = robot, q, data
        oMf = data.oMf
        T = np.array([oMf[f].homogeneous for f in robot.tip_frames])
        # x contiguous: the grasp fields do elementwise arithmetic on it (twice as fast as on a strided view).
        self.x, self.R = T[:, :3, 3].copy(), T[:, :3, :3]
        self._J: np.ndarray | None = None  # the tips' Jacobians, read when first asked (a reach moves the palm)

    @property
    def Jx(self) -> np.ndarray:
        return self._tip_jacobians()[:, :3]

    @property
    def JR(self) -> np.ndarray:
        return self._tip_jacobians()[:, 3:]

    def _tip_jacobians(self) -> np.ndarray:
        if self._J is None:
            d = self.data
            self._J = np.array([pin.getFrameJacobian(self.robot.model, d, f, WORLD) for f in self.robot.tip_frames])
        return self._J

    @property
    def data(self) -> pin.Data:
        """The Pinocchio data evaluated at q (refused once it has been evaluated elsewhere)."""
        if self._data.current is not self:
            raise RuntimeError("stale kinematics: its RobotData has since been evaluated at another configuration")
        return self._data.pin

    def centre(self) -> np.ndarray:
        """The grasp centre the reach brings to its target (eq. 13) and the tips close to (eq. 2):
        the midpoint between the centroids of the hand's two sides — the fingertip centroid x_c
        of eq. 2 for two fingers, or sides of equal size; for two tips against one it lies
        between the pair and the one, where the centroid sat a third of the way from the pair."""
        if self.robot.side_weights is None:
            return self.x.sum(axis=0) / self.x.shape[0]
        return self.robot.side_weights @ self.x

    def palm_pose(self) -> pin.SE3:
        """The palm frame in the world (a copy)."""
        return pin.SE3(self.data.oMf[self.robot.palm_frame])

    def palm_position(self) -> np.ndarray:
        """The palm frame's origin in the world (a copy)."""
        return self.data.oMf[self.robot.palm_frame].translation

    def palm_rotation(self) -> np.ndarray:
        """The palm frame's rotation in the world (a copy)."""
        return self.data.oMf[self.robot.palm_frame].rotation

    def palm_jacobian(self) -> np.ndarray:
        """The palm's 6×n Jacobian (v, ω) in the world frame."""
        return pin.getFrameJacobian(self.robot.model, self.data, self.robot.palm_frame, WORLD)


def _frame_id(model: pin.Model, name: str, spec: SceneSpec) -> int:
    if not model.existFrame(name):
        raise SceneError(f"{spec.robot}: no site or body named '{name}' (named in {spec.path})")
    return model.getFrameId(name)


class RobotModel:
    """The robot of a scene: its Pinocchio model, frames, limits, fingertip geometry and finger
    selection; never changed after construction, so every user of the scene may share it."""

    def __init__(self, spec: SceneSpec):
        self.spec = spec
        try:
            self.model = pin.buildModelFromMJCF(str(spec.robot))
        except (RuntimeError, ValueError) as e:
            raise SceneError(f"{spec.robot}: Pinocchio could not read this MJCF file: {e}") from e
        self.nv = self.model.nv
        if self.model.nq != self.nv:
            raise SceneError(f"{spec.robot}: only revolute and prismatic joints are supported (nq = {self.model.nq}, nv = {self.nv})")
        if spec.home.shape != (self.nv,):
            raise SceneError(f"{spec.path}: home has {spec.home.size} values, the robot has {self.nv} joints")
        self.joint_names = tuple(self.model.names[1:])
        self.tip_frames = [_frame_id(self.model, t.centre_site, spec) for t in spec.fingertips]
        self.reference_frames = [_frame_id(self.model, t.reference_site, spec) for t in spec.fingertips]
        self.palm_frame = _frame_id(self.model, spec.palm_site, spec)
        self.q_min = self.model.lowerPositionLimit.copy()
        self.q_max = self.model.upperPositionLimit.copy()
        if np.any(spec.home < self.q_min) or np.any(spec.home > self.q_max):
            raise SceneError(f"{spec.path}: home lies outside the joint limits of {spec.robot}")
        self.reference_directions, self.tip_radii = self._tip_geometry()
        hand = set().union(*(self._supports(f) for f in self.tip_frames)) - self._supports(self.palm_frame)
        self.finger_joints = np.array(sorted(hand))
        self.finger_selection = np.eye(self.nv)[self.finger_joints]
        """Rows selecting the finger joints' velocities (those that move a tip but not the palm)."""
        self.home_palm_rotation, self.approach_rotation, self.closing_direction = self._approach()
        self.finger_groups = self._groups()
        """Each fingertip's side of the hand (0, 1): the scene's ``group``, else the side of the
        tips' centre it lies on along the closing direction at home."""
        self.stability = AntipodalStability(self.finger_groups)
        """φ_j and f (eq. 10) for this hand: each finger against the other side's centroid."""
        self.opposition = self.stability.chain(self.num_fingers)
        """W (m, m): d_j = Σ_i W[j, i] c_i, from the centroid of j's side to the other side's."""
        self.cross_mask = cross_finger_mask(self.finger_groups, self.num_fingers)
        """M (m, m): finger i descends φ_j in CFGD (eq. 11) where M[j, i] = 1, j on the other side."""
        sides = np.array(self.finger_groups)
        size = np.array([(sides == g).sum() for g in sides])
        self.side_weights = None if len(set(size.tolist())) == 1 else 0.5 / size
        if self.side_weights is not None:
            self.side_weights.flags.writeable = False
        """w_i = 1 / (2 |side of i|), the grasp centre Σ w_i x_i (None: sides of equal size, the centroid)."""
        self.all_fingers = np.ones((self.num_fingers, self.num_fingers))
        """PGD's selection (eq. 4): every φ_j."""
        for a in (self.q_min, self.q_max, self.reference_directions, self.tip_radii, self.finger_joints, self.finger_selection,
                  self.home_palm_rotation, self.approach_rotation, self.closing_direction, self.all_fingers):
            a.flags.writeable = False

    def _groups(self) -> tuple[int, ...]:
        named = [t.group for t in self.spec.fingertips]
        if all(g is not None for g in named):
            groups = tuple(named)
        elif any(g is not None for g in named):
            raise SceneError(f"{self.spec.path}: name every fingertip's group or none")
        elif self.num_fingers == 2:
            groups = (0, 1)
        else:
            data = self.model.createData()
            pin.framesForwardKinematics(self.model, data, self.spec.home)
            x = np.array([data.oMf[f].translation for f in self.tip_frames])
            along = (self.approach_rotation @ self.home_palm_rotation.T @ (x - x.mean(axis=0)).T).T @ self.closing_direction
            groups = tuple(int(v > 0) for v in along)
        if set(groups) != {0, 1}:
            raise SceneError(f"{self.spec.path}: the fingertips must oppose one another, some on each side of the "
                             f"hand; their groups are {list(groups)} (name each fingertip's group = 0 or 1)")
        return tuple(g ^ groups[0] for g in groups)  # finger 1's side is side 0

    def _approach(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The palm's rotation at home; at the end of a reach (the scene's ``approach_rpy_deg``,
        else the home one); and the horizontal direction the fingers close along there (the
        scene's ``closing_direction``, else the principal horizontal axis of the fingertip centres
        at home turned as the reach turns the palm, signed with its largest component positive:
        the line through the two tips of a two-finger hand, and the axis along which a hand's
        fingers spread farthest otherwise)."""
        data = self.model.createData()
        pin.framesForwardKinematics(self.model, data, self.spec.home)
        home = data.oMf[self.palm_frame].rotation.copy()
        rpy = self.spec.approach_rpy_deg
        approach = home if rpy is None else pin.rpy.rpyToMatrix(*np.radians(rpy))
        if self.spec.closing_direction is not None:
            return home, approach, np.array(self.spec.closing_direction)
        x = np.array([data.oMf[f].translation for f in self.tip_frames])
        x = (approach @ home.T @ (x - x.mean(axis=0)).T).T[:, :2]
        _, _, axes = np.linalg.svd(x)
        axis = axes[0] * np.sign(axes[0][np.argmax(np.abs(axes[0]))])
        return home, approach, np.array([axis[0], axis[1], 0.0])

    def _supports(self, frame: int) -> set[int]:
        joint = self.model.frames[frame].parentJoint
        return {self.model.joints[j].idx_v for j in self.model.supports[joint][1:]}

    @property
    def num_fingers(self) -> int:
        return len(self.tip_frames)

    def _tip_geometry(self) -> tuple[np.ndarray, np.ndarray]:
        """a_i (unit, tip frame) from the reference and centre sites; radii from the tip spheres."""
        frames = self.model.frames
        dirs = []
        for c, r in zip(self.tip_frames, self.reference_frames):
            if frames[c].parentJoint != frames[r].parentJoint:
                raise SceneError(f"{self.spec.robot}: a fingertip's centre and reference sites must be on the same body")
            offset = frames[c].placement.actInv(frames[r].placement).translation
            if np.linalg.norm(offset) < 1e-9:
                raise SceneError(f"{self.spec.robot}: reference site coincides with the fingertip centre")
            dirs.append(offset / np.linalg.norm(offset))
        geoms = pin.buildGeomFromMJCF(self.model, str(self.spec.robot), pin.COLLISION)
        radii = []
        for tip in self.spec.fingertips:
            if not geoms.existGeometryName(tip.geom):
                raise SceneError(f"{self.spec.robot}: no collision geom named '{tip.geom}' (fingertip '{tip.name}' of {self.spec.path})")
            shape = geoms.geometryObjects[geoms.getGeometryId(tip.geom)].geometry
            if not hasattr(shape, "radius") or hasattr(shape, "halfLength"):
                raise SceneError(f"{self.spec.robot}: fingertip geom '{tip.geom}' must be a sphere")
            radii.append(float(shape.radius))
        return np.array(dirs), np.array(radii)

    def check_q(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (self.nv,):
            raise ValueError(f"q must have shape ({self.nv},), got {q.shape}")
        if not np.isfinite(q).all():
            raise ValueError("q contains NaN or infinite values")
        return q

    def create_data(self) -> RobotData:
        """A new Pinocchio data for one user of this model."""
        return RobotData(self)

    def kinematics(self, q: np.ndarray, data: RobotData) -> Kinematics:
        """Forward kinematics and every joint Jacobian at q into ``data`` (one pass for all queries)."""
        if data.robot is not self:
            raise ValueError("this RobotData was created by another RobotModel")
        q = self.check_q(q)
        pin.computeJointJacobians(self.model, data.pin, q)
        pin.updateFramePlacements(self.model, data.pin)
        data.current = kin = Kinematics(self, data, q)
        return kin
