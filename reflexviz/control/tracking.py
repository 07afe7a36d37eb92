"""The arm–hand tracking QP of eq. 12 for one robot: tasks in, bounded joint velocities out."""

from __future__ import annotations

import numpy as np

from reflexviz.control.limits import CollisionLimit, PositionLimit, VelocityLimit
from reflexviz.control.qp import JointVelocityQP, QPResult
from reflexviz.control.tasks import VelocityTask
from reflexviz.robot.collision import CollisionModel, Distances
from reflexviz.robot.model import Kinematics, RobotModel


class TrackingQP:
    """Velocity, horizon joint-limit and collision rows over one OSQP problem set up once."""

    def __init__(self, robot: RobotModel, collision: CollisionModel):
        spec = robot.spec
        self.robot, self.collision = robot, collision
        self.vmax = spec.velocity_limits
        self.velocity = VelocityLimit(self.vmax)
        self.position = PositionLimit(robot.q_min, robot.q_max, self.vmax)
        self.collision_limit = CollisionLimit(collision.pattern)
        self.qp = JointVelocityQP(robot.nv, [self.velocity.pattern, self.position.pattern, self.collision_limit.pattern])
        self.damping_weights = np.asarray(spec.damping_weights, dtype=float)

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
        rows = [
            self.velocity.rows(velocity_scale),
            self.position.rows(kin.q, horizon, velocity_scale),
            self.collision_limit.rows(distances, horizon, margin, activation),
        ]
        return self.qp.solve(tasks, rows, damping * self.damping_weights, velocity_scale * self.vmax)
