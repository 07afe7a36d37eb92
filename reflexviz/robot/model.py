"""Kinematics from Pinocchio: fingertip poses and Jacobians J_i^x, J_i^R (LOCAL_WORLD_ALIGNED)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from reflexviz.robot.scene import SceneError, SceneSpec


@dataclass(frozen=True)
class FingertipKinematics:
    """Fingertip centres x (m, 3), tip frames R (m, 3, 3), and J^x, J^R (m, 3, n) with
    ẋ_i = J_i^x q̇ and ω_i = J_i^R q̇, both in the world frame."""

    x: np.ndarray
    R: np.ndarray
    Jx: np.ndarray
    JR: np.ndarray


def _frame_id(model: pin.Model, name: str, spec: SceneSpec) -> int:
    if not model.existFrame(name):
        raise SceneError(f"{spec.robot}: no site or body named '{name}' (named in {spec.path})")
    return model.getFrameId(name)


class RobotModel:
    """The robot of a scene: its Pinocchio model, fingertips and limits."""

    def __init__(self, spec: SceneSpec):
        self.spec = spec
        try:
            self.model = pin.buildModelFromMJCF(str(spec.robot))
        except (RuntimeError, ValueError) as e:
            raise SceneError(f"{spec.robot}: Pinocchio could not read this MJCF file: {e}") from e
        self.data = self.model.createData()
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

    def update(self, q: np.ndarray) -> None:
        """Forward kinematics and all joint Jacobians at q (one pass for every query below)."""
        pin.computeJointJacobians(self.model, self.data, self.check_q(q))
        pin.updateFramePlacements(self.model, self.data)

    def frame_jacobian(self, frame: int) -> np.ndarray:
        return pin.getFrameJacobian(self.model, self.data, frame, pin.LOCAL_WORLD_ALIGNED)

    def fingertips(self) -> FingertipKinematics:
        """Fingertip kinematics at the configuration of the last ``update``."""
        J = np.array([self.frame_jacobian(f) for f in self.tip_frames])
        poses = [self.data.oMf[f] for f in self.tip_frames]
        return FingertipKinematics(
            x=np.array([p.translation for p in poses]),
            R=np.array([p.rotation for p in poses]),
            Jx=J[:, :3],
            JR=J[:, 3:],
        )

    def palm_pose(self) -> pin.SE3:
        return self.data.oMf[self.palm_frame]

    def palm_jacobian(self) -> np.ndarray:
        return self.frame_jacobian(self.palm_frame)

    def fingertip_kinematics(self, q: np.ndarray) -> FingertipKinematics:
        self.update(q)
        return self.fingertips()
