"""The reflexive grasp controller: params + mode machine + velocity fields + QP.

``step(observation, requests) -> (command, info)`` at the tactile rate. It reads time only
from observation stamps, never the wall clock, so the same object runs batch studies, the
app and hardware. Requests (:mod:`reflexviz.control.requests`) take effect inside ``step``,
in the order given. Each step first advances the phase (:meth:`ReflexController._transition`),
then asks that phase's task builder what the fingertips should do.

Every motion ends in a told outcome, decided on what the controller senses (the joint
encoders and the tactile readings, never the simulator's truth): a reach arrives or is
blocked, a close touches with every finger or closes on nothing (its fingertips stalled, or
its budget spent: the fingers open again, then idle), a lift or hold that loses the sensed
contact on a finger (on three or more, on a side of the hand) past the debounce has dropped the
object (the fingers stop), a release
opens the fingers to the home posture, a home arrives or is blocked. A blocked motion names
what binds: the joints at a limit, the collision pairs at the margin.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from reflexviz.config import ControllerParams, validated
from reflexviz.control.progress import Progress
from reflexviz.control.requests import Grasp, Home, Lift, MovePalm, Reach, Release, Request, SetParams, Stop
from reflexviz.control.signals import Command, Observation
from reflexviz.control.tasks import VelocityTask, bounded_twist, fingertip_tasks, frame_pose_task
from reflexviz.control.tracking import TrackingQP
from reflexviz.control import kernels
from reflexviz.grasp import (Phase, ReflexState, angles_and_gradients_from_directions, closing_field,
                            force_regulated_normal_speeds, orientation_field)
from reflexviz.grasp.estimate import AngleAverage, deviations
from reflexviz.robot.collision import CollisionModel
from reflexviz.robot.model import Kinematics, RobotModel

GRIP_READY = 0.9  # the lift goes at full speed once the fingers' mean force is this share of the grip force
REACH_TOLERANCE = 0.004
PRESHAPE_TOLERANCE = 0.05  # rad: a reach arrives with every finger joint this near its home angle
SHAPE_HELD = 1e-3  # rad: a hand this near its home shape is held still in it (a reach from home is as it was)
REACH_SPEED = 0.15
HOME_TOLERANCE = 0.01  # rad, every joint: arrived home
OPEN_TOLERANCE = 0.02  # rad, every finger joint: opened to the home finger posture
JOINT_SPEED = 1.0  # rad/s: the fastest a home or a release asks of a joint (the QP's box bounds it too)
PROGRESS_M = 0.001  # a reach or a close that gains less than this in the stall time has stalled
PROGRESS_RAD = 0.01  # … a home or a release
AT_LIMIT_RAD = 0.02  # a joint this close to a limit binds
AT_MARGIN_M = 0.002  # a collision pair this close to the safety margin binds

DROPPED = "dropped"
CLOSED_ON_NOTHING = "closed_on_nothing"
REACH_BLOCKED = "reach_blocked"
HOME_BLOCKED = "home_blocked"
OPEN_BLOCKED = "open_blocked"
OUTCOMES = (DROPPED, CLOSED_ON_NOTHING, REACH_BLOCKED, HOME_BLOCKED, OPEN_BLOCKED)
"""How a motion ends when not as asked (``ControllerState.outcome``; "" otherwise)."""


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
    qp_osqp: tuple[bool, float, float] = (False, 0.0, 0.0)  # OSQP set up anew?, its set-up or update and its solve (s), inside qp_time_s
    reason: str = ""
    outcome: str = ""  # how the last motion ended when not as asked (controller.OUTCOMES), else ""
    estimated_angles: np.ndarray | None = None  # φ̂_j at the averaged contacts (m,), None without the window
    stability_margin: float = math.nan  # z σ_f / m (rad): how far below the threshold ½f̂ must lie to lift
    palm_twist: np.ndarray | None = None  # the reach's world-aligned palm twist (v, ω) (eq. 13), None in other phases

    @staticmethod
    def empty(phase: Phase, m: int, reason: str = "") -> "StepInfo":
        nan = np.full((m, 3), np.nan)
        return StepInfo(phase, np.zeros(m, dtype=bool), nan, nan.copy(), np.full(m, np.nan), np.full(m, np.nan),
                        np.zeros((m, 3)), np.zeros((m, 3)), qp_status="hold", reason=reason)

    @property
    def mean_angle(self) -> float:
        return float(self.angles.mean())

    @property
    def estimated_mean_angle(self) -> float:
        """The mean of φ̂_j at the averaged contacts (the stability decision's; NaN without it)."""
        return float(self.estimated_angles.mean()) if self.estimated_angles is not None else math.nan

    @property
    def decided_mean_angle(self) -> float:
        """The mean angle the stability decision judged: the averaged one when there is one, else
        one sample's (the paper's rule)."""
        return self.estimated_mean_angle if self.estimated_angles is not None else self.mean_angle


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
    """What one phase asks of the QP: its tasks (None: hold still), the fingertip twists and,
    while reaching, the palm's."""

    tasks: list[VelocityTask] | None
    linear: np.ndarray
    angular: np.ndarray
    palm_twist: np.ndarray | None = None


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
    """Why: a fault's cause, or the message of the last outcome (\"lost the object at t = … s\")."""
    outcome: str = ""
    """How the last motion ended when not as asked (one of ``OUTCOMES``), "" otherwise."""
    contact_directions: np.ndarray | None = None
    """Each finger's last sensed contact direction in its tip frame (held through a debounced loss)."""
    average: AngleAverage | None = None
    """The angles averaged over time for the stability decision (grasp.estimate)."""
    lost_since: float = math.nan
    """While lifting or holding: when a finger's sensed contact was lost (NaN: every finger touches)."""
    gripped: bool = False
    """Every finger in sensed contact with half the grip force on their mean, since the lift
    began (the squeeze regulates the mean; the object's weight and the table share it unevenly,
    6.8 N against 1.2 N on a resting ellipsoid): the lift rises from then on
    and a sensed contact lost past the debounce is a drop (before it, the grip is still building,
    near the sensor's force floor, and the squeeze carries on along the retained normals)."""
    watched: Phase | None = None
    """The phase whose motion ``progress`` watches, and since when (``phase_since``)."""
    phase_since: float = math.nan
    progress: Progress = field(default_factory=Progress)


class ReflexController:
    def __init__(self, robot: RobotModel, collision: CollisionModel, params: ControllerParams = ControllerParams()):
        self.robot, self.collision = robot, collision
        self.data, self.collision_data = robot.create_data(), collision.create_data()  # this controller's own
        self.qp = TrackingQP(robot, collision)
        fingers = robot.finger_selection
        self._fingers_still = VelocityTask(fingers, np.zeros(fingers.shape[0]))
        self._approach = robot.approach_rotation
        """The palm's orientation a reach turns it to, the scene's (by default its home one: Sec.
        IV-C reaches from the default pose; each grasp's adjustment and lift tilt the palm, 9° in
        the table scene's box, and a reach that kept the tilt compounded it grasp after grasp)."""
        self._home_fingers = robot.spec.home[robot.finger_joints]  # the hand's pre-closure shape
        # Read-only arrays for what a step reports as none (no contact, no angle) or zero (no
        # fingertip twist): shared by every StepInfo rather than allocated per step.
        self._none, self._zero = np.full((robot.num_fingers, 3), np.nan), np.zeros((robot.num_fingers, 3))
        self._no_angles, self._untouched = np.full(robot.num_fingers, np.nan), np.zeros(robot.num_fingers, dtype=bool)
        self._touching = np.ones(robot.num_fingers, dtype=bool)
        for a in (self._none, self._zero, self._no_angles, self._untouched, self._touching):
            a.flags.writeable = False
        self.params = validated(params)
        self.state = ControllerState()
        self._home = robot.spec.home.copy()
        self._identity = np.eye(robot.nv)
        self._palm_still = np.zeros(6)
        self._diagnosis = collision.create_data()  # what binds, read only when a motion stalls

    def fault(self, reason: str) -> None:
        """Stop now: zero velocity until a Stop (the control thread's own call, e.g. a lost link)."""
        self.state.phase = Phase.FAULT
        self.state.reason = reason

    # Requests ---------------------------------------------------------------------------------
    def _start_grasp(self) -> None:
        self.state.reflex = ReflexState.initial(self.robot.num_fingers)
        self.state.average = AngleAverage.empty(self.robot.num_fingers)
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
        s.lost_since, s.gripped = math.nan, False
        s.phase = Phase.LIFTING

    def _apply(self, request: Request, kin: Kinematics) -> None:
        s = self.state
        if not isinstance(request, (SetParams, MovePalm)):  # a new motion: the last one's outcome is over
            s.reason, s.outcome = "", ""
        match request:
            case SetParams(params):
                self.params = params
            case Stop():
                s.phase = Phase.IDLE
            case Reach(target, then_grasp):
                s.reach_target, s.grasp_on_arrival = target, then_grasp
                s.palm_target = pin.SE3(self._approach, kin.palm_position())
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
            case Home():
                s.phase, s.palm_target = Phase.HOMING, None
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
        self._sampled = obs.tactile[0].stamp if obs.tactile else obs.stamp  # when the tactile sample was taken
        estimate = self._transition(kin, sensed, obs.stamp)
        if self.state.phase is Phase.ADJUSTING:
            if self.state.reflex.holding:
                sensed = self._held(kin, sensed)
            elif sensed.angle_gradients is None:  # adjusting from a phase read without gradients (a reach arriving in contact)
                sensed = self._read(sensed)
        targets = self._targets(kin, sensed)
        s, p = self.state, self.params
        info = StepInfo(s.phase, sensed.touch, sensed.c, sensed.n, sensed.angles, sensed.theta,
                        targets.linear, targets.angular, reason=s.reason, outcome=s.outcome,
                        palm_twist=targets.palm_twist)
        if estimate is not None:
            info.estimated_angles, info.stability_margin = estimate
        if targets.tasks is None:
            info.qp_status = "hold"
            return Command(obs.stamp, np.zeros(self.robot.nv)), info
        d = self.collision.distances(kin, self.collision_data, within=p.collision_activation, bound_far=True)
        res = self.qp.solve(kin, targets.tasks, d, p.horizon, p.safety_margin, p.velocity_scale, p.damping,
                            p.collision_activation)
        info.qp_status, info.qp_time_s, info.qp_iterations = res.status, res.solve_time_s, res.iterations
        info.qp_osqp = (res.osqp_set_up, res.osqp_prepare_s, res.osqp_solve_s)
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
        contacts.angles, G = kernels.antipodal_angles(contacts.c, contacts.n, self.robot.opposition, gradients)
        contacts.angle_gradients = G if gradients else None
        return contacts

    def _held(self, kin: Kinematics, sensed: Sensed) -> Sensed:
        """Adjusting through a debounced contact loss: each lost finger at its last contact
        direction on the tip (the point moves with the tip), so the field carries on from there."""
        local = np.where(sensed.touch[:, None], sensed.directions, self.state.contact_directions)
        touch, local, n, c = kernels.tip_contacts(local, self._touching, kin.R, kin.x, self.robot.tip_radii)
        return self._read(Sensed(touch, True, c, n, sensed.force, self._no_angles, None, self._no_angles, local))

    # Phase transitions ------------------------------------------------------------------------
    def _transition(self, kin: Kinematics, sensed: Sensed, now: float) -> tuple[np.ndarray, float] | None:
        """Reach arrival, the mode machine of Sec. III-A (closing ⇄ adjusting → stable ⇒ lift, a
        contact loss while adjusting debounced by ``contact_debounce_ms``, stable once it has held
        ``stable_dwell_ms``), the end of the lift, and the ends not asked for (a blocked reach, a
        close on nothing, a drop; see the module's docstring); several may follow one another in
        one step. Returns the averaged angles and the margin the decision used (None without them)."""
        s, p = self.state, self.params
        estimate = None
        if s.phase is Phase.REACHING:
            distance = math.dist(s.reach_target, kin.centre())
            shaped = np.abs(kin.q[self.robot.finger_joints] - self._home_fingers).max() < PRESHAPE_TOLERANCE
            if distance < REACH_TOLERANCE and shaped:
                if s.grasp_on_arrival:
                    self._start_grasp()
                else:
                    s.phase, s.palm_target = Phase.IDLE, kin.palm_pose()
            elif self._watch(now).distance_stalled(distance, now, PROGRESS_M, p.stall_s):
                self._end(REACH_BLOCKED, f"reach blocked at t = {now:.2f} s, {1000 * distance:.0f} mm short",
                          kin, Phase.IDLE, "no joint at a limit, no pair at the margin: out of the arm's reach")
        if s.phase is Phase.CLOSING and not sensed.every:
            progress = self._watch(now)
            if now - s.phase_since >= p.closing_budget_s - 1e-9:
                self._end(CLOSED_ON_NOTHING, f"closed on nothing at t = {now:.2f} s: no contact on "
                          f"{self._untouched_fingers(sensed)} within the closing budget{self._pressing(sensed)}",
                          None, Phase.RELEASING)
            elif progress.points_stalled(kin.x, now, PROGRESS_M, p.stall_s):
                self._end(CLOSED_ON_NOTHING, f"closed on nothing at t = {now:.2f} s: no contact on "
                          f"{self._untouched_fingers(sensed)}, the fingertips stopped{self._pressing(sensed)}",
                          kin, Phase.RELEASING)
        if s.phase in (Phase.CLOSING, Phase.ADJUSTING):
            # The stable test on the mean of the m angles φ_i (½(φ₁+φ₂) < threshold for two fingers,
            # f = φ₁ + φ₂ < 2·threshold as the paper writes it; a sum against twice the threshold
            # held three fingers to a mean of ⅔ of it).
            threshold = math.inf if p.method == "vanilla" else math.radians(p.stable_threshold_deg)
            m = self.robot.num_fingers
            f = math.fsum(sensed.angles.tolist()) / m if sensed.every else math.nan
            if p.stability_window_ms > 0 and p.method != "vanilla":  # vanilla lifts on contact, judging nothing
                estimate = self._averaged(sensed, self._sampled)
                if sensed.every:  # the decision's mean: the averaged mean's upper bound (inf until the average is warm)
                    f = math.fsum(estimate[0].tolist()) / m + estimate[1] if math.isfinite(estimate[1]) else math.inf
            dwell = 0.0 if p.method == "vanilla" else p.stable_dwell_ms / 1000.0  # vanilla lifts on contact
            s.reflex = s.reflex.update(sensed.touch, sensed.n, f, threshold, now, p.contact_debounce_ms / 1000.0, dwell)
            if s.reflex.mode is Phase.STABLE:
                self._start_lift(kin)
            else:
                s.phase = s.reflex.mode
        if s.phase is Phase.LIFTING and kin.palm_position()[2] - s.lift_start_z >= self.robot.spec.lift_height:
            s.phase = Phase.HOLDING
        if s.phase is Phase.LIFTING or s.phase is Phase.HOLDING:
            # A finger still pressing with half the grip force holds the object although its sensor
            # places no contact: the contact has left the valid sensing area (a small box lifted at
            # θ = 45°, the cap's edge, read as a drop with 4 N on both fingers, 10 cm up).
            felt = sensed.every or all((sensed.touch | (sensed.force >= 0.5 * p.grip_force)).tolist())
            if sensed.every:
                s.gripped = s.gripped or math.fsum(sensed.force.tolist()) >= 0.5 * p.grip_force * self.robot.num_fingers
            if felt or self._sides_touch(sensed):  # on three or more fingers, a finger off with its side on: held
                s.lost_since = math.nan
            elif s.gripped:
                s.lost_since = s.lost_since if math.isfinite(s.lost_since) else now
                if now - s.lost_since >= p.contact_debounce_ms / 1000.0 - 1e-9:
                    self._end(DROPPED, f"lost the object at t = {s.lost_since:.2f} s "
                              f"(no contact on {self._untouched_fingers(sensed)})", None, Phase.DROPPED)
            self._watch(now)  # since when this phase has lasted (phase_since)
            if not s.gripped and now - s.phase_since >= p.closing_budget_s - 1e-9:
                self._end(DROPPED, f"no grip at t = {now:.2f} s: the sensed force stayed under half the grip "
                          f"force within the closing budget", None, Phase.DROPPED)
        if s.phase is Phase.RELEASING:
            gap = float(np.max(np.abs(kin.q[self.robot.finger_joints] - self._home_fingers)))
            if gap < OPEN_TOLERANCE:
                s.phase = Phase.IDLE
            elif self._watch(now).distance_stalled(gap, now, PROGRESS_RAD, p.stall_s):
                self._end(OPEN_BLOCKED, f"the fingers stopped opening at t = {now:.2f} s, "
                          f"{gap:.2f} rad from the home posture", kin, Phase.IDLE)
        if s.phase is Phase.HOMING:
            gap = float(np.max(np.abs(kin.q - self._home)))
            if gap < HOME_TOLERANCE:
                s.phase = Phase.IDLE
            elif self._watch(now).distance_stalled(gap, now, PROGRESS_RAD, p.stall_s):
                self._end(HOME_BLOCKED, f"home blocked at t = {now:.2f} s, {gap:.2f} rad away", kin, Phase.IDLE)
        if s.watched is not s.phase:  # a phase left: its motion is watched afresh when it comes back
            s.watched = None
        return estimate

    def _averaged(self, sensed: Sensed, now: float) -> tuple[np.ndarray, float]:
        """The stability decision's view of the tactile sample taken at ``now`` (a sample held
        from the tick before is not averaged again; grasp.estimate): the angles φ̄_j averaged
        over the window τ, or de-biased, φ̂_j = √(mean φ_j² − B_j) (``stability_estimate``), NaN
        unless every finger touches, and the margin on the mean angle, t σ_f̄ / m or the de-biased
        estimate's (NaN until the average is warm)."""
        p, s, m = self.params, self.state, self.robot.num_fingers
        tau = p.stability_window_ms / 1000.0
        debiased = p.stability_estimate == "debiased"
        u = deviations(sensed.c, sensed.n, self.robot.opposition) if debiased and sensed.every else None
        s.average = s.average.update(sensed.angles, now, tau, p.contact_debounce_ms / 1000.0, u)
        if not sensed.every:
            return self._no_angles, math.nan
        if debiased and s.average.squares is None:  # switched to de-biased mid-grasp: its averages start now
            s.average = AngleAverage.empty(m).update(sensed.angles, now, tau, deviations=u)
        if not s.average.warm(now, tau):
            return s.average.angles, math.nan
        if debiased:
            angles, margin = s.average.debiased(p.stability_confidence)
            return angles, margin / m
        return s.average.angles, s.average.bound(p.stability_confidence) / m

    def _watch(self, now: float) -> Progress:
        """The stall test of the current phase's motion, restarted when the phase has changed."""
        s = self.state
        if s.watched is not s.phase:
            s.watched, s.phase_since = s.phase, now
            s.progress.restart(now)
        return s.progress

    def _end(self, outcome: str, message: str, kin: Kinematics | None, then: Phase, unbound: str = "") -> None:
        """A motion ended not as asked: say how (naming what binds, given ``kin``, or ``unbound``
        when nothing does), go to ``then``."""
        s = self.state
        binding = (self.binding(kin) or unbound) if kin is not None else ""
        s.outcome, s.reason = outcome, f"{message}: {binding}" if binding else message
        s.phase, s.palm_target = then, None

    def _sides_touch(self, sensed: Sensed) -> bool:
        """Both sides of a hand of more than two fingers keep a finger in sensed contact (the
        object is still held between them; with two fingers, each finger is a side)."""
        if self.robot.num_fingers == 2:
            return False
        touching = {g for g, t in zip(self.robot.finger_groups, sensed.touch.tolist()) if t}
        return len(touching) == 2

    def _pressing(self, sensed: Sensed) -> str:
        """", finger 1 pressing 10.3 N with no contact placed (outside its sensing area)" for the
        fingers without a sensed contact that press with half the grip force or more: a closing
        line at an object's edge (a reach target 2.7 cm off a box turned 8°) pressed a fingertip's
        side 10 N against the box for the whole budget, and "no contact" alone said nothing of it."""
        half = 0.5 * self.params.grip_force
        pressing = [f"finger {i + 1} pressing {f:.1f} N" for i, (t, f) in
                    enumerate(zip(sensed.touch.tolist(), sensed.force.tolist())) if not t and f >= half]
        return f", {' and '.join(pressing)} with no contact placed (outside its sensing area)" if pressing else ""

    @staticmethod
    def _untouched_fingers(sensed: Sensed) -> str:
        """"finger 2", "fingers 1 and 2", "fingers 1, 2 and 3": those without sensed contact."""
        ids = [str(i + 1) for i, t in enumerate(sensed.touch.tolist()) if not t]
        return f"finger {ids[0]}" if len(ids) == 1 else f"fingers {', '.join(ids[:-1])} and {ids[-1]}"

    def binding(self, kin: Kinematics) -> str:
        """What holds the robot at the configuration of ``kin``: the joints within AT_LIMIT_RAD of
        a limit, the collision pairs within AT_MARGIN_M of the safety margin ("" if none)."""
        r, q = self.robot, kin.q
        out = [f"{r.joint_names[j]} at its {'upper' if q[j] > 0.5 * (r.q_min[j] + r.q_max[j]) else 'lower'} limit"
               for j in range(r.nv)
               if q[j] - r.q_min[j] < AT_LIMIT_RAD or r.q_max[j] - q[j] < AT_LIMIT_RAD]
        d = self.collision.distances(kin, self._diagnosis, within=self.params.collision_activation)
        names = self.collision.pair_names
        out += [f"{names[k][0]}–{names[k][1]} {1000 * d.values[k]:.0f} mm apart"
                for k in d.near.tolist() if d.values[k] < self.params.safety_margin + AT_MARGIN_M]
        return "; ".join(out)

    # Task builders, one per phase ---------------------------------------------------------------
    def _targets(self, kin: Kinematics, sensed: Sensed) -> Targets:
        zero = self._zero
        phase = self.state.phase
        if phase is Phase.FAULT or phase is Phase.DROPPED:  # stopped: the fingers hold where they are
            return Targets(None, zero, zero)
        if phase is Phase.IDLE:
            return Targets(self._idle_tasks(kin), zero, zero)
        if phase is Phase.REACHING:
            tasks = self._reach_tasks(kin)
            return Targets(tasks, zero, zero, tasks[0].target)
        if phase is Phase.HOMING:
            return Targets([self._joint_task(self._identity, self._home - kin.q)], zero, zero)
        if phase is Phase.RELEASING:
            opening = self._joint_task(self.robot.finger_selection, self._home_fingers - kin.q[self.robot.finger_joints])
            return Targets([VelocityTask(kin.palm_jacobian(), self._palm_still), opening], zero, zero)
        if phase is Phase.ADJUSTING:
            return self._adjusting(kin, sensed)
        if phase is Phase.CLOSING:
            linear = closing_field(kin.x, self.params.closing_speed, self.state.reflex.retained_normals,  # eq. 2, 3
                                   kin.centre())
        elif phase in (Phase.LIFTING, Phase.HOLDING):
            linear = self._lift_velocities(sensed.force)
        else:
            raise AssertionError(phase)
        return Targets(fingertip_tasks(kin, linear), linear, zero)

    def _idle_tasks(self, kin: Kinematics) -> list[VelocityTask] | None:
        """Hold still, or follow the pre-closure pose the user set."""
        s = self.state
        if s.palm_target is None:
            return None
        return [frame_pose_task(kin.palm_jacobian(), kin.palm_pose(), s.palm_target, self.params.reach_gain)]

    def _joint_task(self, selection: np.ndarray, error: np.ndarray) -> VelocityTask:
        """The selected joints toward a posture: q̇ = gain · error, at most JOINT_SPEED a joint."""
        rate = self.params.reach_gain * error
        fastest = float(np.max(np.abs(rate))) if rate.size else 0.0
        return VelocityTask(selection, rate * (JOINT_SPEED / fastest) if fastest > JOINT_SPEED else rate)

    def _reach_tasks(self, kin: Kinematics) -> list[VelocityTask]:
        """eq. 13, ẋ_c = x* − x_c, carried by the palm with the palm's orientation kept (the palm
        target moves with the centre's error), while the fingers return to the scene's home
        posture (held still once within ``SHAPE_HELD`` of it): the pre-closure shape that the
        reach to the centre assumes (Sec. IV-C), which it arrives in. Fingers held where a release
        left them, opened wide, put the centre at the palm, and a reach to an object's centre then
        drove the palm into the object."""
        s, gain = self.state, self.params.reach_gain
        turn = pin.log3(s.palm_target.rotation @ kin.palm_rotation().T)
        twist = bounded_twist(gain * (s.reach_target - kin.centre()), gain * turn, REACH_SPEED, 1.0)
        shape = self._home_fingers - kin.q[self.robot.finger_joints]
        fingers = self._fingers_still if np.abs(shape).max() < SHAPE_HELD else \
            VelocityTask(self.robot.finger_selection, gain * shape)
        return [VelocityTask(kin.palm_jacobian(), twist), fingers]

    def _adjusting(self, kin: Kinematics, sensed: Sensed) -> Targets:
        """CFGD (eq. 11) or PGD (eq. 4) in the tangent planes with the normal term V_n (eq. 14),
        regulated on each tip's sensed normal force (:func:`force_regulated_normal_speeds`), and
        the sensing-cap rotation (eq. 5) on the fingers past δ (α_i = 1)."""
        p = self.params
        normal_speeds = force_regulated_normal_speeds(sensed.force, p.normal_speed, p.normal_force_gain, p.adjust_force)
        linear = kernels.adjustment_velocities(sensed.angle_gradients, sensed.n, p.adjust_speed, normal_speeds,
                                               self.robot.cross_mask if p.method == "cfgd" else self.robot.all_fingers)  # n unit by construction (_tactile)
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
        the object sideways (0.05 mm/s on the box).

        A finger under half the grip force also presses in on its own, at up to V_c (one squeeze
        on the mean alone let a yawed box's grip settle at 1.0 N against 6.2 N, the weaker finger
        at the sensor's force floor: its contact came and went, and the grasp read as dropped).

        The lift waits for the grip that the squeeze regulates, the fingers' mean force: its
        speed ramps from 0 at half the grip force to the full speed at GRIP_READY of it (lifting
        at once from a contact just past the sensor's force floor let the grip sag under it for
        60 ms, below the floor)."""
        p, s = self.params, self.state
        forces = force.tolist()  # m numbers, every lifting and holding tick: plain floats
        touched = [f for f, row in zip(forces, s.squeeze.tolist()) if any(row)]
        mean = math.fsum(touched) / len(touched) if touched else 0.0
        gain = min(max((p.grip_force - mean) * (p.closing_speed / p.grip_force), -p.closing_speed), p.closing_speed)
        rate = 2.0 * p.closing_speed / p.grip_force
        weak = [min(max((0.5 * p.grip_force - f) * rate, 0.0), p.closing_speed) for f in forces]
        v = np.array([gain + w for w in weak])[:, None] * s.squeeze
        if s.phase is Phase.LIFTING:
            ready = (mean / p.grip_force - 0.5) / (GRIP_READY - 0.5)
            v[:, 2] += self.robot.spec.lift_speed * min(max(ready, 0.0), 1.0)
        return v
