"""Recorded episodes as something to look at again: their frames rebuilt on the episode's own
MuJoCo model, what their plots and their list entry show."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from reflexviz.config import ControllerParams, SensorParams, logged_params
from reflexviz.robot.workspace import ReachBound
from reflexviz.runtime.history import History, PlotSeries
from reflexviz.runtime.session import Frame
from reflexviz.backends.mujoco_sim import OBJECT_BODY, build_model
from reflexviz.backends.objects import parse_object
from reflexviz.control.controller import Phase, StepInfo
from reflexviz.log import LogError
from reflexviz.recording import Recording
from reflexviz.robot import RobotModel, load_scene


class ReplayScene:
    """The episode's MuJoCo model (its scene and its object) posed at any tick."""

    def __init__(self, rec: Recording):
        self.rec = rec
        h = rec.header
        try:
            self.spec = load_scene(Path(h["scene"]))
        except ValueError as e:
            raise LogError(f"{rec.path}: the log's scene cannot be loaded: {e}") from None
        obj_spec = h["config"]["object"]
        obj = None
        if obj_spec and h["backend"] != "lcm":  # a real robot's object is not in the log
            try:
                obj = parse_object(obj_spec)
            except ValueError as e:
                raise LogError(f"{rec.path}: the log's object cannot be rebuilt: {e}") from None
        self.model = build_model(self.spec, obj)
        self.data = mujoco.MjData(self.model)
        self.robot = RobotModel(self.spec)
        m = self.model
        self.qpos_adr = np.array([m.jnt_qposadr[m.joint(n).id] for n in self.robot.joint_names])
        self.object_adr = m.jnt_qposadr[m.body_jntadr[m.body(OBJECT_BODY).id]] if obj is not None else None

    def frame(self, i: int) -> Frame:
        r, d = self.rec, self.data
        d.qpos[self.qpos_adr] = r.q[i]
        if self.object_adr is not None and np.all(np.isfinite(r.object_position[i])):
            d.qpos[self.object_adr:self.object_adr + 3] = r.object_position[i]
            quat = r.object_quat[i] if np.all(np.isfinite(r.object_quat[i])) else np.array([1.0, 0, 0, 0])
            d.qpos[self.object_adr + 3:self.object_adr + 7] = quat
        mujoco.mj_kinematics(self.model, d)
        m = self.robot.num_fingers
        touch = np.all(np.isfinite(r.contacts[i]), axis=1)
        phase = Phase(r.phase[i])
        info = StepInfo(phase, touch, r.contacts[i], r.normals[i], r.angles[i], r.theta[i],
                        np.nan_to_num(r.linear[i]), np.zeros((m, 3)))
        return Frame(
            tick=i, time=float(r.t[i]), phase=phase, info=info, robot=self.robot, q=r.q[i].copy(),
            body_xpos=d.xpos.copy(), body_xquat=d.xquat.copy(), palm_target=None, object_position=r.object_position[i].copy(),
            probabilities=np.nan_to_num(r.probability[i]), forces=np.nan_to_num(r.force[i]), paused=True,
            control_rate_hz=0.0, realtime_factor=0.0, qp_time_us=0.0, episode=0, model=self.model, truth=r.truth_at(i))


class RecordingSource:
    """A :class:`~reflexviz.runtime.session.FrameSource` that is one log and nothing live:
    ``reflexviz replay`` shows it without building a simulation. Its frame is the log's first
    tick (the timeline replays the rest); nothing runs, so every request is refused, saying so."""

    simulation = None
    safety = None
    object = None
    object_spec = ""
    scheduling = "nothing runs (a replay)"
    paused = True
    recording = None

    def __init__(self, rec: Recording):
        self.rec = rec
        self.logs: list[Path] = []  # none written: nothing runs
        self.scene = ReplayScene(rec)
        self.robot = self.scene.robot
        self.frame = self.scene.frame(0)
        try:
            self.params = logged_params(rec.header.get("params", {}))
        except (TypeError, ValueError):  # a log of other parameters: the defaults in the fields
            self.params = ControllerParams()
        self.sensor = SensorParams()
        self.history = History()
        self.backend = self  # the period the readouts name
        self.control_period = float(np.median(np.diff(rec.t))) if len(rec.t) > 1 else 0.005
        self.reach_bound = ReachBound.of(self.robot)

    def _refuse(self, *_args, **_kwargs):
        raise ValueError("a replay: nothing runs here (reflexviz app runs the controller)")

    grasp = reach = lift = release = home = stop = reset = move_palm = set_params = set_param = _refuse
    set_sensor_param = set_object = release_object = set_object_spec = randomise = step_once = _refuse

    @property
    def object_place(self) -> np.ndarray:
        return self.frame.tip_x.mean(axis=0)

    def check_reach_target(self, target: np.ndarray) -> np.ndarray:
        self._refuse()

    def set_paused(self, paused: bool) -> None:
        """Always paused: nothing runs."""

    def arm(self) -> int:
        return 0

    disarm = estop = arm

    def start(self) -> None:
        """Nothing to start."""

    def close(self) -> None:
        """Nothing to close."""


def params_at(rec: Recording, t: float) -> dict:
    """The controller parameters the episode ran with at ``t`` seconds from its first tick (its
    header's, then each recorded change)."""
    params = dict(rec.header.get("params", {}))
    for tm, p in rec.param_marks:
        if tm <= t:
            params.update(p)
    return params


def replay_series(rec: Recording) -> PlotSeries:
    """The plots of a recorded episode: its angles, the threshold it ran with over time, and the
    QP's output, the commanded joint speed (a log keeps no solve times)."""
    t = rec.t - rec.t[0]
    mean = rec.mean_angle_deg()
    threshold = np.full(t.size, float(rec.header.get("params", {}).get("stable_threshold_deg", np.nan)))
    for tm, p in rec.param_marks:
        if "stable_threshold_deg" in p:
            threshold[t >= tm] = float(p["stable_threshold_deg"])
    speed = np.max(np.abs(np.nan_to_num(rec.qdot_cmd)), axis=1) if rec.qdot_cmd.shape[1] else np.zeros(t.size)
    return PlotSeries(t, mean, 2 * mean, threshold, np.full(t.size, np.nan), speed,
                      marks=tuple(tm for tm, _ in rec.param_marks), true_mean_angle_deg=rec.true_mean_angle_deg())


def outcome(rec: Recording) -> str:
    """How the episode ended: its result (episode and study logs), else the last motion that
    ended not as asked (dropped, closed_on_nothing, reach_blocked, …), else lifted once it
    held, else why its recording ended (app logs), else its last mode."""
    for e in reversed(rec.events):
        if isinstance(e.get("result"), dict) and "outcome" in e["result"]:
            return str(e["result"]["outcome"])
    for e in reversed(rec.events):
        if isinstance(e.get("outcome"), str):
            return e["outcome"]
    if "holding" in rec.phase:
        return "lifted"
    closed = next((e["closed"] for e in reversed(rec.events) if isinstance(e.get("closed"), str)), None)
    return closed or rec.phase[-1]


def angle_at_lift(rec: Recording) -> float:
    """½(φ₁+φ₂) in degrees when the lift began (NaN without a lift or without both contacts)."""
    lift = next((i for i, p in enumerate(rec.phase) if p == "lifting"), None)
    return float(rec.mean_angle_deg()[lift]) if lift is not None else float("nan")


def describe(rec: Recording) -> str:
    """One line for a list of episodes: method, object, outcome, angle at lift, length."""
    angle = angle_at_lift(rec)
    obj = rec.header.get("config", {}).get("object") or "robot"
    return (f"{rec.method} · {obj} · {outcome(rec)} · "
            f"{f'{angle:.1f}°' if np.isfinite(angle) else 'no'} at lift · {rec.duration:.1f} s")
