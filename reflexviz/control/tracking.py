"""The arm–hand tracking QP of eq. 12 for one robot: tasks in, bounded joint velocities out."""

from __future__ import annotations

import numpy as np

from reflexviz.control.limits import CollisionLimit, JointBox
from reflexviz.control.qp import JointVelocityQP, QPResult
from reflexviz.control.tasks import VelocityTask
from reflexviz.robot.collision import CollisionModel, Distances
from reflexviz.robot.model import Kinematics, RobotModel


class TrackingQP:
    """The joint box (velocity and horizon joint limits) and the collision rows in force, over
    OSQP set up once per set of rows in force."""

    def __init__(self, robot: RobotModel, collision: CollisionModel):
        spec = robot.spec
        self.robot, self.collision = robot, collision
        self.vmax = spec.velocity_limits
        self.box = JointBox(robot.q_min, robot.q_max, self.vmax)
        self.collision_limit = CollisionLimit(collision.pattern)
        self.qp = JointVelocityQP(robot.nv, self.collision_limit.pattern)
        self.damping_weights = np.asarray(spec.damping_weights, dtype=float)
        self._damping = (None, None)  # (λ, λ · weights): the QP keeps the array it was given

    def solve(
        self,
        kin: Kinematics,
        tasks: list[VelocityTask],
        distances: Distances,
        horizon: float,
        margin: float,
        velocity_scale: float,
        damping: float,
        activation: float | None = None,
    ) -> QPResult:
        """q̇ for ``tasks`` at the configuration of ``kin`` (the one ``distances`` were evaluated
        at) under every limit; zero if OSQP does not solve it."""
        if damping != self._damping[0]:
            self._damping = (damping, damping * self.damping_weights)
        lower, upper = self.box.bounds(kin.q, horizon, velocity_scale)
        rows = self.collision_limit.rows(distances, horizon, margin, activation)
        return self.qp.solve(tasks, lower, upper, rows, self._damping[1])
