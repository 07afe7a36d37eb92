"""A live session: one backend, one controller, its parameters and a recorder, stepped by
its own control loop at the tactile rate.

Views (the web app, a scenario script) never touch the backend or the controller: they
call the request methods below, which queue a change that the control thread applies at
its next tick, and they read :attr:`Session.frame`, an immutable snapshot replaced once
per tick. Several views may watch one session.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from datetime import datetime
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from reflexviz.backends.mujoco_sim import OBJECT_XY, MujocoSim, ObjectPose
from reflexviz.backends.objects import ObjectSpec, parse_object
from reflexviz._pacing import Deadline
from reflexviz.backends.lcm_bridge import HardwareBackend
from reflexviz.config import BridgeSettings, ControllerParams, SensorParams, validated, with_value
from reflexviz.control.controller import Phase, ReflexController, StepInfo
from reflexviz.control.signals import Command, Observation
from reflexviz.log import EpisodeLog, header, tick_record
from reflexviz.robot import CollisionModel, RobotModel, load_scene

HISTORY = 2000  # ticks of plot history kept (10 s at 200 Hz)
SPRING_STIFFNESS = 60.0  # N/m of the object drag spring, as in MuJoCo's simulate viewer
SPRING_DAMPING = 4.0  # N·s/m
WAITING = "waiting for the robot"


@dataclass(frozen=True)
class Frame:
    """Everything a view shows, taken at the end of one control tick."""

    tick: int
    time: float
    phase: Phase
    info: StepInfo | None
    q: np.ndarray
    body_xpos: np.ndarray  # (nbody, 3) MuJoCo body positions
    body_xquat: np.ndarray  # (nbody, 4) wxyz
    palm: pin.SE3
    palm_target: pin.SE3 | None  # the pre-closure pose the arm is moving to, if any
    tip_x: np.ndarray  # (m, 3) fingertip centres
    tip_R: np.ndarray  # (m, 3, 3)
    object_position: np.ndarray
    probabilities: np.ndarray
    forces: np.ndarray
    paused: bool
    control_rate_hz: float
    realtime_factor: float
    qp_time_us: float
    episode: int
    model: mujoco.MjModel  # the model shown (replaced when the simulated object changes)
    armed: bool = True
    estopped: bool = False
    dropped: int = 0  # received messages that failed validation (hardware)
    clamped: int = 0  # commands clamped into the limits (hardware)
    message: str = ""


@dataclass
class History:
    """Plot series: time, mean angle ½(φ₁+φ₂), both-in-contact flag, f and QP time."""

    t: deque = field(default_factory=lambda: deque(maxlen=HISTORY))
    mean_angle_deg: deque = field(default_factory=lambda: deque(maxlen=HISTORY))
    both_contact: deque = field(default_factory=lambda: deque(maxlen=HISTORY))
    f_deg: deque = field(default_factory=lambda: deque(maxlen=HISTORY))
    qp_us: deque = field(default_factory=lambda: deque(maxlen=HISTORY))

    def arrays(self) -> tuple[np.ndarray, ...]:
        return tuple(np.array(s, dtype=float) for s in (self.t, self.mean_angle_deg, self.both_contact, self.f_deg, self.qp_us))


class Session:
    """The simulated robot behind the reflexive controller, run in real time on its own thread."""

    def __init__(self, scene: Path | None = None, object_spec: str = "box:0.05x0.07x0.10",
                 params: ControllerParams = ControllerParams(), sensor: SensorParams = SensorParams(),
                 seed: int = 0, record_dir: Path | None = Path("out/app"), backend: str = "sim",
                 bridge: BridgeSettings = BridgeSettings()):
        self.robot = RobotModel(load_scene(scene))
        self.collision = CollisionModel(self.robot)
        self.object: ObjectSpec = parse_object(object_spec)
        self.object_spec = object_spec
        self.params = validated(params)
        self.sensor = validated(sensor)
        self.seed = seed
        self.record_dir = record_dir
        self.object_pose = ObjectPose(np.array([*OBJECT_XY, self.object.half_height()]), 0.0)
        if backend not in ("sim", "lcm"):
            raise ValueError(f"backend must be 'sim' or 'lcm', got {backend!r}")
        self.bridge = bridge
        self.hardware: HardwareBackend | None = (
            HardwareBackend(self.robot.spec, self.robot, bridge, self.sensor.rate_hz) if backend == "lcm" else None)
        self._pending: deque[Callable[[], None]] = deque()
        self._lock = threading.Lock()  # guards _pending
        self._params_lock = threading.RLock()
        self._thread: threading.Thread | None = None
        self._running = threading.Event()
        self._paused = False
        self._single_steps = 0
        self._tick = 0
        self._episode = 0
        self._log: EpisodeLog | None = None
        self._spring: np.ndarray | None = None
        self._message = ""
        self._listeners: list[Callable[[Frame], None]] = []
        self.history = History()
        self.logs: list[Path] = []
        self._rate = deque(maxlen=200)
        self._build()
        self.frame = self._snapshot(None)

    # Construction and reset (control thread, or before it starts) --------------------------
    def _build(self) -> None:
        if self.hardware is not None:
            self.backend = self.hardware  # a reset cannot move a real robot home: it stops and disarms
            self.hardware.disarm()
        else:
            self.backend = MujocoSim(self.robot.spec, self.robot, self.object, self.sensor, self.seed)
            self.backend.reset(self.robot.spec.home, self.object_pose)
        self.controller = ReflexController(self.robot, self.collision, self.params)
        self.history = History()
        self._spring = None
        self._last_obs: Observation | None = None
        self._close_log()

    def _close_log(self) -> None:
        if self._log is not None:
            self._log.event({"t": self.backend.time, "closed": True})
            self._log.close()
            self._log = None

    def _open_log(self) -> None:
        self._close_log()
        if self.record_dir is None:
            return
        self._episode += 1
        stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
        path = Path(self.record_dir) / f"episode-{stamp}-{self._episode:03d}.jsonl"
        self._log = EpisodeLog(path, header(
            source="app", backend="lcm" if self.hardware else "sim", scene=self.robot.spec.path,
            object_spec=self.object_spec, obj=self.object, method=self.params.method, seed=self.seed,
            yaw_deg=math.degrees(self.object_pose.yaw), offset=None, params=self.params, sensor=self.sensor,
            object_start=self.object_pose.position, q_start=self.frame.q, request=None))
        self.logs.append(path)

    # Requests (any thread): applied at the next tick --------------------------------------
    def _queue(self, action: Callable[[], None]) -> None:
        with self._lock:
            self._pending.append(action)

    def grasp(self) -> None:
        """Reflexive grasp from the current pose: close → adjust → stable → lift."""
        def act() -> None:
            self._open_log()
            self.controller.request("grasp")
        self._queue(act)

    def reach(self, offset: np.ndarray | None = None, then_grasp: bool = True, target: np.ndarray | None = None) -> None:
        """Reach the fingertip centre to ``target``, or to the object plus a perception error
        (simulation only: hardware does not know where the object is), Sec. IV-C."""
        offset = np.zeros(3) if offset is None else np.asarray(offset, dtype=float)
        if offset.shape != (3,) or not np.all(np.isfinite(offset)):
            raise ValueError(f"offset must be 3 finite numbers, got {offset!r}")
        if target is None and self.hardware is not None:
            raise ValueError("on hardware the object's position is unknown: give a target, or move the pre-closure pose")
        fixed = None if target is None else np.asarray(target, dtype=float)
        if fixed is not None and (fixed.shape != (3,) or not np.all(np.isfinite(fixed))):
            raise ValueError(f"target must be 3 finite numbers, got {target!r}")

        def act() -> None:
            target = (self.backend.object_position() if fixed is None else fixed.copy()) + offset
            target[2] = max(target[2], 0.03)
            if then_grasp:
                self._open_log()
            self.controller.reach(target, then_grasp)
        self._queue(act)

    def lift(self) -> None:
        self._queue(lambda: self.controller.request("lift"))

    def release(self) -> None:
        self._queue(lambda: self.controller.request("release"))

    def stop(self) -> None:
        self._queue(lambda: self.controller.request("stop"))

    def reset(self) -> None:
        """Robot home, object back to its set pose, controller idle (rate changes apply here)."""
        self._queue(self._build)

    def set_paused(self, paused: bool) -> None:
        self._paused = bool(paused)

    def step_once(self) -> None:
        """One control tick while paused."""
        self._single_steps += 1

    def set_params(self, params: ControllerParams) -> None:
        """New controller parameters (``params`` is what was asked last; the controller takes it at its next tick)."""
        params = validated(params)
        self.params = params

        def act() -> None:
            self.controller.set_params(params)
            if self._log is not None:
                self._log.event({"t": self.backend.time, "params": asdict(params)})
        self._queue(act)

    def set_param(self, name: str, value: object) -> ControllerParams:
        """One controller parameter, validated now (raises ValueError out of range)."""
        with self._params_lock:  # two GUI threads must not both start from the same params
            params = with_value(self.params, name, value)
            self.set_params(params)
        return params

    def set_sensor_param(self, name: str, value: object) -> SensorParams:
        """One sensor parameter; the rate applies at the next reset, the rest at the next tick."""
        with self._params_lock:
            sensor = with_value(self.sensor, name, value)
            self.sensor = sensor

        def act() -> None:
            if self.hardware is not None:
                return  # the real sensor is not emulated
            self.backend.sensor_params = sensor
            self.backend.sensor.params = sensor
            if self._log is not None:
                self._log.event({"t": self.backend.time, "sensor": asdict(sensor)})
        self._queue(act)
        return sensor

    def move_palm(self, target: pin.SE3) -> None:
        """The pre-closure pose: the arm follows through the QP's pose task when idle."""
        self.controller.move_palm(target)  # validates; the controller applies it at its next step

    def set_object(self, position: np.ndarray, yaw: float = 0.0) -> None:
        """Teleport the object when the controller is idle; during a grasp pull it with a spring."""
        self._simulation_only("the object")
        position = np.asarray(position, dtype=float)
        if position.shape != (3,) or not np.all(np.isfinite(position)) or not math.isfinite(yaw):
            raise ValueError("object position must be 3 finite numbers and yaw finite")

        def act() -> None:
            if self.controller.state.phase in (Phase.IDLE, Phase.REACHING):
                self.object_pose = ObjectPose(position.copy(), float(yaw))
                self.backend.set_object_pose(self.object_pose)
                self._spring = None
            else:
                self._spring = position.copy()
        self._queue(act)

    def release_object(self) -> None:
        """Stop pulling the object (the drag ended)."""
        def act() -> None:
            self._spring = None
        self._queue(act)

    def set_object_spec(self, spec: str) -> None:
        """Another object (validated now); rebuilds the simulation."""
        self._simulation_only("the object")
        obj = parse_object(spec)

        def act() -> None:
            self.object, self.object_spec = obj, spec
            self.object_pose = ObjectPose(np.array([*self.object_pose.position[:2], obj.half_height()]), self.object_pose.yaw)
            self._build()
        self._queue(act)

    def randomise(self, rng: np.random.Generator) -> str:
        """A random object of the study's shapes and a random pose near the default place."""
        self._simulation_only("the object")
        kind = rng.choice(["box", "cylinder", "ellipsoid"])
        if kind == "box":
            spec = f"box:{rng.uniform(0.04, 0.08):.3f}x{rng.uniform(0.04, 0.06):.3f}x{rng.uniform(0.08, 0.12):.3f}"
        elif kind == "cylinder":
            spec = f"cylinder:{rng.uniform(0.02, 0.04):.3f}x{rng.uniform(0.08, 0.12):.3f}"
        else:
            c = rng.uniform(0.025, 0.035)
            spec = f"ellipsoid:{rng.uniform(c, 0.04):.3f}x{rng.uniform(c, 0.045):.3f}x{c:.3f}"
        obj = parse_object(spec)
        xy = OBJECT_XY + rng.uniform(-0.02, 0.02, 2)
        yaw = rng.uniform(-math.pi / 5, math.pi / 5)

        def act() -> None:
            self.object, self.object_spec = obj, spec
            self.object_pose = ObjectPose(np.array([*xy, obj.half_height()]), float(yaw))
            self._build()
        self._queue(act)
        return spec

    def _simulation_only(self, what: str) -> None:
        if self.hardware is not None:
            raise ValueError(f"{what} cannot be moved or changed on hardware")

    # Safety (hardware) ----------------------------------------------------------------------------
    def arm(self) -> None:
        """Allow motion commands; clears a fault (raises ValueError while the link is stale)."""
        if self.hardware is None:
            return
        self.hardware.arm()
        self._queue(lambda: self.controller.request("stop"))  # from fault to idle

    def disarm(self) -> None:
        if self.hardware is not None:
            self.hardware.disarm()

    def estop(self) -> None:
        """Immediately: zero velocity published and held, disarmed; the controller stops."""
        if self.hardware is not None:
            self.hardware.estop()
        self._queue(lambda: self.controller.request("stop"))

    def on_frame(self, callback: Callable[[Frame], None]) -> None:
        """Called from the control thread after every tick (keep it short)."""
        self._listeners.append(callback)

    # The control loop -------------------------------------------------------------------------
    def tick(self) -> Frame:
        """One control period: requests, observe, controller step, command, physics, record."""
        with self._lock:
            actions, self._pending = list(self._pending), deque()
        for act in actions:
            self._message = ""
            try:
                act()
            except ValueError as e:  # a request that became invalid is reported, not fatal
                self._message = str(e)
        hw = self.hardware
        if hw is not None:
            self._check_link(hw)
        obs = self.backend.observe()
        if obs is None:  # the robot has not spoken yet
            self._tick += 1
            self.frame = self._snapshot(None)
            return self.frame
        try:
            command, info = self.controller.step(obs)
        except ValueError as e:
            # A malformed observation: zero velocity, fault, and say why.
            self.controller.fault(f"bad observation: {e}")
            self._message = f"bad observation: {e}"
            command = Command(obs.stamp, np.zeros(self.robot.nv))
            info = StepInfo.empty(Phase.FAULT, self.robot.num_fingers, reason=self._message)
        self._last_obs = obs
        self.backend.apply(command)
        if hw is None:
            self._apply_spring()
        else:
            hw.publish_status(info.phase.value, info.reason, info.mean_angle)
        self.backend.advance()
        self._tick += 1
        if self._log is not None:
            self._log.tick(tick_record(obs, command, info, self.backend.object_position(), self.backend.object_quat()))
        self._record_history(obs.stamp, info)
        frame = self._snapshot(info)
        self.frame = frame
        for cb in list(self._listeners):
            cb(frame)
        return frame

    def _check_link(self, hw: HardwareBackend) -> None:
        """The watchdog: stale input while armed faults once (until a re-arm); before arming it is a message."""
        reason = hw.check_watchdog()
        if reason is None:
            if self._message.startswith(WAITING):
                self._message = ""
        elif hw.fault_reason is None:
            if hw.armed:
                hw.fault(reason)
                self.controller.fault(f"watchdog: {reason}")
            else:
                self._message = f"{WAITING}: {reason}"

    def _apply_spring(self) -> None:
        b = self.backend
        body = b.object_body
        if body < 0:
            return
        if self._spring is None:
            b.data.xfrc_applied[body, :3] = 0.0
            return
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(b.model, b.data, mujoco.mjtObj.mjOBJ_BODY, body, vel, 0)
        force = SPRING_STIFFNESS * (self._spring - b.data.xpos[body]) - SPRING_DAMPING * vel[3:]
        b.data.xfrc_applied[body, :3] = np.clip(force, -20.0, 20.0)

    def _record_history(self, t: float, info: StepInfo) -> None:
        h = self.history
        h.t.append(t)
        both = bool(info.in_contact.all())
        h.mean_angle_deg.append(math.degrees(info.mean_angle) if both else math.nan)
        h.both_contact.append(1.0 if both else 0.0)
        h.f_deg.append(math.degrees(float(np.sum(info.angles))) if both else math.nan)
        h.qp_us.append(info.qp_time_s * 1e6)

    def _snapshot(self, info: StepInfo | None) -> Frame:
        b, r = self.backend, self.robot
        model, q, xpos, xquat = b.display()
        r.update(q)  # the pose after this tick's physics (the controller's update saw the one before)
        kin = r.fingertips()
        now = time.perf_counter()
        self._rate.append((now, b.time))
        if len(self._rate) > 1:
            (w0, s0), (w1, s1) = self._rate[0], self._rate[-1]
            rate = (len(self._rate) - 1) / max(w1 - w0, 1e-9)
            rtf = (s1 - s0) / max(w1 - w0, 1e-9)
        else:
            rate = rtf = 0.0
        tactile = self._last_obs.tactile if self._last_obs is not None else ()
        return Frame(
            tick=self._tick, time=b.time, phase=self.controller.state.phase, info=info,
            q=q, body_xpos=xpos, body_xquat=xquat,
            palm=pin.SE3(r.palm_pose()),
            palm_target=(pin.SE3(self.controller.state.palm_target) if self.controller.state.palm_target is not None else None),
            tip_x=kin.x.copy(), tip_R=kin.R.copy(),
            object_position=b.object_position(),
            probabilities=np.array([t.probability for t in tactile]) if tactile else np.zeros(r.num_fingers),
            forces=np.array([t.force for t in tactile]) if tactile else np.zeros(r.num_fingers),
            paused=self._paused, control_rate_hz=rate, realtime_factor=rtf,
            qp_time_us=(info.qp_time_s * 1e6 if info else 0.0), episode=self._episode, model=model,
            armed=(self.hardware.armed if self.hardware else True),
            estopped=(self.hardware.estopped if self.hardware else False),
            dropped=(self.hardware.dropped_total if self.hardware else 0),
            clamped=(self.hardware.clamped if self.hardware else 0),
            message=self._message,
        )

    def _loop(self) -> None:
        deadline = Deadline(max_lag=0.1)  # too far behind: drop the backlog rather than run fast
        while self._running.is_set():
            if self._paused and self._single_steps == 0:
                # Requests wait for the next tick (Step one tick, or resume).
                time.sleep(0.01)
                deadline.reset()
                continue
            if self._single_steps:
                self._single_steps -= 1
            try:
                self.tick()
            except Exception as e:  # never let the loop die silently: stop the robot, report
                self.controller.fault(f"internal error: {e!r}")
                self._message = f"internal error: {e!r}"
                self._paused = True
            deadline.wait(self.backend.control_period)

    def start(self) -> None:
        if self._thread is not None:
            return
        self._running.set()
        self._thread = threading.Thread(target=self._loop, name="reflexviz-control", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        self._close_log()
        if self.hardware is not None:
            self.hardware.close()

    def run_until(self, predicate: Callable[[Frame], bool], timeout_s: float) -> bool:
        """Without the loop thread: tick (in simulated time) until ``predicate`` or ``timeout_s`` of sim time."""
        end = self.backend.time + timeout_s
        period = self.backend.control_period
        while self.backend.time < end:
            t0 = time.perf_counter()
            if predicate(self.tick()):
                return True
            if self.backend.realtime:
                time.sleep(max(0.0, period - (time.perf_counter() - t0)))
        return False
