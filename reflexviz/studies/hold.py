"""A hold that holds: how far a lifted object creeps in the hand while the controller keeps holding.

:func:`hold_creep` runs an episode's reach, grasp and lift through the controller and the
simulation (as :func:`reflexviz.studies.episode.run_episode` does), then keeps holding for a
given simulated time and measures, from the simulator's truth (never fed to the controller),
the object's position in the palm frame against its value when the hold began, and, from the
controller's sensed contacts, whether every finger stayed in contact throughout.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from reflexviz.backends.mujoco_sim import MujocoSim, default_pose
from reflexviz.backends.objects import parse_object
from reflexviz.config import ControllerParams, SensorParams, validated
from reflexviz.control.controller import ReflexController
from reflexviz.control.requests import Reach
from reflexviz.grasp import Phase
from reflexviz.runtime.loop import Loop
from reflexviz.studies.episode import GRASP_TIMEOUT, REACH_TIMEOUT, Simulation

SAMPLE_S = 1.0  # the creep curve's spacing in simulated time
DROPPED_M = 0.02  # a slip this large is a drop: the hold stops there


@dataclass(frozen=True)
class HoldCreep:
    """One hold's creep. Distances in metres, times in simulated seconds; ``slip`` is the true
    object position in the palm frame minus its value at the hold's start."""

    object: str
    held: bool
    """The lift reached HOLDING (else the other figures are NaN / empty)."""
    hold_s: float
    """How long it held: the hold asked for, or until the slip passed DROPPED_M."""
    creep_m: float
    """The largest |slip| over the hold."""
    slip_end: np.ndarray
    """The slip at the hold's end (in the palm frame, the scene's palm site)."""
    height_start_m: float
    height_end_m: float
    """The object's true height (its centre's z; the table top is z = 0) at the hold's start and end."""
    contact_throughout: bool
    """Sensed contact on every finger on every tick of the hold."""
    rotation_deg: float
    """The object's largest turn in the palm frame over the hold."""
    tip_drift_m: float
    """The largest displacement of the fingertips' midpoint in the palm frame (the hand's own
    share of the slip: what remains is slip at the contacts)."""
    curve: list[tuple[float, float]] = field(default_factory=list)
    """(time into the hold, |slip|) every SAMPLE_S."""
    wall_s: float = 0.0
    """Wall time of the whole run (reach, grasp, lift and hold)."""
    hold_wall_s: float = 0.0
    """Wall time of the hold alone (its ratio to ``hold_s`` is the simulation's cost)."""

    def creep_over(self, t: float) -> float:
        """The largest |slip| within the first ``t`` seconds of the hold (from the curve)."""
        inside = [s for tt, s in self.curve if tt <= t + 1e-9]
        return max(inside) if inside else math.nan


def _palm_pose(sim: MujocoSim) -> tuple[np.ndarray, np.ndarray]:
    """The scene's palm site (the palm frame), from the simulator."""
    site = sim.model.site(sim.scene.palm_site).id
    return sim.data.site_xpos[site].copy(), sim.data.site_xmat[site].reshape(3, 3).copy()


def _in_palm(sim: MujocoSim) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The object's true position and rotation, and the fingertips' midpoint, in the palm frame."""
    p, R = _palm_pose(sim)
    R_obj = np.empty(9)
    mujoco.mju_quat2Mat(R_obj, sim.object_quat())
    tips = sim.data.site_xpos[sim.tip_sites].mean(axis=0)
    return R.T @ (sim.object_position() - p), R.T @ R_obj.reshape(3, 3), R.T @ (tips - p)


def hold_creep(object_spec: str, hold_s: float, *, seed: int = 0, controller: ControllerParams = ControllerParams(),
               sensor: SensorParams = SensorParams(), sim: Simulation | None = None,
               edit: Callable[[mujoco.MjModel], None] | None = None) -> HoldCreep:
    """Reach the object at its default place, grasp, lift and then hold for ``hold_s`` seconds
    of simulated time (or until the object has slipped DROPPED_M). ``edit`` may change the
    compiled model before the run: candidate contact settings for a measurement (the scene's
    own are the default)."""
    if not (hold_s > 0 and math.isfinite(hold_s)):
        raise ValueError(f"hold time {hold_s} s must be positive and finite")
    t_wall = time.perf_counter()
    sim = sim or Simulation.for_scene(None)
    obj = parse_object(object_spec)
    start = default_pose(sim.robot.spec, obj)
    backend = MujocoSim(sim.robot.spec, sim.robot, obj, sensor, seed, start)
    if edit is not None:
        edit(backend.model)
    ctrl = ReflexController(sim.robot, sim.collision, validated(controller))
    loop = Loop(backend, ctrl)
    target = start.position.copy()
    target[2] = max(target[2], 0.03)  # keep the fingertips off the table, as an episode does
    tick = loop.tick([Reach(target, then_grasp=True)])
    end = backend.time + REACH_TIMEOUT + GRASP_TIMEOUT + 6.0
    while backend.time < end and tick.info.phase not in (Phase.HOLDING, Phase.FAULT):
        tick = loop.tick()
    nan3 = np.full(3, np.nan)
    if tick.info.phase is not Phase.HOLDING:
        return HoldCreep(obj.spec, False, hold_s, math.nan, nan3, math.nan, math.nan, False, math.nan, math.nan,
                         wall_s=time.perf_counter() - t_wall)
    p0, R0, m0 = _in_palm(backend)
    z0 = float(backend.object_position()[2])
    creep, turn, drift, contact = 0.0, 0.0, 0.0, True
    period = backend.control_period  # the hold counted in whole control periods, as an episode's times are
    ticks, every = max(1, round(hold_s / period)), max(1, round(SAMPLE_S / period))
    curve, held, hold_wall = [(0.0, 0.0)], 0, time.perf_counter()
    while held < ticks and creep <= DROPPED_M:
        tick = loop.tick()
        held += 1
        contact = contact and bool(tick.info.in_contact.all())
        p, R, mid = _in_palm(backend)
        slip = float(np.linalg.norm(p - p0))
        creep, drift = max(creep, slip), max(drift, float(np.linalg.norm(mid - m0)))
        turn = max(turn, math.degrees(math.acos(np.clip((np.trace(R0.T @ R) - 1) / 2, -1.0, 1.0))))
        if held % every == 0:
            curve.append((held * period, slip))
    z1 = float(backend.object_position()[2])
    now = time.perf_counter()
    return HoldCreep(obj.spec, True, held * period, creep, p - p0, z0, z1, contact, turn, drift, curve,
                     now - t_wall, now - hold_wall)
