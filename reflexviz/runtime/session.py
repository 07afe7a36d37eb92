"""A live session: one backend, one controller and a recorder, ticked by one :class:`Loop`
on the session's own control thread (its :class:`~reflexviz.runtime.runner.Runner`) at the
tactile rate. On a robot, ``reflexviz hw`` runs the session in a control process of its own
(:mod:`reflexviz.runtime.control_process`), behind the same interface.

Who owns what: the session owns the request queue, the loop and the episode log; the
backend owns its physics (a simulation) or its safety (a robot link); the controller owns
the control state. Views (the web app, a scenario script) never touch the backend or the
controller: they call the request methods below — validated on the caller's thread, queued,
and applied in order inside the next tick — and read :attr:`Session.frame`, an immutable
snapshot replaced once per tick by the tick alone (one writer; a pause shows in it at once, read
through). Several views may watch one session. The safety actions (arm, disarm, e-stop) take a
fast path: applied at once on the caller's thread (an e-stop's zero command is out before it
returns), journalled, and followed by a queued Stop for the controller.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from functools import cached_property
from typing import Protocol
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from reflexviz._pacing import Deadline, OnSample
from reflexviz.backends.base import Backend, ObjectPose, Safety, SafetyStatus
from reflexviz.backends.lcm_bridge import HardwareBackend
from reflexviz.backends.mujoco_sim import MujocoSim, default_pose
from reflexviz.backends.objects import DEFAULT_OBJECT, ObjectSpec, parse_object, random_object
from reflexviz.backends.truth import ContactTruth
from reflexviz.config import BridgeSettings, ControllerParams, SensorParams, validated, with_value
from reflexviz.control.controller import ReflexController, StepInfo
from reflexviz.control.requests import Grasp, Home, Lift, MovePalm, Reach, Release, Request, SetParams, Stop
from reflexviz.grasp import Phase
from reflexviz.log import header, outcome_event, tick_record
from reflexviz.robot import CollisionModel, RobotModel, load_scene
from reflexviz.robot.model import Kinematics
from reflexviz.robot.workspace import ReachBound
from reflexviz.runtime.history import History
from reflexviz.runtime.loop import Loop, Tick
from reflexviz.runtime.recorder import Recorder
from reflexviz.runtime.request_queue import RequestQueue
from reflexviz.runtime.runner import Runner
from reflexviz.runtime.truth import TruthObserver

MOTION = (Grasp, Reach, Lift, Release, Home, MovePalm)  # refused unless a robot link allows motion


@dataclass(frozen=True)
class Frame:
    """Everything a view shows, taken at the end of one control tick."""

    tick: int
    time: float
    phase: Phase
    info: StepInfo | None
    robot: RobotModel
    q: np.ndarray
    body_xpos: np.ndarray  # (nbody, 3) MuJoCo body positions
    body_xquat: np.ndarray  # (nbody, 4) wxyz
    palm_target: pin.SE3 | None  # the pre-closure pose the arm is moving to, if any
    object_position: np.ndarray  # NaN where the backend cannot know it (hardware)
    probabilities: np.ndarray
    forces: np.ndarray
    paused: bool
    control_rate_hz: float
    realtime_factor: float
    qp_time_us: float
    episode: int
    model: mujoco.MjModel  # the model shown (replaced when the simulated object changes)
    safety: SafetyStatus | None = None  # a robot link's state, ages and counts (None in simulation)
    message: str = ""
    truth: ContactTruth | None = None  # the simulator's true contacts at the tick's observation (None on hardware)

    # The robot's frames at q, evaluated by the first view that reads them, on its own thread and
    # in a data of its own: the control thread never computes what only a view needs.
    @cached_property
    def _kinematics(self) -> Kinematics:
        return self.robot.kinematics(self.q, self.robot.create_data())

    @property
    def palm(self) -> pin.SE3:
        return self._kinematics.palm_pose()

    @property
    def tip_x(self) -> np.ndarray:
        """(m, 3) fingertip centres."""
        return self._kinematics.x

    @property
    def tip_R(self) -> np.ndarray:
        """(m, 3, 3) fingertip frames."""
        return self._kinematics.R


class _Action:
    """A session-level request (the backend's physics, the log, a reset), run on the control
    thread; it may answer with a controller request, which takes its place in the order."""

    def __init__(self, what: str, run: Callable[[], Request | None], resets: bool = False):
        self.what, self.run, self.resets = what, run, resets


class FrameSource(Protocol):
    """What the app and its timeline read and ask: the latest :class:`Frame` (replaced by one
    writer: a live session's tick, or a control process's channel), the plot history, the
    parameters in force and the requests. A :class:`Session` (a simulation's loop on a thread of
    the app's process) and a :class:`~reflexviz.runtime.control_process.ControlProcess` (a
    robot's loop in a process of its own) are both one: the app does not care which it has."""

    robot: RobotModel
    history: History  # what the plots read: ``recorded`` and ``series()``

    @property
    def frame(self) -> Frame: ...

    @property
    def params(self) -> ControllerParams: ...

    @property
    def sensor(self) -> SensorParams: ...

    @property
    def safety(self) -> Safety | None: ...

    @property
    def simulation(self): ...

    @property
    def logs(self) -> list[Path]: ...

    @property
    def recording(self) -> Path | None: ...

    @property
    def scheduling(self) -> str: ...

    def grasp(self) -> int: ...
    def reach(self, offset: np.ndarray | None = None, then_grasp: bool = True, target: np.ndarray | None = None) -> int: ...
    def lift(self) -> int: ...
    def release(self) -> int: ...
    def home(self) -> int: ...
    def stop(self) -> int: ...
    def reset(self) -> int: ...
    def move_palm(self, target: pin.SE3) -> int: ...
    def set_params(self, params: ControllerParams) -> int: ...
    def set_param(self, name: str, value: object) -> ControllerParams: ...
    def set_paused(self, paused: bool) -> None: ...
    def step_once(self) -> None: ...
    def arm(self) -> int: ...
    def disarm(self) -> int: ...
    def estop(self) -> int: ...
    def start(self) -> None: ...
    def close(self) -> None: ...


class Session:
    """A backend and the reflexive controller, run in real time on the session's own thread."""

    def __init__(self, backend: Backend, robot: RobotModel, collision: CollisionModel | None = None,
                 params: ControllerParams = ControllerParams(), seed: int = 0, record_dir: Path | None = Path("out/app"),
                 sensor: SensorParams | None = None, priority: int = 0):
        self.backend, self.robot = backend, robot
        self.collision = collision or CollisionModel(robot)
        self.params = validated(params)
        self.seed = seed
        self._robot_sensor = sensor  # a real robot's sensor is not emulated: only its rate matters
        self._sensor_asked: SensorParams | None = None  # the emulated sensor's parameters asked last
        self.requests: RequestQueue[Request | _Action] = RequestQueue()
        self._params_lock = threading.RLock()  # one read-modify-write of params at a time
        safety = backend.safety
        # A robot's sensor paces the loop (each tick on a fresh sample, at most a twentieth of a period late);
        # a simulation runs at real time, dropping a backlog rather than running fast.
        self.pace = Deadline(max_lag=0.1) if safety is None else \
            OnSample(safety.wait_for_sample, clock=safety.clock)
        """The control thread's pacing (``Deadline.dropped``: periods dropped with a backlog; a
        robot's ticks that began without a new sample are counted by its backend's ``observe``)."""
        self.runner = Runner(self.tick, backend.control_period, self.pace, self._tick_failed,
                             priority if backend.realtime else 0)
        self.recorder = Recorder(record_dir)
        self._message = ""
        self._listeners: list[Callable[[Frame], None]] = []
        self._rate: deque = deque(maxlen=200)
        self._restart()
        self._frame = self._snapshot(None)

    # Construction -------------------------------------------------------------------------------
    @staticmethod
    def simulated(scene: Path | str | None = None, object_spec: str = "box:0.05x0.07x0.10",
                  params: ControllerParams = ControllerParams(), sensor: SensorParams = SensorParams(), seed: int = 0,
                  record_dir: Path | None = Path("out/app"), yaw: float = 0.0) -> "Session":
        """The built-in MuJoCo simulation of the scene with an object."""
        robot = RobotModel(load_scene(scene))
        obj = parse_object(object_spec)
        backend = MujocoSim(robot.spec, robot, obj, validated(sensor), seed, default_pose(robot.spec, obj, yaw))
        return Session(backend, robot, params=params, seed=seed, record_dir=record_dir)

    @staticmethod
    def on_robot(scene: Path | str | None = None, bridge: BridgeSettings = BridgeSettings(),
                 params: ControllerParams = ControllerParams(), sensor: SensorParams = SensorParams(),
                 record_dir: Path | None = Path("out/app")) -> "Session":
        """Whatever robot answers on the LCM channels of ``bridge``."""
        robot = RobotModel(load_scene(scene))
        backend = HardwareBackend(robot.spec, robot, validated(bridge), validated(sensor).rate_hz)
        return Session(backend, robot, params=params, record_dir=record_dir, sensor=sensor, priority=bridge.priority)

    # What the backend can do ----------------------------------------------------------------------
    @property
    def simulation(self):
        return self.backend.simulation

    @property
    def safety(self) -> Safety | None:
        return self.backend.safety

    @property
    def sensor(self) -> SensorParams:
        sim = self.simulation
        return sim.sensor.params if sim is not None else (self._robot_sensor or SensorParams())

    @property
    def object(self) -> ObjectSpec | None:
        sim = self.simulation
        return sim.object if sim is not None else None

    @property
    def object_spec(self) -> str:
        obj = self.object
        return "" if obj is None else obj.spec

    # Construction and reset (control thread, or before it starts) --------------------------
    def _restart(self, why: str = "object changed") -> None:
        """A new controller and loop on the backend as it is now (ending the recording, saying ``why``)."""
        self.controller = ReflexController(self.robot, self.collision, self.params)
        sim = self.simulation
        self.truth = TruthObserver(sim) if sim is not None else None
        observers = [*([self.truth] if self.truth else []), *([self._tell_robot] if self.safety else []),
                     self._record, self._show]  # the truth is read before the recorder and the views
        self.loop = Loop(self.backend, self.controller, observers)
        self.history = History()
        self._last_obs = None
        self._outcome = ""  # the controller's outcome told last
        self._close_log(why)

    def _reset(self) -> None:
        self._close_log("reset")  # at the time it came, before the clock restarts
        self.backend.reset()
        self._restart()

    @property
    def recording(self) -> Path | None:
        """The episode log being written, if any: recorded, or its last records not yet on disk
        (its path is in :attr:`logs` from the start; a log no longer named here is whole)."""
        return self.recorder.writing

    @property
    def logs(self) -> list[Path]:
        """Every episode log this session has written, oldest first."""
        return self.recorder.logs

    def flush_logs(self, timeout_s: float = 5.0) -> bool:
        """Wait until every record given to the logs so far is on disk (they are written on a
        thread of their own); False if that took over ``timeout_s``. For a reader of a log that
        has just ended (:attr:`recording` tells when it has)."""
        return self.recorder.flush(timeout_s)

    def _close_log(self, reason: str) -> None:
        self.recorder.close(reason, self.backend.time)

    def _begin_episode(self, request: str, offset: np.ndarray | None = None) -> None:
        """A grasp episode starts from a fresh controller (no warm start or state from before it;
        requests queued before it in this tick still reach it, in order, and their effect is
        superseded by the grasp), and is recorded with the simulation's snapshot, so that it
        can be run again exactly."""
        self.controller = ReflexController(self.robot, self.collision, self.params)
        self.loop.controller = self.controller
        self._open_log(request, offset)

    def _open_log(self, request: str, offset: np.ndarray | None = None) -> None:
        sim = self.simulation
        pose = sim.start_pose if sim is not None else None
        self.recorder.open(header(
            source="app", backend="sim" if sim is not None else "lcm", scene=self.robot.spec,
            object_spec=self.object_spec, obj=self.object, method=self.params.method, seed=self.seed,
            yaw_deg=math.degrees(pose.yaw) if pose else 0.0, offset=None if offset is None else tuple(offset),
            params=self.params, sensor=self.sensor, object_start=sim.object_position() if sim else None,
            q_start=self.frame.q, request=request,
            sim_state=sim.snapshot() if sim is not None and self.recorder.folder is not None else None),
            self.backend.time)

    # Requests (any thread): validated now, applied in order inside the next tick; each returns
    # its number in the queue, which the journal of applied requests names ------------------------
    def _put(self, item: Request | _Action) -> int:
        return self.requests.put(item)

    @property
    def journal(self):
        """The requests applied lately, in the order applied (:class:`~reflexviz.runtime.request_queue.Applied`)."""
        return self.requests.journal

    def _act(self, what: str, run: Callable[[], Request | None], resets: bool = False) -> int:
        return self._put(_Action(what, run, resets))

    def _motion_refusal(self) -> str | None:
        """Why motion is not allowed now, and what to do: never in simulation; on a robot unless
        armed, with the link up."""
        return None if self.safety is None else self.safety.status().refusal()

    def _refuse_motion(self) -> None:
        refusal = self._motion_refusal()
        if refusal is not None:
            raise ValueError(refusal)

    def grasp(self) -> int:
        """Reflexive grasp from the current pose: close → adjust → stable → lift."""
        self._refuse_motion()

        def begin() -> None:
            self._refuse_motion()  # still allowed when the tick takes it
            self._begin_episode("grasp")
        self._act("new episode", begin)
        return self._put(Grasp())

    @cached_property
    def reach_bound(self) -> ReachBound:
        """Where a reach may be sent: above the table top, within the arm's reach."""
        return ReachBound.of(self.robot)

    def check_reach_target(self, target: np.ndarray) -> np.ndarray:
        """``target`` as 3 floats, or a ValueError naming the limit it breaks (not finite, below
        the table top, out of the arm's reach)."""
        refusal = self.reach_bound.refusal(target)
        if refusal is not None:
            raise ValueError(refusal)
        return np.array(target, dtype=float)

    @property
    def object_place(self) -> np.ndarray:
        """The scene's object place with the default box standing there: its centre, where a
        robot's reach target starts (a robot cannot see the object)."""
        return default_pose(self.robot.spec, parse_object(DEFAULT_OBJECT)).position

    def reach(self, offset: np.ndarray | None = None, then_grasp: bool = True, target: np.ndarray | None = None) -> int:
        """Reach the fingertip centre to ``target``, or to the object plus a perception error
        (simulation only: a robot does not know where the object is), Sec. IV-C. A target out
        of :attr:`reach_bound` is refused (ValueError), and nothing moves."""
        self._refuse_motion()
        offset = np.zeros(3) if offset is None else np.asarray(offset, dtype=float)
        if offset.shape != (3,) or not np.all(np.isfinite(offset)):
            raise ValueError(f"offset must be 3 finite numbers, got {offset!r}")
        if target is None and self.simulation is None:
            raise ValueError("on a robot the object's position is unknown: give a target, or move the pre-closure pose")
        fixed = None if target is None else self.check_reach_target(Reach(target).target + offset)

        def act() -> Reach:
            self._refuse_motion()
            goal = self.check_reach_target(self.simulation.object_position() + offset) if fixed is None else fixed.copy()
            goal[2] = max(goal[2], self.robot.spec.table_height + 0.03)  # keep the fingertips off the table
            if then_grasp:
                self._begin_episode("reach", offset)
            return Reach(goal, then_grasp)
        return self._act("reach", act)

    def lift(self) -> int:
        self._refuse_motion()
        return self._put(Lift())

    def release(self) -> int:
        self._refuse_motion()
        return self._put(Release())

    def home(self) -> int:
        """Arm and hand back to the scene's home pose through the QP (its limits and collision
        rows), then idle; a home that stops short says what binds."""
        self._refuse_motion()
        return self._put(Home())

    def stop(self) -> int:
        return self._put(Stop())

    def reset(self) -> int:
        """Robot home, object back to its set pose, controller idle (rate changes apply here)."""
        return self._act("reset", self._reset, resets=True)

    def set_paused(self, paused: bool) -> None:
        """Hold (or resume) the control loop; the frame says so at once."""
        self.runner.paused = paused

    @property
    def paused(self) -> bool:
        return self.runner.paused

    def step_once(self) -> None:
        """One control tick while paused."""
        self.runner.step_once()

    @property
    def scheduling(self) -> str:
        """What the control thread got (SCHED_FIFO, a nice value, or normal scheduling)."""
        return self.runner.scheduling

    @property
    def frame(self) -> Frame:
        """The latest tick's snapshot, as paused or running as the loop is now (the tick is its
        one writer; a pause asked since it was taken is read through, so a view shows it at once)."""
        frame = self._frame
        if frame.paused != self.runner.paused:
            rates = dict(control_rate_hz=0.0, realtime_factor=0.0) if self.runner.paused else {}
            return replace(frame, paused=self.runner.paused, **rates)
        return frame

    def set_params(self, params: ControllerParams) -> int:
        """New controller parameters (``params`` is what was asked last; the controller takes it at its next tick)."""
        params = validated(params)
        with self._params_lock:
            self.params = params
            seq = self._put(SetParams(params))

            def note() -> None:
                self.recorder.note({"t": self.backend.time, "params": asdict(params)})
            self._act("log params", note)
        return seq

    def set_param(self, name: str, value: object) -> ControllerParams:
        """One controller parameter, validated now (raises ValueError out of range)."""
        with self._params_lock:  # two GUI threads must not both start from the same params
            params = with_value(self.params, name, value)
            self.set_params(params)
        return params

    def set_sensor_param(self, name: str, value: object) -> SensorParams:
        """One emulated-sensor parameter; the rate applies at the next reset, the rest at the next tick."""
        sim = self._simulation_only("the sensor")
        with self._params_lock:
            sensor = with_value(self._sensor_asked or self.sensor, name, value)
            self._sensor_asked = sensor

            def act() -> None:
                sim.set_sensor(sensor)
                self.recorder.note({"t": self.backend.time, "sensor": asdict(sensor)})
            self._act(f"sensor {name}", act)
        return sensor

    def move_palm(self, target: pin.SE3) -> int:
        """The pre-closure pose: the arm follows through the QP's pose task when idle."""
        self._refuse_motion()
        return self._put(MovePalm(target))

    def set_object(self, position: np.ndarray, yaw: float = 0.0) -> int:
        """Teleport the object when the controller is idle; during a grasp pull it with a spring."""
        sim = self._simulation_only("the object")
        position = np.asarray(position, dtype=float)
        if position.shape != (3,) or not np.all(np.isfinite(position)) or not math.isfinite(yaw):
            raise ValueError("object position must be 3 finite numbers and yaw finite")

        def act() -> None:
            if self.controller.state.phase in (Phase.IDLE, Phase.REACHING):
                resting = default_pose(sim.scene, sim.object).position[2]  # a teleport never sinks it into the table
                sim.place_object(ObjectPose(np.array([*position[:2], max(position[2], resting)]), float(yaw)))
            else:
                sim.pull_object(position.copy())
        return self._act("move object", act)

    def release_object(self) -> None:
        """Stop pulling the object (the drag ended)."""
        sim = self._simulation_only("the object")
        self._act("let go of the object", lambda: sim.pull_object(None))

    def set_object_spec(self, spec: str) -> None:
        """Another object (validated now); rebuilds the simulation."""
        sim = self._simulation_only("the object")
        obj = parse_object(spec)

        def act() -> None:
            xy, yaw = sim.start_pose.position[:2], sim.start_pose.yaw
            sim.set_object(obj, ObjectPose(np.array([*xy, sim.scene.table_height + obj.half_height()]), yaw))
            self._restart()
        self._act(f"object {spec}", act, resets=True)

    def randomise(self, rng: np.random.Generator) -> str:
        """A random object of the study's shapes and a random pose near the default place."""
        sim = self._simulation_only("the object")
        obj = random_object(rng)
        pose = default_pose(sim.scene, obj, rng.uniform(-math.pi / 5, math.pi / 5))
        pose.position[:2] += rng.uniform(-0.02, 0.02, 2)

        def act() -> None:
            sim.set_object(obj, pose)
            self._restart()
        self._act(f"object {obj.spec}", act, resets=True)
        return obj.spec

    def _simulation_only(self, what: str):
        sim = self.simulation
        if sim is None:
            raise ValueError(f"{what} cannot be moved or changed on a real robot")
        return sim

    # Safety (a robot link) ---------------------------------------------------------------------
    def _safety_action(self, what: str, act: Callable[[], None] | None) -> int:
        """The fast path: ``act`` now, on the caller's thread, journalled under its queue number;
        then a Stop queued for the controller (from fault to idle; a grasp does not carry on unseen)."""
        seq = self.requests.number()
        try:
            if act is not None:
                act()
        except ValueError as e:
            self.requests.applied(seq, self.loop.ticks, what, str(e))
            raise
        self.requests.applied(seq, self.loop.ticks, what)
        self._put(Stop())
        return seq

    def arm(self) -> int:
        """Allow motion commands; clears a fault or an e-stop (raises ValueError while the link is lost)."""
        if self.safety is None:
            return 0
        return self._safety_action("arm", self.safety.arm)

    def disarm(self) -> int:
        """No more motion commands; the controller stops (a grasp does not carry on unseen)."""
        if self.safety is None:
            return 0
        return self._safety_action("disarm", self.safety.disarm)

    def estop(self) -> int:
        """Immediately: zero velocity published (before this returns) and held every period,
        whatever the loop does; disarmed; the controller stops."""
        return self._safety_action("e-stop", self.safety.estop if self.safety is not None else None)

    def on_frame(self, callback: Callable[[Frame], None]) -> None:
        """Called from the control thread after every tick (keep it short)."""
        self._listeners.append(callback)

    # The control tick ----------------------------------------------------------------------------
    def _drain(self) -> list[Request]:
        """Run the queued session actions and collect the controller's requests, in queue order;
        a reset or object change makes a new controller, so requests before it are moot."""
        requests: list[Request] = []
        tick = self.loop.ticks
        while (taken := self.requests.take()) is not None:
            seq, item = taken
            self._message = ""
            if isinstance(item, _Action):
                if item.resets:
                    requests.clear()
                try:
                    answer = item.run()
                    self.requests.applied(seq, tick, item.what)
                except ValueError as e:  # a request that became invalid is reported, not fatal
                    self._message = str(e)
                    self.requests.applied(seq, tick, item.what, str(e))
                    answer = None
                if answer is not None:
                    requests.append(answer)
            elif isinstance(item, MOTION) and (refusal := self._motion_refusal()) is not None:
                self._message = refusal  # the state changed since it was asked
                self.requests.applied(seq, tick, type(item).__name__, refusal)
            else:
                requests.append(item)
                self.requests.applied(seq, tick, type(item).__name__)
        return requests

    def tick(self) -> Frame:
        """One control period: requests, the watchdog, then the loop's observe → step → apply → record → advance."""
        requests = self._drain()
        if self.safety is not None:
            self._check_link(self.safety)
        tick = self.loop.tick(requests)
        frame = self._snapshot(tick.info, tick.index + 1)  # after the physics step: what a view shows
        self._frame = frame
        for cb in list(self._listeners):
            cb(frame)
        return frame

    def _tell_robot(self, tick: Tick) -> None:
        """The loop's first observer on a robot: this period's status on the STATUS channel."""
        info, state = tick.info, self.controller.state
        if info is not None:
            self.safety.publish_status(info.phase.value, info.reason, info.mean_angle, info.outcome)
        else:  # a held tick: the controller did not step
            self.safety.publish_status(state.phase.value, state.reason, math.nan, state.outcome)

    def _record(self, tick: Tick) -> None:
        """The episode recorder, as the loop's observer: an outcome told once, each stepped tick logged."""
        obs, info, state = tick.observation, tick.info, self.controller.state
        if state.outcome != self._outcome:  # a motion ended not as asked: told once, in the log and the view
            self._outcome = state.outcome
            if state.outcome:
                self.recorder.note(outcome_event(self.backend.time, state.outcome, state.reason))
        if obs is not None and self.recorder.path is not None:
            sim = self.simulation
            self.recorder.tick(tick_record(obs, tick.command, info,
                                           sim.object_position() if sim else np.full(3, np.nan),
                                           sim.object_quat() if sim else np.full(4, np.nan),
                                           self.truth.latest if self.truth is not None else None),
                               info.phase, obs.stamp, self.backend.control_period, info.outcome)

    def _show(self, tick: Tick) -> None:
        """The views' observer: the last observation, a bad one's message, the plot history."""
        obs, info = tick.observation, tick.info
        if obs is not None:
            self._last_obs = obs
            if info.phase is Phase.FAULT and info.reason.startswith("bad observation"):
                self._message = info.reason
            truth = self.truth.latest if self.truth is not None else None
            self.history.record(obs.stamp, info, self.controller.params, tick.command.qdot, truth)

    def _check_link(self, safety: Safety) -> None:
        """The watchdog: a link lost while armed faults the backend and the controller, once (until a re-arm)."""
        reason = safety.check_watchdog()
        if reason is not None:
            self.controller.fault(f"watchdog: {reason}")

    def _snapshot(self, info: StepInfo | None, tick: int = 0) -> Frame:
        b, r = self.backend, self.robot
        shown = b.display()  # the pose after this tick's physics (the controller saw the one before)
        now = time.perf_counter()
        if self._rate and now - self._rate[-1][0] > 0.25:  # the loop was paused or held: the rate starts again
            self._rate.clear()
        self._rate.append((now, b.time))
        if len(self._rate) > 1:
            (w0, s0), (w1, s1) = self._rate[0], self._rate[-1]
            rate = (len(self._rate) - 1) / max(w1 - w0, 1e-9)
            rtf = (s1 - s0) / max(w1 - w0, 1e-9)
        else:
            rate = rtf = 0.0
        tactile = self._last_obs.tactile if self._last_obs is not None else ()
        sim, safety = self.simulation, self.safety
        state = self.controller.state
        return Frame(
            tick=tick, time=b.time, phase=state.phase, info=info,
            robot=r, q=shown.q, body_xpos=shown.body_xpos, body_xquat=shown.body_xquat,
            palm_target=pin.SE3(state.palm_target) if state.palm_target is not None else None,
            object_position=sim.object_position() if sim is not None else np.full(3, np.nan),
            probabilities=np.array([t.probability for t in tactile]) if tactile else np.zeros(r.num_fingers),
            forces=np.array([t.force for t in tactile]) if tactile else np.zeros(r.num_fingers),
            paused=self.runner.paused, control_rate_hz=rate, realtime_factor=rtf,
            qp_time_us=(info.qp_time_s * 1e6 if info else 0.0), episode=self.recorder.episodes, model=shown.model,
            safety=safety.status() if safety is not None else None,
            message=self._message, truth=self.truth.latest if self.truth is not None else None,
        )

    # The thread ------------------------------------------------------------------------------------
    def _tick_failed(self, e: Exception) -> None:
        """A tick raised: stop the robot — the controller faults and, on a robot, so does the
        safety gate (the zero command now and every period, the loop stopped or not) — and say
        why in a frame of its own; the runner pauses. The frame of the tick before would show the
        phase as it was, with no word: a reach whose first tick raised showed IDLE, armed, silent."""
        reason = f"internal error: {e!r}"
        self.controller.fault(reason)
        if self.safety is not None:
            self.safety.fault(reason)
        self._message = reason
        info = StepInfo.empty(Phase.FAULT, self.robot.num_fingers, reason=reason)
        try:
            self._frame = self._snapshot(info, self.loop.ticks)
        except Exception:  # the snapshot's own parts failing: the last frame, saying so
            self._frame = replace(self._frame, phase=Phase.FAULT, info=info, message=reason)

    def start(self) -> None:
        self.runner.start()

    def close(self) -> None:
        self.runner.close()
        self._close_log("closed")
        self.recorder.stop()
        self.backend.close()

    def halt(self, reason: str) -> None:
        """For a process about to exit at once: the robot stopped (the zero command now, and every
        period until the process ends), the loop ended after its tick, the episode log closed and
        flushed; the link's threads and sockets are left to the process's exit."""
        self.estop()
        self.runner.close()
        self._close_log(reason)
        self.recorder.stop()

    def run_until(self, predicate: Callable[[Frame], bool], timeout_s: float) -> bool:
        """Without the loop thread: tick until ``predicate`` or ``timeout_s`` of the backend's time
        (a simulation's, as fast as it computes; a robot's, paced as the thread paces it)."""
        end = self.backend.time + timeout_s
        period = self.backend.control_period
        self.pace.reset()
        while self.backend.time < end:
            if predicate(self.tick()):
                return True
            if self.backend.realtime:
                self.pace.wait(period)
        return False
