"""Recorded episodes as something to look at again: a log loaded into arrays, its frames
rebuilt on the episode's own MuJoCo model, and a check that a simulated log re-runs to
bit-identical states."""

from __future__ import annotations

import tempfile
from dataclasses import dataclass, replace
from pathlib import Path

import mujoco
import numpy as np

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
        self.robot_data = self.robot.create_data()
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
        kin = self.robot.kinematics(r.q[i], self.robot_data)
        m = self.robot.num_fingers
        touch = np.all(np.isfinite(r.contacts[i]), axis=1)
        phase = Phase(r.phase[i])
        info = StepInfo(phase, touch, r.contacts[i], r.normals[i], r.angles[i], r.theta[i],
                        np.nan_to_num(r.linear[i]), np.zeros((m, 3)))
        return Frame(
            tick=i, time=float(r.t[i]), phase=phase, info=info, q=r.q[i].copy(),
            body_xpos=d.xpos.copy(), body_xquat=d.xquat.copy(), palm=kin.palm_pose(), palm_target=None,
            tip_x=kin.x, tip_R=kin.R, object_position=r.object_position[i].copy(),
            probabilities=np.nan_to_num(r.probability[i]), forces=np.nan_to_num(r.force[i]), paused=True,
            control_rate_hz=0.0, realtime_factor=0.0, qp_time_us=0.0, episode=0, model=self.model,
            message=f"replay {r.path.name}: t = {r.t[i] - r.t[0]:.2f} s of {r.duration:.2f} s")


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
