"""On a robot, the control loop in a process of its own: no page, encoder or collector of the app's
can stall it.

The control process runs the robot-facing :class:`~reflexviz.runtime.session.Session` — the
hardware backend, the controller, the watchdog and safety gate, the episode recorder — with its
loop on its own real-time thread. The app's process talks to it through one
:class:`multiprocessing.connection.Connection` (a pipe from ``reflexviz hw``, or a Unix socket a
headless ``reflexviz controller`` listens on): requests in, each numbered and validated before it
is sent (:class:`Ask`), answered accepted or refused and why (:class:`Answer`); frames out, the
latest one at the view rate (:class:`WireFrame`), from a sender thread of their own, so that an
app that is slow or stopped blocks that thread only, never the loop. The pipe: the kernel
tells each side at once when the other is gone (its end closes as the process dies, however it
dies), which a shared-memory ring or LCM would have to detect with a timeout of their own.

When the app's end closes (it exited, or was killed) the control process e-stops (the zero command
at once, disarmed) and exits (``reflexviz hw``) or waits for the next app (``reflexviz
controller``); when the control process dies, :class:`ControlProcess` shows it in its frame at once
and :meth:`ControlProcess.restart` starts another. The app sees the same interface as a
:class:`Session`'s (frame, history, parameters, requests), so it does not care which it has.
"""

from __future__ import annotations

import gc
import multiprocessing
import os
import secrets
import sys
import threading
import time
import traceback
from dataclasses import dataclass, replace
from multiprocessing.connection import Connection, Listener
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from reflexviz._realtime import prioritise
from reflexviz.backends.base import SafetyState, SafetyStatus
from reflexviz.backends.mujoco_sim import default_pose
from reflexviz.backends.objects import DEFAULT_OBJECT, parse_object
from reflexviz.config import BridgeSettings, ControllerParams, SensorParams, validated, with_value
from reflexviz.control.requests import Reach
from reflexviz.grasp import Phase
from reflexviz.robot import RobotModel, load_scene
from reflexviz.robot.workspace import ReachBound
from reflexviz.runtime.history import PlotSeries
from reflexviz.runtime.session import Frame, Session

VIEW_HZ = 30.0  # frames sent per second (the page's moving view rate)
SERIES_EVERY_S = 0.5  # the plot series sent this often (the plots' own refresh)
ANSWER_TIMEOUT_S = 2.0
DETACH = "detach"  # the app's last word: it closes (an app that dies says nothing: its end closes)
REQUESTS = frozenset({"arm", "disarm", "estop", "grasp", "reach", "lift", "release", "home", "stop", "reset",
                      "set_paused", "step_once", "set_params", "move_palm"})
"""What the app may ask of the control process (anything else is refused before it is sent)."""


@dataclass(frozen=True)
class ControlOptions:
    """What the control process is built from (the typed parameters, presets and flags applied)."""

    scene: str | None = None
    bridge: BridgeSettings = BridgeSettings()
    params: ControllerParams = ControllerParams()
    sensor: SensorParams = SensorParams()
    record_dir: Path | None = Path("out/app")


@dataclass(frozen=True)
class Ask:
    seq: int
    name: str
    args: tuple = ()
    kwargs: dict | None = None


@dataclass(frozen=True)
class Answer:
    seq: int
    accepted: bool
    why: str = ""
    value: object = None


@dataclass(frozen=True)
class WireFrame:
    """A :class:`Frame` without what the app has itself (the robot model, the MuJoCo model), with
    what the app shows beside it (parameters, logs, the control thread's scheduling, the plots)."""

    tick: int
    time: float
    phase: Phase
    info: object
    q: np.ndarray
    body_xpos: np.ndarray
    body_xquat: np.ndarray
    palm_target: np.ndarray | None  # 4×4 homogeneous
    probabilities: np.ndarray
    forces: np.ndarray
    paused: bool
    control_rate_hz: float
    realtime_factor: float
    qp_time_us: float
    episode: int
    safety: SafetyStatus | None
    message: str
    params: ControllerParams
    sensor: SensorParams
    logs: tuple[Path, ...]
    recording: Path | None
    scheduling: str
    recorded: int
    series: PlotSeries | None  # every SERIES_EVERY_S (None between)

    @staticmethod
    def of(session: Session, series: PlotSeries | None) -> "WireFrame":
        f = session.frame
        return WireFrame(f.tick, f.time, f.phase, f.info, f.q, f.body_xpos, f.body_xquat,
                         None if f.palm_target is None else f.palm_target.homogeneous, f.probabilities, f.forces,
                         f.paused, f.control_rate_hz, f.realtime_factor, f.qp_time_us, f.episode, f.safety, f.message,
                         session.params, session.sensor, tuple(session.logs), session.recording, session.scheduling,
                         session.history.recorded, series)


# The control process's side --------------------------------------------------------------------
def _call(session: Session, ask: Ask) -> Answer:
    if ask.name not in REQUESTS:
        return Answer(ask.seq, False, f"unknown request {ask.name!r}")
    args = tuple(pin.SE3(a) if isinstance(a, np.ndarray) and a.shape == (4, 4) else a for a in ask.args)
    try:
        value = getattr(session, ask.name)(*args, **(ask.kwargs or {}))
    except ValueError as e:
        return Answer(ask.seq, False, str(e))
    return Answer(ask.seq, True, value=value if isinstance(value, (int, type(None))) else None)


def serve_app(session: Session, conn: Connection, priority: int = 0) -> None:
    """Serve one app on ``conn`` until its end closes; then stop the robot (zero command, disarmed).
    The requests are read at the control thread's ``priority`` (an e-stop, or the app's end closing,
    is acted on as it comes, whatever else the machine runs); the frames go out at normal priority."""
    prioritise(priority)
    sending = threading.Lock()
    gone = threading.Event()

    def send(item) -> None:
        with sending:
            conn.send(item)

    def frames() -> None:  # the latest frame at the view rate; blocked only itself while the app is not reading
        sent, series_at = None, -float("inf")
        while not gone.wait(1.0 / VIEW_HZ):
            f = session.frame
            now = time.monotonic()
            with_series = now - series_at >= SERIES_EVERY_S
            if (f.tick, f.paused, f.message, f.safety) == sent and not with_series:
                continue
            try:
                send(WireFrame.of(session, session.history.series() if with_series else None))
            except (OSError, EOFError, ValueError):
                return
            sent = (f.tick, f.paused, f.message, f.safety)
            if with_series:
                series_at = now

    sender = threading.Thread(target=frames, name="reflexviz-frames", daemon=True)
    sender.start()  # not waited for at the end: it ends at its next frame (the channel closed)
    try:
        while True:
            ask = conn.recv()
            if not isinstance(ask, Ask):
                continue
            if ask.name == DETACH:
                break
            answer = _call(session, ask)
            try:
                send(answer)
            except (OSError, EOFError, ValueError):
                break
    except (EOFError, OSError):
        pass  # the app's end closed: it exited or died
    finally:
        gone.set()
        session.estop()  # zero command at once, then every period; disarmed
        conn.close()


def run_control_process(conn: Connection, options: ControlOptions) -> None:
    """The child of ``reflexviz hw``: the session on the robot, served to the app on ``conn``; exits
    when the app's end closes, as soon as the robot is stopped and the episode log flushed (the
    request reader is blocked on the channel, so it sees the end close as the kernel closes it:
    kill → zero command is the app's own teardown and a few ms)."""
    session = Session.on_robot(options.scene, options.bridge, options.params, options.sensor, options.record_dir)
    gc.collect()
    gc.freeze()  # what was built stays out of the collector's passes (prioritise freezes again on the loop's thread)
    session.start()
    code = 1
    try:
        serve_app(session, conn, options.bridge.priority)
        code = 0
    except Exception:
        traceback.print_exc()
    finally:
        session.halt("the app's end closed")  # zero command, the loop ended, the episode log flushed
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)  # at once: the link's threads and the interpreter's teardown would hold the process longer


def key_path(socket: Path) -> Path:
    return socket.with_name(socket.name + ".key")


def serve_headless(options: ControlOptions, socket: Path, stop: threading.Event) -> None:
    """``reflexviz controller``: the session on the robot with no app; an app may attach on ``socket``
    (a Unix socket, readable by this user only, and the key beside it), one at a time. When an
    attached app goes, the robot stops (zero command, disarmed) and the next may attach."""
    session = Session.on_robot(options.scene, options.bridge, options.params, options.sensor, options.record_dir)
    session.start()
    key = secrets.token_bytes(32)
    socket.parent.mkdir(parents=True, exist_ok=True)
    if socket.exists():
        socket.unlink()
    old = os.umask(0o077)
    try:
        listener = Listener(str(socket), "AF_UNIX", authkey=key)
        key_path(socket).write_bytes(key)
    finally:
        os.umask(old)
    accepting = threading.Thread(target=lambda: _accept(listener, session, stop), daemon=True)
    accepting.start()
    try:
        while not stop.wait(0.2):
            pass
    finally:
        listener.close()
        key_path(socket).unlink(missing_ok=True)
        session.close()


def _accept(listener: Listener, session: Session, stop: threading.Event) -> None:
    while not stop.is_set():
        try:
            conn = listener.accept()
        except (OSError, EOFError):  # closed, or a client without the key
            if stop.is_set():
                return
            continue
        serve_app(session, conn, session.runner.priority)


# The app's side ----------------------------------------------------------------------------------
class _RemoteHistory:
    """The plot series as the control process last sent them."""

    def __init__(self):
        self.recorded = 0
        self._series = PlotSeries.empty()

    def series(self) -> PlotSeries:
        return self._series


class _Period:
    def __init__(self, control_period: float):
        self.control_period = control_period


class ControlProcess:
    """The app's end of a control process: what a :class:`Session` offers a view (its frame,
    history, parameters and requests), the loop running elsewhere. What can be checked here is,
    before a request is sent (parameters in range, a reach target inside the bound); whether motion
    is allowed now is the control process's to say (the safety state is its own): each request is
    answered accepted or refused, and a refusal raises ValueError with its reason."""

    simulation = None
    object = None
    object_spec = ""
    seed = 0

    def __init__(self, options: ControlOptions = ControlOptions(), attach: Path | None = None):
        self.options, self.attach = options, attach
        self.robot = RobotModel(load_scene(options.scene))
        self.params = validated(options.params)
        self.sensor = validated(options.sensor)
        self.backend = _Period(1.0 / self.sensor.rate_hz)
        self.history = _RemoteHistory()
        self.logs: list[Path] = []
        self.recording: Path | None = None
        self.scheduling = "not started"
        self.reach_bound = ReachBound.of(self.robot)
        self._model = mujoco.MjModel.from_xml_path(str(self.robot.spec.mjcf))
        data = mujoco.MjData(self._model)
        mujoco.mj_kinematics(self._model, data)
        self._seq = 0
        self._lock = threading.Lock()
        self._waiting: dict[int, tuple[threading.Event, list]] = {}
        self.process: multiprocessing.process.BaseProcess | None = None
        self._conn: Connection | None = None
        self._frame = Frame(0, 0.0, Phase.IDLE, None, self.robot, self.robot.spec.home.copy(), data.xpos.copy(),
                            data.xquat.copy(), None, np.full(3, np.nan), np.zeros(self.robot.num_fingers),
                            np.zeros(self.robot.num_fingers), False, 0.0, 0.0, 0.0, 0, self._model,
                            SafetyStatus(SafetyState.NO_ROBOT, "the control process is starting", np.inf, np.inf,
                                         False, self.options.bridge.fault_age_ms * 1e-3, 0, 0, 0, 0, 0, 0))
        self.exit_code: int | None = None
        self._receiver: threading.Thread | None = None

    @property
    def safety(self) -> "ControlProcess":
        return self  # a robot link: the app shows its Safety panel

    def status(self) -> SafetyStatus:
        return self._frame.safety

    @property
    def frame(self) -> Frame:
        return self._frame

    @property
    def alive(self) -> bool:
        return self._conn is not None and self.exit_code is None

    # The process -------------------------------------------------------------------------------
    def start(self) -> None:
        if self._conn is not None:
            return
        self.exit_code = None
        if self.attach is not None:
            from multiprocessing.connection import Client

            self._conn = Client(str(self.attach), "AF_UNIX", authkey=key_path(self.attach).read_bytes())
        else:
            ctx = multiprocessing.get_context("spawn")
            ours, theirs = ctx.Pipe()
            self.process = ctx.Process(target=run_control_process, args=(theirs, self.options),
                                       name="reflexviz-control", daemon=True)
            self.process.start()
            theirs.close()  # the child's end lives in the child only: its death closes the pipe
            self._conn = ours
        self._receiver = threading.Thread(target=self._receive, args=(self._conn,), name="reflexviz-channel",
                                          daemon=True)
        self._receiver.start()

    def restart(self) -> None:
        """Start the control process again (after it died), or attach again."""
        if self.alive:
            raise ValueError("the control process is running")
        if self._receiver is not None:
            self._receiver.join(timeout=2.0)
        self._conn = None
        self.start()

    def _receive(self, conn: Connection) -> None:
        """The channel's one reader, and the frame's one writer."""
        try:
            while True:
                item = conn.recv()
                if isinstance(item, WireFrame):
                    self._take(item)
                elif isinstance(item, Answer):
                    with self._lock:
                        waiting = self._waiting.pop(item.seq, None)
                    if waiting is not None:
                        waiting[1].append(item)
                        waiting[0].set()
        except (EOFError, OSError):
            pass
        self._gone()
        conn.close()

    def _take(self, w: WireFrame) -> None:
        self.params, self.sensor, self.logs, self.recording = w.params, w.sensor, list(w.logs), w.recording
        self.scheduling = w.scheduling
        if w.series is not None:
            self.history._series = w.series
        self.history.recorded = w.recorded
        self._frame = Frame(w.tick, w.time, w.phase, w.info, self.robot, w.q, w.body_xpos, w.body_xquat,
                            None if w.palm_target is None else pin.SE3(w.palm_target), np.full(3, np.nan),
                            w.probabilities, w.forces, w.paused, w.control_rate_hz, w.realtime_factor, w.qp_time_us,
                            w.episode, self._model, w.safety, w.message)

    def _gone(self) -> None:
        if self.process is not None:
            self.process.join(timeout=2.0)
            self.exit_code = self.process.exitcode if self.process.exitcode is not None else -1
        else:
            self.exit_code = -1
        why = (f"the control process ended (exit code {self.exit_code}): press Restart control"
               if self.process is not None else "the controller detached: attach again (restart)")
        f = self._frame
        self._frame = replace(f, message=why, control_rate_hz=0.0, safety=replace(
            f.safety, state=SafetyState.NO_ROBOT, reason=why, link_ok=False))
        with self._lock:
            waiting, self._waiting = self._waiting, {}
        for event, _ in waiting.values():
            event.set()

    # Requests ------------------------------------------------------------------------------------
    def _ask(self, name: str, *args, **kwargs):
        if name not in REQUESTS:
            raise ValueError(f"unknown request {name!r}")
        if not self.alive:
            raise ValueError(self._frame.message or "the control process is not running")
        args = tuple(a.homogeneous if isinstance(a, pin.SE3) else a for a in args)
        done, answer = threading.Event(), []
        with self._lock:
            self._seq += 1
            seq = self._seq
            self._waiting[seq] = (done, answer)
        try:
            self._conn.send(Ask(seq, name, args, kwargs or None))
        except (OSError, ValueError) as e:
            raise ValueError(f"the control process is not reachable: {e}") from None
        if not done.wait(ANSWER_TIMEOUT_S) or not answer:
            with self._lock:
                self._waiting.pop(seq, None)
            raise ValueError(self._frame.message if not self.alive else
                             f"the control process did not answer {name} within {ANSWER_TIMEOUT_S:.0f} s")
        if not answer[0].accepted:
            raise ValueError(answer[0].why)
        return answer[0].value

    def arm(self):
        return self._ask("arm")

    def disarm(self):
        return self._ask("disarm")

    def estop(self):
        return self._ask("estop")

    def grasp(self):
        return self._ask("grasp")

    def lift(self):
        return self._ask("lift")

    def release(self):
        return self._ask("release")

    def home(self):
        return self._ask("home")

    def stop(self):
        return self._ask("stop")

    def reset(self):
        return self._ask("reset")

    def step_once(self):
        return self._ask("step_once")

    def set_paused(self, paused: bool) -> None:
        self._ask("set_paused", bool(paused))

    def check_reach_target(self, target: np.ndarray) -> np.ndarray:
        refusal = self.reach_bound.refusal(target)
        if refusal is not None:
            raise ValueError(refusal)
        return np.array(target, dtype=float)

    @property
    def object_place(self) -> np.ndarray:
        return default_pose(self.robot.spec, parse_object(DEFAULT_OBJECT)).position

    def reach(self, offset: np.ndarray | None = None, then_grasp: bool = True, target: np.ndarray | None = None):
        if target is None:
            raise ValueError("on a robot the object's position is unknown: give a target, or move the pre-closure pose")
        offset = np.zeros(3) if offset is None else np.asarray(offset, dtype=float)
        goal = self.check_reach_target(Reach(target).target + offset)
        return self._ask("reach", None, then_grasp, goal)

    def move_palm(self, target: pin.SE3):
        return self._ask("move_palm", target)

    def set_params(self, params: ControllerParams):
        params = validated(params)
        seq = self._ask("set_params", params)
        self.params = params
        return seq

    def set_param(self, name: str, value: object) -> ControllerParams:
        params = with_value(self.params, name, value)
        self.set_params(params)
        return params

    def _robot_cannot(self, what: str):
        raise ValueError(f"{what} cannot be moved or changed on a real robot")

    def set_sensor_param(self, name: str, value: object):
        self._robot_cannot("the sensor")

    def set_object(self, position, yaw: float = 0.0):
        self._robot_cannot("the object")

    def release_object(self):
        self._robot_cannot("the object")

    def set_object_spec(self, spec: str):
        self._robot_cannot("the object")

    def randomise(self, rng):
        self._robot_cannot("the object")

    def close(self) -> None:
        """Detach: the control process stops the robot and exits (a headless one waits for the next app)."""
        conn = self._conn
        if conn is not None and self.exit_code is None:
            try:
                conn.send(Ask(0, DETACH))
            except (OSError, ValueError):
                pass
        if self._receiver is not None:
            self._receiver.join(timeout=5.0)
        if conn is not None:
            conn.close()
        if self.process is not None:
            self.process.join(timeout=5.0)
            if self.process.is_alive():
                self.process.terminate()
                self.process.join(timeout=2.0)

