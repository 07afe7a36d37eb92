"""The reflexive grasp controller: params + mode machine + velocity fields + QP.

``step(observation) -> (command, info)`` at the tactile rate. It reads time only from
observation stamps, never the wall clock, so the same object runs batch studies, the
app and hardware. Requests (reach, grasp, lift, release, stop) and parameter changes
take effect at the next step.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from reflexviz.config import ControllerParams, validated
from reflexviz.control.signals import Command, Observation
from reflexviz.control.tasks import VelocityTask, fingertip_tasks, frame_pose_task
from reflexviz.control.tracking import TrackingQP
from reflexviz.grasp import (
    ANTIPODAL,
    GraspMode,
    ReflexState,
    angles_and_gradients_from_directions,
    cfgd_velocities,
    closing_velocities,
    orientation_field,
    pgd_velocities,
    with_normal_bias,
)
from reflexviz.robot.collision import CollisionModel
from reflexviz.robot.model import RobotModel

LIFT_HEIGHT = 0.10
LIFT_SPEED = 0.05
REACH_TOLERANCE = 0.004
REACH_SPEED = 0.15


class Phase(enum.Enum):
    IDLE = "idle"
    REACHING = "reaching"
    CLOSING = "closing"
    ADJUSTING = "adjusting"
    STABLE = "stable"
    LIFTING = "lifting"
    HOLDING = "holding"
    RELEASING = "releasing"
    FAULT = "fault"


@dataclass
class StepInfo:
    """What the step saw and decided, for overlays, plots and logs."""

    phase: Phase
    in_contact: np.ndarray
    contacts: np.ndarray  # (m, 3) world, NaN where none
    normals: np.ndarray  # (m, 3)
    angles: np.ndarray  # φ_i (m,), NaN unless every finger touches
    sensing_angles: np.ndarray  # θ_i (m,)
    linear: np.ndarray  # ẋ_{i,des} (m, 3)
    angular: np.ndarray  # ω_{i,des} (m, 3)
    qp_status: str = "idle"
    qp_time_s: float = 0.0
    reason: str = ""

    @staticmethod
    def empty(phase: Phase, m: int, reason: str = "") -> "StepInfo":
        nan = np.full((m, 3), np.nan)
        return StepInfo(phase, np.zeros(m, dtype=bool), nan, nan.copy(), np.full(m, np.nan), np.full(m, np.nan),
                        np.zeros((m, 3)), np.zeros((m, 3)), qp_status="hold", reason=reason)

    @property
    def mean_angle(self) -> float:
        return float(self.angles.mean())


@dataclass
class _Requests:
    action: str | None = None
    reach_target: np.ndarray | None = None
    then_grasp: bool = False
    palm_target: pin.SE3 | None = None


@dataclass
class ControllerState:
    phase: Phase = Phase.IDLE
    reflex: ReflexState | None = None
    lift_start_z: float = 0.0
    reach_target: np.ndarray | None = None
    palm_target: pin.SE3 | None = None
    grasp_on_arrival: bool = False
    reason: str = ""
    pending: _Requests = field(default_factory=_Requests)


class ReflexController:
    def __init__(self, robot: RobotModel, collision: CollisionModel, params: ControllerParams = ControllerParams()):
        self.robot, self.collision = robot, collision
        self.qp = TrackingQP(robot, collision)
        self.params = validated(params)
        self.state = ControllerState()
        self._next_params: ControllerParams | None = None

    # Requests, applied at the next step -------------------------------------------------
    def set_params(self, params: ControllerParams) -> None:
        self._next_params = validated(params)

    def reach(self, centre_target: np.ndarray, then_grasp: bool = False) -> None:
        target = np.asarray(centre_target, dtype=float)
        if target.shape != (3,) or not np.all(np.isfinite(target)):
            raise ValueError(f"reach target must be 3 finite numbers, got {centre_target!r}")
        self.state.pending = _Requests("reach", target, then_grasp)

    def move_palm(self, target: pin.SE3) -> None:
        if not (np.all(np.isfinite(target.translation)) and np.all(np.isfinite(target.rotation))):
            raise ValueError("palm target must be finite")
        self.state.pending = _Requests("palm", palm_target=target)

    def request(self, action: str) -> None:
        if action not in ("grasp", "lift", "release", "stop"):
            raise ValueError(f"unknown action {action!r}: expected grasp, lift, release or stop")
        self.state.pending = _Requests(action)

    def fault(self, reason: str) -> None:
        self.state.pending = _Requests("fault")
        self.state.reason = reason

    # The control step ----------------------------------------------------------------------
    def _start_grasp(self) -> None:
        self.state.reflex = ReflexState.initial(self.robot.num_fingers)
        self.state.phase = Phase.CLOSING

    def _start_lift(self) -> None:
        self.state.lift_start_z = float(self.robot.palm_pose().translation[2])
        self.state.phase = Phase.LIFTING

    def _apply_requests(self) -> None:
        if self._next_params is not None:
            self.params, self._next_params = self._next_params, None
        req, self.state.pending = self.state.pending, _Requests()
        s = self.state
        if req.action is None:
            return
        if req.action == "fault":
            s.phase = Phase.FAULT
        elif req.action == "stop":
            s.reason = ""
            s.phase = Phase.IDLE
        elif req.action == "reach":
            s.reach_target, s.grasp_on_arrival = req.reach_target, req.then_grasp
            s.palm_target = pin.SE3(self.robot.palm_pose())
            s.phase = Phase.REACHING
        elif req.action == "palm":
            if s.phase is Phase.IDLE:  # the gizmo moves the robot only when it is idle
                s.palm_target = req.palm_target
        elif req.action == "grasp":
            s.palm_target = None
            self._start_grasp()
        elif req.action == "lift":
            if s.reflex is None:
                s.reflex = ReflexState.initial(self.robot.num_fingers)
            self._start_lift()
        elif req.action == "release":
            s.phase = Phase.RELEASING

    def _tactile(self, obs: Observation, kin) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(in contact, contact points c, normals n, normal forces) of each fingertip."""
        m = self.robot.num_fingers
        if len(obs.tactile) != m:
            raise ValueError(f"observation has {len(obs.tactile)} tactile readings, the robot has {m} fingertips")
        prob = np.array([r.probability for r in obs.tactile], dtype=float)
        p = np.array([r.point_tip for r in obs.tactile], dtype=float).reshape(m, 3)
        norm = np.sqrt((p * p).sum(axis=1))
        touch = (prob > self.params.contact_probability) & (norm > 1e-9)  # NaN compares False
        # The sphere's outward normal at the contact, in the world frame.
        n = np.where(touch[:, None], (kin.R @ (p / np.where(touch, norm, 1.0)[:, None])[..., None])[..., 0], np.nan)
        c = kin.x + self.robot.tip_radii[:, None] * n
        force = np.array([r.force for r in obs.tactile], dtype=float)
        return touch, c, n, np.where(np.isfinite(force), force, 0.0)

    def step(self, obs: Observation) -> tuple[Command, StepInfo]:
        q = self.robot.check_q(obs.q)
        if not np.isfinite(obs.stamp):
            raise ValueError("observation stamp must be finite")
        self.robot.update(q)  # requests read the current palm pose
        self._apply_requests()
        kin = self.robot.fingertips()
        touch, c, n, force = self._tactile(obs, kin)
        m = self.robot.num_fingers
        p = self.params
        info = StepInfo(self.state.phase, touch, c, n, np.full(m, np.nan), np.full(m, np.nan),
                        np.zeros((m, 3)), np.zeros((m, 3)), reason=self.state.reason)
        theta_gradients = None
        if touch.all():
            # c and n are finite and n unit by construction (_tactile): the unchecked forms.
            info.angles = ANTIPODAL.angles(c, n)
            info.sensing_angles, theta_gradients = angles_and_gradients_from_directions(
                (kin.R @ self.robot.reference_directions[..., None])[..., 0], c - kin.x)
        tasks = self._tasks(kin, touch, c, n, force, info, theta_gradients)
        info.phase = self.state.phase
        if tasks is None:
            info.qp_status = "hold"
            return Command(obs.stamp, np.zeros(self.robot.nv)), info
        d = self.collision.distances(within=p.collision_activation)
        res = self.qp.solve(q, tasks, d, p.horizon, p.safety_margin, p.velocity_scale, p.damping,
                            p.collision_activation)
        info.qp_status, info.qp_time_s = res.status, res.solve_time_s
        return Command(obs.stamp, res.qdot), info

    def _tasks(self, kin, touch, c, n, force, info: StepInfo, theta_gradients=None) -> list[VelocityTask] | None:
        s, p = self.state, self.params
        if s.phase is Phase.FAULT:
            return None
        if s.phase is Phase.IDLE:
            if s.palm_target is None:
                return None
            return [frame_pose_task(self.robot.palm_jacobian(), self.robot.palm_pose(), s.palm_target, p.reach_gain)]
        if s.phase is Phase.REACHING:
            centre = np.mean(kin.x, axis=0)
            error = s.reach_target - centre
            if np.linalg.norm(error) < REACH_TOLERANCE:
                if s.grasp_on_arrival:
                    self._start_grasp()
                else:
                    s.phase = Phase.IDLE
                    s.palm_target = pin.SE3(self.robot.palm_pose())
                return self._tasks(kin, touch, c, n, force, info, theta_gradients)
            # eq. 13, ẋ_c = x* − x_c, carried by the palm with the fingers held and the
            # palm's orientation kept: the palm target moves with the centre's error.
            palm = self.robot.palm_pose()
            goal = pin.SE3(s.palm_target.rotation, palm.translation + error)
            fingers = self.robot.finger_selection
            return [frame_pose_task(self.robot.palm_jacobian(), palm, goal, p.reach_gain, max_linear=REACH_SPEED),
                    VelocityTask(fingers, np.zeros(fingers.shape[0]), 1.0)]
        if s.phase in (Phase.CLOSING, Phase.ADJUSTING, Phase.STABLE):
            threshold = np.inf if p.method == "vanilla" else 2 * np.deg2rad(p.stable_threshold_deg)
            f = float(np.sum(info.angles)) if touch.all() else np.nan
            s.reflex = s.reflex.update(touch, np.where(touch[:, None], n, np.nan), f, threshold)
            mode = s.reflex.mode
            if mode is GraspMode.STABLE:
                self._start_lift()
                return self._tasks(kin, touch, c, n, force, info, theta_gradients)
            s.phase = Phase.CLOSING if mode is GraspMode.CLOSING else Phase.ADJUSTING
            if mode is GraspMode.CLOSING:
                info.linear = closing_velocities(kin.x, p.closing_speed, s.reflex.retained_normals)
                return fingertip_tasks(kin, info.linear)
            field = cfgd_velocities if p.method == "cfgd" else pgd_velocities
            info.linear = with_normal_bias(field(c, n, p.adjust_speed), n, p.normal_speed)
            theta = info.sensing_angles
            delta = np.deg2rad(p.delta_deg)
            info.angular = orientation_field(theta, theta_gradients, p.rotation_speed, delta)
            alpha = (theta > delta).astype(float)
            return fingertip_tasks(kin, info.linear, info.angular, alpha)
        if s.phase in (Phase.LIFTING, Phase.HOLDING):
            retained = s.reflex.retained_normals if s.reflex is not None else np.zeros_like(kin.x)
            squeeze = np.where(np.isfinite(retained), retained, 0.0)
            up = np.zeros_like(kin.x)
            if s.phase is Phase.LIFTING:
                if self.robot.palm_pose().translation[2] - s.lift_start_z >= LIFT_HEIGHT:
                    s.phase = Phase.HOLDING
                else:
                    up[:, 2] = LIFT_SPEED
            # Squeeze along the retained normals, regulated toward the grip force: V_c below it,
            # easing off above it (an unregulated squeeze drove 12 N into a 20 mm cylinder
            # and popped it out of a grasp only 9° from antipodal).
            gain = np.clip((p.grip_force - force) / p.grip_force, -1.0, 1.0)
            info.linear = up + p.closing_speed * gain[:, None] * squeeze
            return fingertip_tasks(kin, info.linear)
        if s.phase is Phase.RELEASING:
            info.linear = -closing_velocities(kin.x, p.closing_speed)
            return fingertip_tasks(kin, info.linear)
        raise AssertionError(s.phase)
