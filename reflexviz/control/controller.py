"""The reflexive grasp controller: params + mode machine + velocity fields + QP.

``step(observation, requests) -> (command, info)`` at the tactile rate. It reads time only
from observation stamps, never the wall clock, so the same object runs batch studies, the
app and hardware. Requests (:mod:`reflexviz.control.requests`) take effect inside ``step``,
in the order given. Each step first advances the phase (:meth:`ReflexController._transition`),
then asks that phase's task builder what the fingertips should do.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from reflexviz.config import ControllerParams, validated
from reflexviz.control.requests import Grasp, Lift, MovePalm, Reach, Release, Request, SetParams, Stop
from reflexviz.control.signals import Command, Observation
from reflexviz.control.tasks import VelocityTask, bounded_twist, fingertip_tasks, frame_pose_task
from reflexviz.control.tracking import TrackingQP
from reflexviz.control import kernels
from reflexviz.grasp import Phase, ReflexState, angles_and_gradients_from_directions, closing_field, orientation_field
from reflexviz.robot.collision import CollisionModel
from reflexviz.robot.model import Kinematics, RobotModel

LIFT_HEIGHT = 0.10
LIFT_SPEED = 0.05
REACH_TOLERANCE = 0.004
REACH_SPEED = 0.15


@dataclass
class StepInfo:
    """What the step saw and decided, for overlays, plots and logs."""

    phase: Phase
    in_contact: np.ndarray  # sensed, or held through a contact loss shorter than the debounce
    contacts: np.ndarray  # (m, 3) world, NaN where none
    normals: np.ndarray  # (m, 3)
    angles: np.ndarray  # φ_i (m,), NaN unless every finger touches
    sensing_angles: np.ndarray  # θ_i (m,)
    linear: np.ndarray  # ẋ_{i,des} (m, 3)
    angular: np.ndarray  # ω_{i,des} (m, 3)
    qp_status: str = "idle"
    qp_time_s: float = 0.0
    qp_iterations: int = 0  # OSQP's iterations; 0 when the unconstrained minimiser was feasible
    reason: str = ""

    @staticmethod
    def empty(phase: Phase, m: int, reason: str = "") -> "StepInfo":
        nan = np.full((m, 3), np.nan)
        return StepInfo(phase, np.zeros(m, dtype=bool), nan, nan.copy(), np.full(m, np.nan), np.full(m, np.nan),
                        np.zeros((m, 3)), np.zeros((m, 3)), qp_status="hold", reason=reason)

    @property
    def mean_angle(self) -> float:
        return float(self.angles.mean())


@dataclass(slots=True)
class Sensed:
    """One tactile sample as the controller reads it (Sec. III): contacts c_i, normals n_i (NaN
    rows for fingers not in contact), forces, and — when every finger touches — φ_j (eq. 10),
    θ_i (eq. 5) and, in the two modes (None elsewhere), the gradients ∇_{c_i} φ_j. ``directions``:
    each touching finger's unit contact direction in its tip frame (NaN rows elsewhere)."""

    touch: np.ndarray
    every: bool
    """Every finger in contact (the angles are defined)."""
    c: np.ndarray
    n: np.ndarray
    force: np.ndarray
    angles: np.ndarray
    angle_gradients: np.ndarray | None
    theta: np.ndarray
    directions: np.ndarray


@dataclass
class Targets:
    """What one phase asks of the QP: its tasks (None: hold still) and the fingertip twists."""

    tasks: list[VelocityTask] | None
    linear: np.ndarray
    angular: np.ndarray


@dataclass
class ControllerState:
    phase: Phase = Phase.IDLE
    reflex: ReflexState | None = None
    lift_start_z: float = 0.0
    squeeze: np.ndarray | None = None
    """The retained normals a lift squeezes along (zero rows for fingers that never touched)."""
    reach_target: np.ndarray | None = None
    palm_target: pin.SE3 | None = None
    grasp_on_arrival: bool = False
    reason: str = ""
    contact_directions: np.ndarray | None = None
    """Each finger's last sensed contact direction in its tip frame (held through a debounced loss)."""


class ReflexController:
    def __init__(self, robot: RobotModel, collision: CollisionModel, params: ControllerParams = ControllerParams()):
        self.robot, self.collision = robot, collision
        self.data, self.collision_data = robot.create_data(), collision.create_data()  # this controller's own
        self.qp = TrackingQP(robot, collision)
        fingers = robot.finger_selection
        self._fingers_still = VelocityTask(fingers, np.zeros(fingers.shape[0]))
        # Read-only arrays for what a step reports as none (no contact, no angle) or zero (no
        # fingertip twist): shared by every StepInfo rather than allocated per step.
        self._none, self._zero = np.full((robot.num_fingers, 3), np.nan), np.zeros((robot.num_fingers, 3))
        self._no_angles, self._untouched = np.full(robot.num_fingers, np.nan), np.zeros(robot.num_fingers, dtype=bool)
        self._touching = np.ones(robot.num_fingers, dtype=bool)
        for a in (self._none, self._zero, self._no_angles, self._untouched, self._touching):
            a.flags.writeable = False
        self.params = validated(params)
        self.state = ControllerState()

    def fault(self, reason: str) -> None:
        """Stop now: zero velocity until a Stop (the control thread's own call, e.g. a lost link)."""
        self.state.phase = Phase.FAULT
        self.state.reason = reason

    # Requests ---------------------------------------------------------------------------------
    def _start_grasp(self) -> None:
        self.state.reflex = ReflexState.initial(self.robot.num_fingers)
        self.state.contact_directions = np.full((self.robot.num_fingers, 3), np.nan)
        self.state.palm_target = None
        self.state.phase = Phase.CLOSING

    def _start_lift(self, kin: Kinematics) -> None:
        s = self.state
        if s.reflex is None:
            s.reflex = ReflexState.initial(self.robot.num_fingers)
        retained = s.reflex.retained_normals  # fixed from here on: the modes are over
        s.squeeze = np.where(np.isfinite(retained), retained, 0.0)
        s.lift_start_z = float(kin.palm_position()[2])
        s.phase = Phase.LIFTING

    def _apply(self, request: Request, kin: Kinematics) -> None:
        s = self.state
        match request:
            case SetParams(params):
                self.params = params
            case Stop():
                s.reason, s.phase = "", Phase.IDLE
            case Reach(target, then_grasp):
                s.reach_target, s.grasp_on_arrival = target, then_grasp
                s.palm_target = kin.palm_pose()
                s.phase = Phase.REACHING
            case MovePalm(target):
                if s.phase is Phase.IDLE:  # the gizmo moves the robot only when it is idle
                    s.palm_target = target
            case Grasp():
                self._start_grasp()
            case Lift():
                self._start_lift(kin)
            case Release():
                s.phase = Phase.RELEASING
            case _:
                raise TypeError(f"not a controller request: {request!r}")

    def _tactile(self, obs: Observation, kin: Kinematics) -> Sensed:
        """The contacts of one observation, without the angles: which fingertips touch, their
        contact points c and normals n (:func:`kernels.tip_contacts`), normal forces and tip-frame
        unit directions. The per-finger scalars are read as Python numbers: over m fingers,
        Python's ``all``/``any`` cost a tenth of numpy's reductions."""
        m = self.robot.num_fingers
        readings = obs.tactile
        if len(readings) != m:
            raise ValueError(f"observation has {len(readings)} tactile readings, the robot has {m} fingertips")
        threshold = self.params.contact_probability
        contacts = [r.probability > threshold for r in readings]  # NaN compares False
        force = np.array([r.force if math.isfinite(r.force) else 0.0 for r in readings])
        if not any(contacts):  # no contact (reaching, closing in free space): nothing to place on the tips
            return Sensed(self._untouched, False, self._none, self._none, force, self._no_angles, None,
                          self._no_angles, self._none)
        p = np.array([r.point_tip for r in readings], dtype=float).reshape(m, 3)
        touch, local, n, c = kernels.tip_contacts(p, np.array(contacts), kin.R, kin.x, self.robot.tip_radii)
        return Sensed(touch, all(touch.tolist()), c, n, force, self._no_angles, None, self._no_angles, local)

    def step(self, obs: Observation, requests: Sequence[Request] = ()) -> tuple[Command, StepInfo]:
        kin = self.robot.kinematics(obs.q, self.data)  # requests read the current palm pose
        if not math.isfinite(obs.stamp):
            raise ValueError("observation stamp must be finite")
        for request in requests:
            self._apply(request, kin)
        sensed = self.sense(obs, kin)
        self._transition(kin, sensed, obs.stamp)
        if self.state.phase is Phase.ADJUSTING:
            if self.state.reflex.holding:
                sensed = self._held(kin, sensed)
            elif sensed.angle_gradients is None:  # adjusting from a phase read without gradients (a reach arriving in contact)
                sensed = self._read(sensed)
        targets = self._targets(kin, sensed)
        s, p = self.state, self.params
        info = StepInfo(s.phase, sensed.touch, sensed.c, sensed.n, sensed.angles, sensed.theta,
                        targets.linear, targets.angular, reason=s.reason)
        if targets.tasks is None:
            info.qp_status = "hold"
            return Command(obs.stamp, np.zeros(self.robot.nv)), info
        d = self.collision.distances(kin, self.collision_data, within=p.collision_activation, bound_far=True)
        res = self.qp.solve(kin, targets.tasks, d, p.horizon, p.safety_margin, p.velocity_scale, p.damping,
                            p.collision_activation)
        info.qp_status, info.qp_time_s, info.qp_iterations = res.status, res.solve_time_s, res.iterations
        return Command(obs.stamp, res.qdot), info

    def sense(self, obs: Observation, kin: Kinematics) -> Sensed:
        """What the controller reads from one observation at the configuration of ``kin``."""
        contacts, s = self._tactile(obs, kin), self.state
        if s.contact_directions is not None and contacts.directions is not self._none:  # a grasp, a contact
            # Each finger's last contact direction, in a new array (none is written to in place).
            s.contact_directions = (contacts.directions if contacts.every else
                                    np.where(contacts.touch[:, None], contacts.directions, s.contact_directions))
        return self._read(contacts)

    def reread(self, obs: Observation, kin: Kinematics, phase: Phase) -> Sensed:
        """What a step in ``phase`` read from ``obs``, for a log that names each tick's phase but
        not the controller's state (an LCM log): a finger's contact lost while adjusting is held at
        its last sensed direction, as the step held it through the debounce (a loss outlasting it
        ends the adjusting)."""
        s = self.state
        if s.contact_directions is None:
            s.contact_directions = np.full((self.robot.num_fingers, 3), np.nan)
        s.phase = phase
        sensed = self.sense(obs, kin)
        if phase is Phase.ADJUSTING and not sensed.every and np.isfinite(s.contact_directions).all():
            sensed = self._held(kin, sensed)
        return sensed

    def _read(self, contacts: Sensed) -> Sensed:
        """``contacts`` with φ_j (eq. 10) from c and n, their gradients ∇_{c_i} φ_j in the two modes
        (the only phases whose fields descend them), and θ_i (eq. 5) in each tip's frame
        (θ_i = ∠(a_i, the contact direction), both fixed in the tip), by the compiled kernels."""
        if not contacts.every:
            return contacts
        contacts.theta = kernels.angles(self.robot.reference_directions, contacts.directions)
        gradients = self.state.phase is Phase.CLOSING or self.state.phase is Phase.ADJUSTING
        contacts.angles, G = kernels.antipodal_angles(contacts.c, contacts.n, gradients)
        contacts.angle_gradients = G if gradients else None
        return contacts

    def _held(self, kin: Kinematics, sensed: Sensed) -> Sensed:
        """Adjusting through a debounced contact loss: each lost finger at its last contact
        direction on the tip (the point moves with the tip), so the field carries on from there."""
        local = np.where(sensed.touch[:, None], sensed.directions, self.state.contact_directions)
        touch, local, n, c = kernels.tip_contacts(local, self._touching, kin.R, kin.x, self.robot.tip_radii)
        return self._read(Sensed(touch, True, c, n, sensed.force, self._no_angles, None, self._no_angles, local))

    # Phase transitions ------------------------------------------------------------------------
    def _transition(self, kin: Kinematics, sensed: Sensed, now: float) -> None:
        """Reach arrival, the mode machine of Sec. III-A (closing ⇄ adjusting → stable ⇒ lift, a
        contact loss while adjusting debounced by ``contact_debounce_ms``, stable once it has held
        ``stable_dwell_ms``), and the end of the lift; several may follow one another in one step."""
        s, p = self.state, self.params
        if s.phase is Phase.REACHING and math.dist(s.reach_target, kin.centre()) < REACH_TOLERANCE:
            if s.grasp_on_arrival:
                self._start_grasp()
            else:
                s.phase, s.palm_target = Phase.IDLE, kin.palm_pose()
        if s.phase in (Phase.CLOSING, Phase.ADJUSTING):
            threshold = math.inf if p.method == "vanilla" else 2 * math.radians(p.stable_threshold_deg)
            f = math.fsum(sensed.angles.tolist()) if sensed.every else math.nan
            dwell = 0.0 if p.method == "vanilla" else p.stable_dwell_ms / 1000.0  # vanilla lifts on contact
            s.reflex = s.reflex.update(sensed.touch, sensed.n, f, threshold, now, p.contact_debounce_ms / 1000.0, dwell)
            if s.reflex.mode is Phase.STABLE:
                self._start_lift(kin)
            else:
                s.phase = s.reflex.mode
        if s.phase is Phase.LIFTING and kin.palm_position()[2] - s.lift_start_z >= LIFT_HEIGHT:
            s.phase = Phase.HOLDING

    # Task builders, one per phase ---------------------------------------------------------------
    def _targets(self, kin: Kinematics, sensed: Sensed) -> Targets:
        zero = self._zero
        phase = self.state.phase
        if phase is Phase.FAULT:
            return Targets(None, zero, zero)
        if phase is Phase.IDLE:
            return Targets(self._idle_tasks(kin), zero, zero)
        if phase is Phase.REACHING:
            return Targets(self._reach_tasks(kin), zero, zero)
        if phase is Phase.ADJUSTING:
            return self._adjusting(kin, sensed)
        if phase is Phase.CLOSING:
            linear = closing_field(kin.x, self.params.closing_speed, self.state.reflex.retained_normals)  # eq. 2, 3
        elif phase in (Phase.LIFTING, Phase.HOLDING):
            linear = self._lift_velocities(sensed.force)
        elif phase is Phase.RELEASING:
            linear = -closing_field(kin.x, self.params.closing_speed)
        else:
            raise AssertionError(phase)
        return Targets(fingertip_tasks(kin, linear), linear, zero)

    def _idle_tasks(self, kin: Kinematics) -> list[VelocityTask] | None:
        """Hold still, or follow the pre-closure pose the user set."""
        s = self.state
        if s.palm_target is None:
            return None
        return [frame_pose_task(kin.palm_jacobian(), kin.palm_pose(), s.palm_target, self.params.reach_gain)]

    def _reach_tasks(self, kin: Kinematics) -> list[VelocityTask]:
        """eq. 13, ẋ_c = x* − x_c, carried by the palm with the fingers held and the palm's
        orientation kept: the palm target moves with the centre's error."""
        s, gain = self.state, self.params.reach_gain
        turn = pin.log3(s.palm_target.rotation @ kin.palm_rotation().T)
        twist = bounded_twist(gain * (s.reach_target - kin.centre()), gain * turn, REACH_SPEED, 1.0)
        return [VelocityTask(kin.palm_jacobian(), twist), self._fingers_still]

    def _adjusting(self, kin: Kinematics, sensed: Sensed) -> Targets:
        """CFGD (eq. 11) or PGD (eq. 4) in the tangent planes with the normal term V_n (eq. 14),
        and the sensing-cap rotation (eq. 5) on the fingers past δ (α_i = 1)."""
        p = self.params
        linear = kernels.adjustment_velocities(sensed.angle_gradients, sensed.n, p.adjust_speed, p.normal_speed,
                                               p.method == "cfgd")  # n unit by construction (_tactile)
        delta = math.radians(p.delta_deg)
        past = sensed.theta > delta
        if not past.any():  # every contact inside the valid sensing area: no rotation task
            return Targets(fingertip_tasks(kin, linear), linear, self._zero)
        # ∇_ω θ_i in the tip frame, where θ_i was read, turned into the world.
        theta, gradients = angles_and_gradients_from_directions(self.robot.reference_directions, sensed.directions)
        angular = orientation_field(theta, np.matvec(kin.R, gradients), p.rotation_speed, delta)
        return Targets(fingertip_tasks(kin, linear, angular, past.astype(float)), linear, angular)

    def _lift_velocities(self, force: np.ndarray) -> np.ndarray:
        """Up at the lift speed (while lifting), squeezing along the retained normals regulated
        toward the grip force: V_c below it, easing off above it (an unregulated squeeze drove
        12 N into a 20 mm cylinder and popped it out of a grasp only 9° from antipodal).

        One squeeze for every finger, from the mean normal force of the fingers that touched: the
        object's weight along the normals makes their forces differ, and a squeeze per finger
        then never settles — one finger presses on while the other eases off, and the hand walks
        the object sideways (0.05 mm/s on the box)."""
        p, s = self.params, self.state
        touched = s.squeeze.any(axis=1)
        mean = math.fsum(force[touched].tolist()) / int(touched.sum()) if touched.any() else 0.0
        gain = min(max((p.grip_force - mean) * (p.closing_speed / p.grip_force), -p.closing_speed), p.closing_speed)
        v = gain * s.squeeze
        if s.phase is Phase.LIFTING:
            v[:, 2] += LIFT_SPEED
        return v
