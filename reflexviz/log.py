"""Episode logs (format ``reflexviz-episode/2``): one JSON header line, then one JSON line per
control tick, and events between them.

Line-delimited so that a log cut off by a crash is readable up to its last complete tick;
floats are written with repr, so a replay sees bit-identical values (NaN is written as null).

- Header (:func:`header`, the same shape for every writer): ``source`` (who wrote it),
  ``backend`` (sim or lcm), ``scene`` (its file), ``scene_name`` and ``scene_hash`` (the
  SHA-256 of the scene's files, :func:`reflexviz.robot.scene_hash`; absent in older logs), ``config`` (the episode as asked: object spec, method,
  reach offset, object yaw, seed), ``object`` (the parsed object), ``params``, ``sensor``,
  ``object_start``, ``q_start``, ``request`` (what opened the episode: reach or grasp,
  null when the writer does not know) and ``versions`` (of reflexviz and of MuJoCo, whose
  physics a re-run repeats bit for bit only at the same version; absent in older logs).
- Tick (:func:`tick_record`): time, joint positions, the commanded velocities, the mode,
  the tactile readings as named records, what the controller saw and decided, the QP status,
  the object's pose (for replay: the controller never sees it), ``estimated_angles`` (φ̂ᵢ at the
  averaged contacts the stability decision judged, null without its window), ``qp_iterations``
  (OSQP's, 0 when the unconstrained minimiser was feasible), and ``truth``, the simulator's
  contacts ``{"contacts": (m,3), "normals": (m,3), "angles": (m,)}`` (null rows where a tip does
  not touch the object; the whole record null on hardware).
- Event: a ``result`` at an episode's end; ``params``, ``sensor`` or ``closed`` with their time;
  ``outcome`` (:func:`outcome_event`) when a motion ended not as asked — ``dropped``,
  ``closed_on_nothing``, ``reach_blocked``, ``home_blocked``, ``open_blocked`` — with its ``message``.

:func:`read_log` also opens ``reflexviz-episode/1`` logs, turned into this shape as they are read.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from functools import cache
from importlib.metadata import version
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, Literal

import numpy as np

from reflexviz.control.signals import TactileReading
from reflexviz.robot.scene import SceneError, SceneSpec, find_scene, installed_scenes, scene_hash

if TYPE_CHECKING:  # a reader of logs needs none of these
    from reflexviz.backends.objects import ObjectSpec
    from reflexviz.backends.truth import ContactTruth
    from reflexviz.config import ControllerParams, SensorParams
    from reflexviz.control.controller import StepInfo
    from reflexviz.control.signals import Command, Observation

FORMAT = "reflexviz-episode/2"
FORMAT_V1 = "reflexviz-episode/1"
Source = Literal["episode", "app", "lcm-logger"]  # lcm-logger: an LCM log read as an episode
Request = Literal["reach", "grasp"]
_HEADER_KEYS = ("source", "backend", "scene", "config", "object", "params", "sensor", "object_start", "q_start", "request")
_CONFIG_KEYS = ("object", "method", "offset", "yaw_deg", "seed")


class LogError(ValueError):
    pass


def header(*, source: Source, backend: Literal["sim", "lcm"], scene: SceneSpec, object_spec: str, obj: ObjectSpec,
           method: str, seed: int, yaw_deg: float, offset: tuple[float, float, float] | None,
           params: ControllerParams, sensor: SensorParams, object_start: np.ndarray, q_start: np.ndarray,
           request: Request | None, sim_state: dict | None = None) -> dict:
    """The header every writer puts first: what is needed to rebuild the scene and, for a
    simulated log, to run the episode again from the same state (``sim_state``: the
    simulation's snapshot when the episode began mid-session, as the app's do). It reads no
    file: a session opens a log inside a control tick (reading the scene's files and the
    packages' metadata there took 12–20 ms, the longest period of a robot's soak)."""
    return {"format": FORMAT, "source": source, "backend": backend, "scene": str(scene.path),
            "scene_name": scene.name, "scene_hash": scene.hash,
            "config": {"object": object_spec, "method": method, "offset": offset, "yaw_deg": yaw_deg, "seed": seed},
            "object": asdict(obj) if obj is not None else None, "params": asdict(params), "sensor": asdict(sensor),
            "object_start": object_start, "q_start": q_start, "request": request, "sim_state": sim_state,
            "versions": versions()}


def versions() -> dict[str, str]:
    """What a re-run must match to repeat a simulated log bit for bit: the physics (MuJoCo's
    results change in the last bits between releases: 4.0.1 → 4.1.0 moved a finger joint by
    1e-20 rad in one period) and the controller. A new dict each call, from metadata read once
    per process (6 ms a package)."""
    return dict(_versions())


@cache
def _versions() -> tuple[tuple[str, str], ...]:
    return (("reflexviz", version("reflexviz")), ("mujoco", version("mujoco")))


def tactile_record(r: TactileReading) -> dict:
    return {"stamp": r.stamp, "probability": r.probability, "point_tip": r.point_tip, "force": r.force}


def truth_record(truth: ContactTruth | None) -> dict | None:
    """The simulator's contacts at a tick (null on hardware): NaN rows where a tip does not touch."""
    if truth is None:
        return None
    return {"contacts": truth.contacts, "normals": truth.normals, "angles": truth.angles}


def tick_record(obs: Observation, command: Command, info: StepInfo, object_position: np.ndarray,
                object_quat: np.ndarray, truth: ContactTruth | None = None) -> dict:
    """One tick: what the controller saw, decided and commanded, where the object was, and
    (in simulation) the true contacts at the state the controller observed."""
    return {"t": obs.stamp, "q": obs.q, "qdot_cmd": command.qdot, "phase": info.phase.value,
            "tactile": [tactile_record(r) for r in obs.tactile],
            "contacts": info.contacts, "normals": info.normals, "angles": info.angles,
            "theta": info.sensing_angles, "linear": info.linear, "qp": info.qp_status,
            "qp_iterations": info.qp_iterations, "estimated_angles": info.estimated_angles,
            "object": object_position, "object_quat": object_quat, "truth": truth_record(truth)}


def outcome_event(t: float, outcome: str, message: str) -> dict:
    """The event of a motion that ended not as asked (the controller's ``outcome`` and ``reason``)."""
    return {"t": t, "outcome": outcome, "message": message}


def _float(v: float | None) -> float:
    return np.nan if v is None else float(v)


def readings(tick: dict) -> tuple[TactileReading, ...]:
    """A tick record's tactile readings as the controller received them."""
    return tuple(TactileReading(_float(r["stamp"]), _float(r["probability"]),
                                np.array([_float(v) for v in r["point_tip"]]), _float(r["force"]))
                 for r in tick["tactile"])


def plain(x: Any) -> Any:
    """``x`` as the log writes it: arrays as lists, NaN as None (JSON has no NaN), paths as strings."""
    if isinstance(x, np.ndarray):
        return [plain(v) for v in x.tolist()] if x.ndim else plain(x.item())
    if isinstance(x, (list, tuple)):
        return [plain(v) for v in x]
    if isinstance(x, dict):
        return {k: plain(v) for k, v in x.items()}
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if np.isfinite(v) else None  # JSON has no NaN: None reads back as NaN
    if isinstance(x, Path):
        return str(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    return x


class EpisodeLog:
    """Writes a log as the episode runs (flushed every line); its first line is ``head``, given
    here or, by a writer that opens the file first, to :meth:`header`."""

    def __init__(self, path: Path, head: dict | None = None):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f: IO[str] = self.path.open("w")
        self.ticks = 0
        if head is not None:
            self.header(head)

    def header(self, head: dict) -> None:
        self._write(head)

    def _write(self, record: dict) -> None:
        self._f.write(json.dumps(plain(record), allow_nan=False) + "\n")
        self._f.flush()

    def tick(self, record: dict) -> None:
        self._write({"type": "tick", **record})
        self.ticks += 1

    def event(self, record: dict) -> None:
        self._write({"type": "event", **record})

    @property
    def closed(self) -> bool:
        return self._f.closed

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()


def _v1_header(h: dict) -> dict:
    """A ``/1`` header in the ``/2`` shape. The episode wrote its whole EpisodeConfig as "config"
    (controller and sensor inside, no q_start: the scene's home); the app wrote its own keys."""
    c = h["config"]
    app = c.get("source") == "app"
    return {"format": FORMAT, "source": "app" if app else "episode", "backend": h.get("backend", "sim"),
            "scene": h["scene"],
            "config": {"object": c["object"], "method": c["method"], "offset": None if app else c["offset"],
                       "yaw_deg": c["yaw_deg"], "seed": c["seed"]},
            "object": h["object"], "params": h["params"], "sensor": h["sensor"] if app else c["sensor"],
            "object_start": h["object_start"], "q_start": h.get("q_start"), "request": None if app else "reach"}


def _v1_tick(t: dict) -> dict:
    """A ``/1`` tick: tactile was positional, [stamp, probability, x, y, z, force]."""
    tactile = [{"stamp": r[0], "probability": r[1], "point_tip": r[2:5], "force": r[5]} for r in t["tactile"]]
    return {**t, "tactile": tactile, "truth": None}


def _logged_scene(head: dict, scene: str | Path | None, path: Path) -> str:
    """The scene file to read a log against: ``scene`` when given (a path or an installed
    scene's name); else the file the log names where it exists; else this installation's scene
    of that file's name, or of the logged scene's name (a log written in another checkout or
    environment)."""
    if scene is not None:
        try:
            return str(find_scene(scene))
        except SceneError as e:
            raise LogError(f"{path}: --scene {e}") from None
    logged = Path(str(head["scene"]))
    if logged.is_file():
        return str(logged)
    installed = installed_scenes()
    for name in (logged.stem, head.get("scene_name")):
        if name in installed:
            return str(installed[name])
    return str(logged)


def scene_mismatch(head: dict) -> str:
    """"" when the scene a log is read against has the hash the log recorded (or the log
    recorded none); else what differs, for a warning: the robot or world may have changed."""
    logged = head.get("scene_hash")
    if not logged:
        return ""
    try:
        now = scene_hash(head["scene"])
    except (SceneError, OSError, ValueError) as e:
        return f"the log's scene cannot be read ({e})"
    if now == logged:
        return ""
    return (f"the scene {head['scene']} is not the one the log was written with (its files hash to "
            f"{now[:12]}…, the log's to {logged[:12]}…): the replay shows the log's joint angles on this scene's robot")


def read_log(path: Path, scene: str | Path | None = None) -> tuple[dict, list[dict], list[dict]]:
    """Header, ticks and events in the ``/2`` shape (a ``/1`` log is converted). A truncated last
    line is dropped; anything else malformed, or a log without a single tick, is a LogError.
    ``head["scene"]`` is the scene file found for it (:func:`_logged_scene`; ``scene`` overrides)."""
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except OSError as e:
        raise LogError(f"{path}: cannot read episode log: {e}") from e
    if not lines:
        raise LogError(f"{path}: empty file, not an episode log")
    records = []
    for k, line in enumerate(lines):
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError as e:
            if k == len(lines) - 1:
                break  # the tick being written when the writer stopped
            raise LogError(f"{path}: line {k + 1} is not valid JSON: {e}") from e
    head = records[0] if records else {}
    version = head.get("format") if isinstance(head, dict) else None
    if version not in (FORMAT, FORMAT_V1):
        raise LogError(f"{path}: not a reflexviz episode log (first line must have format {FORMAT!r} or {FORMAT_V1!r})")
    ticks = [r for r in records[1:] if isinstance(r, dict) and r.get("type") == "tick"]
    events = [r for r in records[1:] if isinstance(r, dict) and r.get("type") == "event"]
    if not ticks:
        raise LogError(f"{path}: a header but no complete control tick (the episode ended before its first tick): nothing to replay")
    if version == FORMAT_V1:
        try:
            head, ticks = _v1_header(head), [_v1_tick(t) for t in ticks]
        except (KeyError, TypeError, IndexError) as e:
            raise LogError(f"{path}: a {FORMAT_V1} record is malformed ({type(e).__name__}: {e})") from None
    config = head.get("config") if isinstance(head.get("config"), dict) else {}
    missing = [k for k in _HEADER_KEYS if k not in head] + [f"config.{k}" for k in _CONFIG_KEYS if k not in config]
    if missing:
        raise LogError(f"{path}: the header has no {', '.join(missing)}")
    head["scene"] = _logged_scene(head, scene, path)
    return head, ticks, events
