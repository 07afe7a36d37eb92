"""One reflexive-grasp episode in simulation: reach (Sec. IV-C), close, adjust, lift, hold."""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from reflexviz.backends.base import ObjectPose
from reflexviz.backends.mujoco_sim import MujocoSim, default_pose
from reflexviz.backends.objects import parse_object
from reflexviz.config import ControllerParams, Method, SensorParams, validated
from reflexviz.control.controller import ReflexController
from reflexviz.control.requests import Grasp, Reach, SetParams
from reflexviz.grasp import Phase
from reflexviz.log import EpisodeLog, Request, header, plain, tick_record
from reflexviz.recording import Recording
from reflexviz.robot import CollisionModel, RobotModel, load_scene
from reflexviz.runtime.loop import Loop, Tick
from reflexviz.runtime.truth import TruthObserver
from reflexviz.studies.measures import Measures

REACH_TIMEOUT = 6.0
GRASP_TIMEOUT = 12.0
CONTACT_TIMEOUT = 5.0  # all contact lost for this long, closing or adjusting: contact_lost
HOLD_TIME = 2.0
QP_FAIL_TIMEOUT = 0.5
LIFT_SUCCESS = 0.8  # of the scene's lift height: the object has risen with the hand (8 cm of the built-in's 10)
REACH_CLEARANCE = 0.03  # m above the table top: no reach brings the fingertip centre lower


@dataclass(frozen=True)
class EpisodeConfig:
    object: str = "box:0.05x0.07x0.10"
    method: Method = "cfgd"
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Perception error: reach target x* minus the object's centre (m)."""
    yaw_deg: float = 0.0
    """Object yaw about the vertical (the box perturbation)."""
    seed: int = 0
    controller: ControllerParams = field(default_factory=ControllerParams)
    sensor: SensorParams = field(default_factory=SensorParams)
    scene: Path | None = None
    log: Path | None = None
    mass: float = 0.15
    friction: float = 1.0


@dataclass(frozen=True)
class InitialState:
    """Where an episode starts when not from the default (robot home, object upright at
    the scene's object place, reach then grasp): a recorded log's start, to run it again."""

    q: np.ndarray
    object_position: np.ndarray
    request: Request = "reach"
    """"grasp": close from ``q`` without reaching, as the app's Reflexive grasp does."""
    sim_state: dict | None = None
    """The simulation's snapshot to start from (an app episode begun mid-session), else a reset to ``q``."""
    changes: tuple[tuple[float, str, dict], ...] = ()
    """Parameter changes made during the episode, (t, "params" | "sensor", values), applied at time t."""


@dataclass(frozen=True)
class Simulation:
    """The scene's models, built once and shared by every episode of that scene (each episode's
    controller evaluates them into its own data, so episodes may run on several threads)."""

    robot: RobotModel
    collision: CollisionModel

    @staticmethod
    def for_scene(path: Path | None) -> "Simulation":
        robot = RobotModel(load_scene(path))
        return Simulation(robot, CollisionModel(robot))


class Outcome:
    """An observer of an episode's ticks that decides its outcome (Sec. IV-C protocol): reach
    within REACH_TIMEOUT, stable within the grasp time, then lift and hold HOLD_TIME; the QP
    failing for QP_FAIL_TIMEOUT ends it, and so does any motion the controller tells ended not
    as asked (its ``outcome``: a blocked reach, a close on nothing, a drop)."""

    def __init__(self, simulation, start_z: float, lift_mark: float):
        self.simulation, self.start_z, self.lift_mark = simulation, start_z, lift_mark
        self.outcome = ""
        self.done = False
        self.stable_time: float | None = None
        self.angle_at_lift: float | None = None
        self.estimated_angle_at_lift: float | None = None
        self.last_angle: float | None = None
        self.hold_start: float | None = None
        self.held = True
        self.steps = 0
        self._phase = Phase.IDLE
        self._had_contact, self._last_contact = False, 0.0
        self._qp_fail_since: float | None = None
        self._t0: float | None = None

    def _end(self, outcome: str = "") -> None:
        self.outcome, self.done = outcome, True

    def __call__(self, tick: Tick) -> None:
        info = tick.info
        self.steps += 1
        if self._t0 is None:
            self._t0 = tick.observation.stamp
        t = tick.observation.stamp - self._t0  # from the episode's start
        if info.phase is not self._phase:
            if info.phase is Phase.LIFTING:
                self.angle_at_lift = float(np.degrees(info.mean_angle)) if np.all(np.isfinite(info.angles)) else None
                averaged = info.estimated_mean_angle
                self.estimated_angle_at_lift = math.degrees(averaged) if math.isfinite(averaged) else None
                self.stable_time = t
        self._phase = info.phase
        if info.phase is Phase.FAULT:
            return self._end(f"fault: {info.reason}")
        if info.outcome:
            return self._end(info.outcome)
        contact = info.in_contact.tolist()  # m booleans: Python's any/all, a tenth of numpy's
        if any(contact):
            self._had_contact, self._last_contact = True, t
        if all(contact) and info.phase in (Phase.CLOSING, Phase.ADJUSTING):
            self.last_angle = math.degrees(info.mean_angle)
        failing = info.qp_status not in ("solved", "hold")
        self._qp_fail_since = (self._qp_fail_since if self._qp_fail_since is not None else t) if failing else None
        if self._qp_fail_since is not None and t - self._qp_fail_since > QP_FAIL_TIMEOUT:
            return self._end("qp_infeasible")
        if info.phase is Phase.REACHING and t > REACH_TIMEOUT:
            return self._end("unreachable")
        if info.phase in (Phase.CLOSING, Phase.ADJUSTING):
            if self._had_contact and not info.in_contact.any() and t - self._last_contact > CONTACT_TIMEOUT:
                return self._end("contact_lost")
            if self.stable_time is None and t > REACH_TIMEOUT + GRASP_TIMEOUT:
                return self._end("not_stable")
        if info.phase is Phase.HOLDING:
            self.hold_start = self.hold_start if self.hold_start is not None else t
            if self.simulation.object_position()[2] - self.start_z < self.lift_mark:
                self.held = False  # "held" means never dropped: above the lift mark all through the hold
            if t - self.hold_start >= HOLD_TIME:
                self._end()


@dataclass(frozen=True)
class EpisodeResult:
    """How an episode ended and what it measured (:func:`run_episode`), with its trajectory.

    ``outcome``; ``stable`` (the reflex passed its threshold; never for vanilla);
    ``mean_angle_at_lift_deg``, the *sensed* ½(φ₁+φ₂) on the tick that decided to lift (it passed
    the threshold on that one noisy sample under the paper's rule, so it is biased low),
    ``estimated_angle_at_lift_deg``, the averaged one the stability decision judged (None under the
    paper's rule, ``stability_window_ms`` 0), ``mean_angle_last_deg`` (the same,
    or the last sensed angle of a run that never lifted); ``time_to_stable_s``, from the episode's
    start (reach and closing included) to that decision, and ``adjust_time_s``, from the first tick
    with every finger in sensed contact to it; ``true_angle_at_lift_deg``, ``true_angle_hold_deg``
    (median over the hold) and ``true_angle_last_deg``, the simulator's; ``mode_switches`` (closing ⇄
    adjusting before the lift), ``max_theta_deg`` (the largest sensed θ_i while adjusting) and
    ``object_shift_m`` (the object's horizontal displacement at the lift); then ``lifted``, ``held``
    (above the lift mark all through the hold), ``object_rise_m``, ``steps`` and the times. Times
    are whole control periods; angles None where they do not apply.

    ``trajectory``: every tick as arrays (a :class:`~reflexviz.recording.Recording` with no file;
    None when :func:`run_episode` was asked for none); :meth:`to_log` writes it as an episode log.
    """

    method: str
    object: str
    outcome: str
    stable: bool
    mean_angle_at_lift_deg: float | None
    estimated_angle_at_lift_deg: float | None
    mean_angle_last_deg: float | None
    time_to_stable_s: float | None
    adjust_time_s: float | None
    true_angle_at_lift_deg: float | None
    true_angle_hold_deg: float | None
    true_angle_last_deg: float | None
    mode_switches: int
    max_theta_deg: float | None
    object_shift_m: float
    lifted: bool
    held: bool
    object_rise_m: float
    steps: int
    sim_time_s: float
    wall_time_s: float
    seed: int
    tick_times_s: dict[str, float] = field(default_factory=dict, compare=False)
    """Wall time the episode's loop spent in each part of its ticks (a bench figure, not the episode's)."""
    log: Path | None = None
    """The episode log written as it ran (EpisodeConfig.log), else None."""
    trajectory: Recording | None = field(default=None, repr=False, compare=False)
    _records: tuple[dict, tuple[dict, ...], tuple[dict, ...]] | None = field(default=None, repr=False, compare=False)

    def as_dict(self) -> dict[str, Any]:
        """The results as JSON has them (``reflexviz episode --json``, a study's rows): no trajectory."""
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("trajectory", "_records")}
        out["log"] = str(self.log) if self.log is not None else None
        return out

    def to_log(self, path: Path) -> Path:
        """Write the episode as an episode log (the same file EpisodeConfig.log would have had):
        it opens in ``reflexviz replay``, ``export`` and ``replay --verify``."""
        if self._records is None:
            raise ValueError("this episode was run with trajectory=False: run it again with a trajectory, or with "
                             "EpisodeConfig.log, to have its log")
        head, ticks, events = self._records
        log = EpisodeLog(Path(path), head)
        for t in ticks:
            log.tick(t)
        for e in events:
            log.event(e)
        log.close()
        return Path(path)


def run_episode(cfg: EpisodeConfig, sim: Simulation | None = None, initial: InitialState | None = None, *,
                trajectory: bool = True) -> EpisodeResult:
    """Run to an outcome (:class:`EpisodeResult`); failure is a named outcome, never an exception
    (a bad configuration is a ValueError before anything runs). ``trajectory``: keep every tick in
    memory (the result's ``trajectory`` and :meth:`EpisodeResult.to_log`); a study that needs only
    the results runs without."""
    t_wall = time.perf_counter()
    sim = sim or Simulation.for_scene(cfg.scene)
    params = validated(replace(cfg.controller, method=cfg.method))
    obj = parse_object(cfg.object, cfg.mass, cfg.friction)
    start = np.array(initial.object_position, dtype=float) if initial else default_pose(sim.robot.spec, obj).position
    backend = MujocoSim(sim.robot.spec, sim.robot, obj, cfg.sensor, cfg.seed, ObjectPose(start, np.deg2rad(cfg.yaw_deg)))
    q_start = np.array(initial.q, dtype=float) if initial else sim.robot.spec.home
    if initial and initial.sim_state is not None:
        backend.restore(initial.sim_state)
    elif initial:
        backend.reset(q_start)
    request = initial.request if initial else "reach"
    controller = ReflexController(sim.robot, sim.collision, params)
    if request == "reach":
        target = start + np.asarray(cfg.offset, dtype=float)
        target[2] = max(target[2], sim.robot.spec.table_height + REACH_CLEARANCE)  # keep the fingertips off the table
        first = Reach(target, then_grasp=True)
    else:
        first = Grasp()

    spec = sim.robot.spec
    outcome = Outcome(backend, float(start[2]), LIFT_SUCCESS * spec.lift_height)
    truth = TruthObserver(backend.simulation)
    measures = Measures(truth, backend.object_position, backend.control_period)
    if not (cfg.log or trajectory):  # a log and a trajectory record every tick's truth; the measures alone need fewer
        truth.when = measures.wants_truth
    loop = Loop(backend, controller, [truth, outcome, measures])
    head = plain(header(
        source="episode", backend="sim", scene=sim.robot.spec, object_spec=cfg.object, obj=obj, method=cfg.method,
        seed=cfg.seed, yaw_deg=cfg.yaw_deg, offset=cfg.offset if request == "reach" else None, params=params,
        sensor=cfg.sensor, object_start=start, q_start=q_start, request=request,
        sim_state=initial.sim_state if initial else None)) if cfg.log or trajectory else None
    log = EpisodeLog(cfg.log, head) if cfg.log else None
    ticks: list[dict] = []
    if head is not None:
        def record(tick: Tick) -> None:
            r = plain(tick_record(tick.observation, tick.command, tick.info, backend.object_position(),
                                  backend.object_quat(), truth.latest))
            if trajectory:
                ticks.append({"type": "tick", **r})
            if log:
                log.tick(r)

        loop.observers.append(record)
    changes = sorted(initial.changes, key=lambda c: c[0]) if initial else []
    requests: list = [first]
    end = backend.time + REACH_TIMEOUT + GRASP_TIMEOUT + spec.lift_height / spec.lift_speed + HOLD_TIME + 2.0
    while backend.time < end and not outcome.done:
        while changes and changes[0][0] <= backend.time:
            _, kind, values = changes.pop(0)
            if kind == "params":
                requests.append(SetParams(ControllerParams(**values)))
            else:
                backend.set_sensor(SensorParams(**values))
        loop.tick(requests)
        requests = []
    rise = float(backend.object_position()[2] - start[2])
    lifted = outcome.hold_start is not None and rise >= outcome.lift_mark
    result = EpisodeResult(
        method=cfg.method, object=cfg.object,
        outcome=outcome.outcome or ("lifted" if lifted else ("dropped" if outcome.hold_start is not None else "timeout")),
        stable=outcome.stable_time is not None and cfg.method != "vanilla",
        mean_angle_at_lift_deg=outcome.angle_at_lift, estimated_angle_at_lift_deg=outcome.estimated_angle_at_lift,
        mean_angle_last_deg=outcome.angle_at_lift if outcome.angle_at_lift is not None else outcome.last_angle,
        **measures.results(), lifted=bool(lifted), held=bool(outcome.held and lifted), object_rise_m=rise,
        steps=outcome.steps, sim_time_s=backend.time, wall_time_s=time.perf_counter() - t_wall, seed=cfg.seed,
        tick_times_s={**loop.times.as_dict(), "mujoco_step": backend.stepping_s},
        log=Path(cfg.log) if cfg.log else None)
    events = [plain({"result": {k: v for k, v in result.as_dict().items() if k != "log"}})]
    if log:
        log.event(events[0])
        log.close()
    if not trajectory:
        return result
    records = (head, tuple(ticks), tuple(events))
    return replace(result, trajectory=Recording.from_records(None, *records), _records=records)
