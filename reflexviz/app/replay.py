"""Recorded episodes as something to look at again: a log loaded into arrays, its frames
rebuilt on the episode's own MuJoCo model, what its plots and its list entry show, and a check
that a simulated log re-runs to bit-identical states."""

from __future__ import annotations

import tempfile
from dataclasses import dataclass, replace
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from reflexviz.runtime.history import PlotSeries
from reflexviz.runtime.session import Frame
from reflexviz.backends.mujoco_sim import OBJECT_BODY, build_model
from reflexviz.backends.objects import parse_object
from reflexviz.control.controller import Phase, StepInfo
from reflexviz.log import LogError, read_log
from reflexviz.robot import RobotModel, load_scene


def _array(ticks: list[dict], key: str, shape: tuple[int, ...]) -> np.ndarray:
    """A per-tick field as floats (None → NaN); missing in older logs → NaN."""
    out = np.full((len(ticks), *shape), np.nan)
    for i, t in enumerate(ticks):
        v = t.get(key)
        if v is not None:
            out[i] = np.array(v, dtype=float).reshape(shape)  # JSON null inside reads as NaN
    return out


@dataclass
class Recording:
    """One episode log as arrays (index = control tick)."""

    path: Path
    header: dict
    events: list[dict]
    t: np.ndarray
    q: np.ndarray
    phase: list[str]
    contacts: np.ndarray
    normals: np.ndarray
    angles: np.ndarray
    theta: np.ndarray
    linear: np.ndarray
    qdot_cmd: np.ndarray
    object_position: np.ndarray
    object_quat: np.ndarray
    probability: np.ndarray
    force: np.ndarray

    @staticmethod
    def load(path: Path) -> "Recording":
        """Read a log (LogError names the file and what is wrong; a cut-off last line is dropped)."""
        path = Path(path)
        header, ticks, events = read_log(path)
        if not ticks:
            raise LogError(f"{path}: the log has no complete control tick to replay")
        try:
            n = len(ticks[0]["q"])
            m = len(ticks[0]["tactile"])
            tactile = np.array([t["tactile"] for t in ticks], dtype=float)
            rec = Recording(
                path=path, header=header, events=events,
                t=np.array([t["t"] for t in ticks], dtype=float),
                q=_array(ticks, "q", (n,)), phase=[t["phase"] for t in ticks],
                contacts=_array(ticks, "contacts", (m, 3)), normals=_array(ticks, "normals", (m, 3)),
                angles=_array(ticks, "angles", (m,)), theta=_array(ticks, "theta", (m,)),
                linear=_array(ticks, "linear", (m, 3)), qdot_cmd=_array(ticks, "qdot_cmd", (n,)),
                object_position=_array(ticks, "object", (3,)), object_quat=_array(ticks, "object_quat", (4,)),
                probability=tactile[:, :, 1], force=tactile[:, :, 5],
            )
        except (KeyError, TypeError, ValueError, IndexError) as e:
            raise LogError(f"{path}: a tick record is malformed ({type(e).__name__}: {e})") from None
        for p in rec.phase:
            if p not in {ph.value for ph in Phase}:
                raise LogError(f"{path}: unknown mode {p!r} in a tick record")
        if not np.all(np.isfinite(rec.q)):
            raise LogError(f"{path}: a tick record has a non-finite joint position")
        return rec

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    def index_at(self, t: float) -> int:
        """The last tick at or before time ``t`` (seconds from the first tick)."""
        return int(np.clip(np.searchsorted(self.t - self.t[0], t, side="right") - 1, 0, len(self.t) - 1))

    @property
    def method(self) -> str:
        c = self.header.get("config", {})
        return str(c.get("method", self.header.get("params", {}).get("method", "?")))

    @property
    def param_marks(self) -> list[tuple[float, dict]]:
        """Parameter changes during the episode: (time from the first tick, the new params)."""
        return [(float(e["t"]) - float(self.t[0]), e["params"]) for e in self.events if "params" in e and "t" in e]

    def mean_angle_deg(self) -> np.ndarray:
        return np.degrees(np.mean(self.angles, axis=1))


class ReplayScene:
    """The episode's MuJoCo model (its scene and its object) posed at any tick."""

    def __init__(self, rec: Recording):
        self.rec = rec
        scene = rec.header.get("scene")
        try:
            self.spec = load_scene(Path(scene) if scene else None)
        except ValueError as e:
            raise LogError(f"{rec.path}: the log's scene cannot be loaded: {e}") from None
        obj_spec = rec.header.get("config", {}).get("object")
        obj = None
        if obj_spec and rec.header.get("config", {}).get("backend", rec.header.get("backend")) != "lcm":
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
        self.robot.update(r.q[i])
        kin = self.robot.fingertips()
        m = self.robot.num_fingers
        touch = np.all(np.isfinite(r.contacts[i]), axis=1)
        phase = Phase(r.phase[i])
        info = StepInfo(phase, touch, r.contacts[i], r.normals[i], r.angles[i], r.theta[i],
                        np.nan_to_num(r.linear[i]), np.zeros((m, 3)))
        return Frame(
            tick=i, time=float(r.t[i]), phase=phase, info=info, q=r.q[i].copy(),
            body_xpos=d.xpos.copy(), body_xquat=d.xquat.copy(), palm=pin.SE3(self.robot.palm_pose()), palm_target=None,
            tip_x=kin.x.copy(), tip_R=kin.R.copy(), object_position=r.object_position[i].copy(),
            probabilities=np.nan_to_num(r.probability[i]), forces=np.nan_to_num(r.force[i]), paused=True,
            control_rate_hz=0.0, realtime_factor=0.0, qp_time_us=0.0, episode=0, model=self.model)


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
                      marks=tuple(tm for tm, _ in rec.param_marks))


def outcome(rec: Recording) -> str:
    """How the episode ended: its result (episode and study logs), else lifted once it held,
    else why its recording ended (app logs), else its last mode."""
    for e in reversed(rec.events):
        if isinstance(e.get("result"), dict) and "outcome" in e["result"]:
            return str(e["result"]["outcome"])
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


def verify_replay(path: Path) -> tuple[bool, str]:
    """Re-run a simulated episode log (``reflexviz episode`` / ``study``) from its header and compare
    every recorded joint position bit for bit. Returns (identical, a one-line report)."""
    from reflexviz.studies.episode import config_from_header, run_episode

    rec = Recording.load(path)
    try:
        cfg = config_from_header(rec.header)
    except (KeyError, TypeError, ValueError) as e:
        raise LogError(f"{path}: not a simulated episode log that can be re-run ({e})") from None
    with tempfile.TemporaryDirectory() as tmp:
        again_path = Path(tmp) / "again.jsonl"
        run_episode(replace(cfg, log=again_path))
        again = Recording.load(again_path)
    if len(again.t) != len(rec.t):
        return False, f"{len(rec.t)} ticks recorded, {len(again.t)} on re-running"
    diff = np.flatnonzero(np.any(again.q != rec.q, axis=1))
    if diff.size:
        i = int(diff[0])
        return False, f"first difference at tick {i} (t = {rec.t[i]:.3f} s): max |Δq| = {np.max(np.abs(again.q[i] - rec.q[i])):.3g}"
    return True, f"{len(rec.t)} ticks re-run: every joint position identical, bit for bit"
