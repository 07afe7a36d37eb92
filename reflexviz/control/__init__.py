"""The controller and its joint-space QP (eq. 12)."""

from reflexviz.control.limits import CollisionLimit, PositionLimit, Rows, VelocityLimit
from reflexviz.control.qp import JointVelocityQP, QPResult
from reflexviz.control.tasks import VelocityTask, fingertip_tasks, frame_pose_task

__all__ = [
    "CollisionLimit",
    "JointVelocityQP",
    "PositionLimit",
    "QPResult",
    "Rows",
    "VelocityLimit",
    "VelocityTask",
    "fingertip_tasks",
    "frame_pose_task",
]
