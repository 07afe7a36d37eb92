"""Velocity tasks of the joint-space QP (eq. 12): each is ‖v − J q̇‖² with a weight."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from reflexviz.robot.model import Kinematics


@dataclass(frozen=True)
class VelocityTask:
    """weight · ‖target − jacobian q̇‖²; jacobian (r, n), target (r,)."""

    jacobian: np.ndarray
    target: np.ndarray
    weight: float = 1.0

    def __post_init__(self) -> None:
        if self.jacobian.ndim != 2 or self.target.shape != (self.jacobian.shape[0],):
            raise ValueError(f"task jacobian {self.jacobian.shape} and target {self.target.shape} do not match")
        # One sum per array: NaN or ±inf anywhere makes it non-finite (so would an overflow of
        # finite values, which no task of this robot comes near).
        if not math.isfinite(self.jacobian.sum() + self.target.sum() + self.weight):
            raise ValueError("task contains NaN or infinite values")
        if self.weight < 0:
            raise ValueError(f"task weight must be non-negative, got {self.weight}")


def fingertip_tasks(
    kin: Kinematics, linear: np.ndarray, angular: np.ndarray | None = None, alpha: np.ndarray | None = None
) -> list[VelocityTask]:
    """Σ_i ‖ẋ_{i,des} − J_i^x q̇‖² + α_i ‖ω_{i,des} − J_i^R q̇‖² of eq. 12 (the linear terms,
    all of weight 1, as one stacked task)."""
    m = kin.x.shape[0]
    linear = np.asarray(linear, dtype=float)
    if linear.shape != (m, 3):
        raise ValueError(f"task jacobian {kin.Jx.shape} and target {linear.shape} do not match: one ẋ per fingertip")
    tasks = [VelocityTask(kin.Jx.reshape(3 * m, -1), linear.reshape(3 * m))]
    if angular is not None and alpha is not None:
        tasks += [VelocityTask(kin.JR[i], np.asarray(angular[i], dtype=float), float(alpha[i]))
                  for i in range(kin.x.shape[0]) if alpha[i] > 0]
    return tasks


def bounded_twist(v: np.ndarray, w: np.ndarray, max_linear: float, max_angular: float) -> np.ndarray:
    """The twist (v, ω), each part scaled down to at most its speed."""
    nv, nw = math.sqrt(v @ v), math.sqrt(w @ w)
    return np.concatenate((v * (max_linear / nv) if nv > max_linear else v, w * (max_angular / nw) if nw > max_angular else w))


def pose_twist(current: pin.SE3, target: pin.SE3, gain: float, max_linear: float, max_angular: float) -> np.ndarray:
    """A world-aligned twist (v, ω) that moves ``current`` toward ``target``, speed-bounded."""
    return bounded_twist(gain * (target.translation - current.translation),
                         gain * pin.log3(target.rotation @ current.rotation.T), max_linear, max_angular)


def frame_pose_task(jacobian6: np.ndarray, current: pin.SE3, target: pin.SE3, gain: float,
                    max_linear: float = 0.2, max_angular: float = 1.0, weight: float = 1.0) -> VelocityTask:
    """Track a frame pose (the palm) with a LOCAL_WORLD_ALIGNED 6×n Jacobian."""
    return VelocityTask(jacobian6, pose_twist(current, target, gain, max_linear, max_angular), weight)

