"""Where a reach may be sent: the bound on the fingertip centre that the reach of eq. 13 can
bring the hand to, derived from the robot model, and the scene's table top.

The reach turns the palm to the scene's approach orientation (its home one by default) and the fingers to their home posture
(see ``ReflexController._reach_tasks``), so on arrival the fingertip centre x_c sits at a fixed
offset from the wrist, the origin w of the last arm joint: x_c = w + (x_c − w)|home. Each arm
link is rigid and each revolute joint's origin lies on its axis, so the distance between two
consecutive joint origins never changes, and the wrist lies within Σ_k ‖o_{k+1} − o_k‖ of the
second joint's origin o_2, which lies at a fixed distance from the foot s of o_2 on the first
joint's (fixed) axis. So no configuration brings x_c to a target x* with
‖x* − (x_c − w)|home − s‖ > ‖o_2 − s‖ + Σ_k ‖o_{k+1} − o_k‖: the arm's summed link lengths. A
stretched arm is singular and its joints bind first, so a target is refused a margin short of it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from reflexviz.robot.model import WORLD, RobotModel

REACH_MARGIN = 0.10  # m short of the arm's summed link lengths (see the README's Scenes section)


@dataclass(frozen=True)
class ReachBound:
    shoulder: np.ndarray
    """s: the foot of the second arm joint's origin on the first joint's axis (fixed in the world)."""
    hand: np.ndarray
    """(x_c − w) at home, in the world: the fingertip centre from the wrist, palm and fingers as at home."""
    links: float
    """The arm's summed link lengths from s to the wrist (m); infinite when an arm joint is not revolute."""
    table_height: float
    margin: float = REACH_MARGIN

    @staticmethod
    def of(robot: RobotModel, margin: float = REACH_MARGIN) -> "ReachBound":
        model, data = robot.model, robot.create_data()
        kin = robot.kinematics(robot.spec.home, data)
        d = data.pin
        arm = list(model.supports[model.frames[robot.palm_frame].parentJoint])[1:]  # the joints moving the palm
        origins = np.array([d.oMi[j].translation for j in arm])
        axis = pin.getJointJacobian(model, d, arm[0], WORLD)[3:, model.joints[arm[0]].idx_v]
        shoulder = origins[0] + ((origins[1] - origins[0]) @ axis) * axis if len(arm) > 1 else origins[0]
        revolute = all(model.joints[j].shortname().startswith("JointModelR") for j in arm)
        links = (np.linalg.norm(np.diff(np.vstack([shoulder, origins[1:]]), axis=0), axis=1).sum()
                 if revolute else math.inf)
        turn = robot.approach_rotation @ robot.home_palm_rotation.T  # the reach turns the palm as the scene asks
        return ReachBound(shoulder, turn @ (kin.centre() - origins[-1]), float(links), robot.spec.table_height, margin)

    @property
    def radius(self) -> float:
        """How far the wrist may be sent from the shoulder (m)."""
        return self.links - self.margin

    def refusal(self, target: np.ndarray) -> str | None:
        """Why the fingertip centre cannot be sent to ``target`` (None: it may): not 3 finite
        numbers, below the table top, or out of the arm's reach."""
        target = np.asarray(target, dtype=float)
        if target.shape != (3,) or not np.isfinite(target).all():
            return f"the reach target must be 3 finite numbers (m), got {np.array2string(target, precision=3)}"
        where = "(" + ", ".join(f"{v:.3f}" for v in target) + ") m"
        if target[2] < self.table_height:
            return (f"the reach target {where} is below the table top (z = {self.table_height:.3f} m): "
                    "nothing moves")
        wrist = float(np.linalg.norm(target - self.hand - self.shoulder))
        if wrist > self.radius:
            return (f"the reach target {where} is out of the arm's reach: with the palm and fingers as at home "
                    f"its wrist would be {wrist:.3f} m from the shoulder, past {self.radius:.3f} m (the arm's "
                    f"links, {self.links:.3f} m, less {self.margin * 100:.0f} cm): nothing moves")
        return None
