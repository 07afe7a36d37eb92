"""One reflexive-grasp episode in simulation: reach (Sec. IV-C), close, adjust, lift, hold."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from reflexviz.backends.mujoco_sim import OBJECT_XY, MujocoSim, ObjectPose
from reflexviz.backends.objects import parse_object
from reflexviz.config import ControllerParams, Method, SensorParams, validated
from reflexviz.control.controller import Phase, ReflexController
from reflexviz.log import EpisodeLog, Request, header, tick_record
from reflexviz.robot import CollisionModel, RobotModel, load_scene

REACH_TIMEOUT = 6.0
GRASP_TIMEOUT = 12.0
CONTACT_TIMEOUT = 5.0
HOLD_TIME = 2.0
QP_FAIL_TIMEOUT = 0.5
LIFT_SUCCESS = 0.08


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
    OBJECT_XY, reach then grasp): a recorded log's start, to run it again."""

    q: np.ndarray
    object_position: np.ndarray
    request: Request = "reach"
    """"grasp": close from ``q`` without reaching, as the app's Reflexive grasp does."""


@dataclass
class Simulation:
    """Everything one episode needs, built once (reusable across episodes of one scene)."""

    robot: RobotModel
    collision: CollisionModel

    @staticmethod
    def for_scene(path: Path | None) -> "Simulation":
        robot = RobotModel(load_scene(path))
        return Simulation(robot, CollisionModel(robot))


def run_episode(cfg: EpisodeConfig, sim: Simulation | None = None, initial: InitialState | None = None) -> dict:
    """Run to an outcome; failure is a named outcome, never an exception."""
    t_wall = time.perf_counter()
    sim = sim or Simulation.for_scene(cfg.scene)
    params = validated(replace(cfg.controller, method=cfg.method))
    obj = parse_object(cfg.object, cfg.mass, cfg.friction)
    backend = MujocoSim(sim.robot.spec, sim.robot, obj, cfg.sensor, cfg.seed)
    start = np.array(initial.object_position, dtype=float) if initial else np.array([*OBJECT_XY, obj.half_height()])
    q_start = np.array(initial.q, dtype=float) if initial else sim.robot.spec.home
    request = initial.request if initial else "reach"
    backend.reset(q_start, ObjectPose(start, np.deg2rad(cfg.yaw_deg)))
    controller = ReflexController(sim.robot, sim.collision, params)
    if request == "reach":
        target = start + np.asarray(cfg.offset, dtype=float)
        target[2] = max(target[2], 0.03)  # keep the fingertips off the table
        controller.reach(target, then_grasp=True)
    else:
        controller.request("grasp")

    log = EpisodeLog(cfg.log, header(
        source="episode", backend="sim", scene=sim.robot.spec.path, object_spec=cfg.object, obj=obj, method=cfg.method,
        seed=cfg.seed, yaw_deg=cfg.yaw_deg, offset=cfg.offset if request == "reach" else None, params=params,
        sensor=cfg.sensor, object_start=start, q_start=q_start, request=request)) if cfg.log else None
    outcome, stable_time, angle_at_lift, held, last_angle = "", None, None, True, None
    phase_start, last_contact, qp_fail_since, had_contact = 0.0, 0.0, None, False
    steps, prev_phase = 0, Phase.IDLE
    hold_start = None
    limit = REACH_TIMEOUT + GRASP_TIMEOUT + 6.0
    while backend.time < limit:
        obs = backend.observe()
        try:
            command, info = controller.step(obs)
        except ValueError as e:
            outcome = f"fault: {e}"
            break
        backend.apply(command)
        steps += 1
        t = obs.stamp
        if info.phase is not prev_phase:
            phase_start = t
            if info.phase is Phase.LIFTING:
                angle_at_lift = float(np.degrees(info.mean_angle)) if np.all(np.isfinite(info.angles)) else None
                stable_time = t
        prev_phase = info.phase
        if info.in_contact.any():
            had_contact, last_contact = True, t
        if info.in_contact.all() and info.phase in (Phase.CLOSING, Phase.ADJUSTING, Phase.STABLE):
            last_angle = math.degrees(info.mean_angle)
        if log:
            log.tick(tick_record(obs, command, info, backend.object_position(), backend.object_quat()))
        qp_fail_since = None if info.qp_status in ("solved", "hold") else (qp_fail_since if qp_fail_since is not None else t)
        if qp_fail_since is not None and t - qp_fail_since > QP_FAIL_TIMEOUT:
            outcome = "qp_infeasible"
            break
        if info.phase is Phase.REACHING and t > REACH_TIMEOUT:
            outcome = "unreachable"
            break
        if info.phase in (Phase.CLOSING, Phase.ADJUSTING):
            if not had_contact and t - phase_start > CONTACT_TIMEOUT:
                outcome = "no_contact"
                break
            if had_contact and not info.in_contact.any() and t - last_contact > CONTACT_TIMEOUT:
                outcome = "contact_lost"
                break
            if stable_time is None and t > REACH_TIMEOUT + GRASP_TIMEOUT:
                outcome = "not_stable"
                break
        if info.phase is Phase.HOLDING:
            hold_start = hold_start if hold_start is not None else t
            if backend.object_position()[2] - start[2] < LIFT_SUCCESS:
                held = False  # "held" means never dropped: above the lift mark all through the hold
            if t - hold_start >= HOLD_TIME:
                break
        backend.advance()
    rise = float(backend.object_position()[2] - start[2])
    lifted = hold_start is not None and rise >= LIFT_SUCCESS
    if not outcome:
        outcome = "lifted" if lifted else ("dropped" if hold_start is not None else "timeout")
    result = {
        "method": cfg.method,
        "object": cfg.object,
        "outcome": outcome,
        "stable": stable_time is not None and cfg.method != "vanilla",
        "time_to_stable_s": stable_time,
        "mean_angle_at_lift_deg": angle_at_lift,
        "mean_angle_last_deg": angle_at_lift if angle_at_lift is not None else last_angle,
        "lifted": bool(lifted),
        "held": bool(held and lifted),
        "object_rise_m": rise,
        "steps": steps,
        "sim_time_s": backend.time,
        "wall_time_s": time.perf_counter() - t_wall,
        "seed": cfg.seed,
    }
    if log:
        log.event({"result": result})
        log.close()
        result["log"] = str(cfg.log)
    return result
