"""The controller and its joint-space QP (eq. 12)."""

from reflexviz.control.limits import CollisionLimit, JointBox, Rows
from reflexviz.control.qp import JointVelocityQP, QPResult
from reflexviz.control.tasks import VelocityTask, fingertip_tasks, frame_pose_task

__all__ = [
    "CollisionLimit",
    "JointBox",
    "JointVelocityQP",
    "QPResult",
    "Rows",
    "VelocityTask",
    "fingertip_tasks",
    "frame_pose_task",
]
