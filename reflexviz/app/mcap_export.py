"""An episode as an MCAP file that Foxglove opens with no reflexviz installed, and the channels
and messages of the live stream (:mod:`reflexviz.app.foxglove_live`): one :class:`FoxgloveScene`
builds both, a tick's messages from a :class:`TickState` (a log's tick or a live frame).

The 3D scene uses Foxglove's well-known schemas (protobuf, their descriptors embedded in the
file): ``/tf`` holds every body's pose as ``foxglove.FrameTransforms`` (``world`` → body name, one
message per tick); ``/scene/robot`` and ``/scene/object`` are ``foxglove.SceneUpdate`` entities,
sent once (live: to each new subscriber), locked to those frames (each geom's surface as a
triangle list, as the app draws it);
``/overlays/contacts``, ``/overlays/normals``, ``/overlays/contact_line`` and ``/overlays/arcs``
are ``SceneUpdate`` entities in ``world`` at every tick — what the controller sensed: cᵢ, nᵢ, the
contact line and the angle arcs φᵢ (eq. 10), green below the threshold and red above, as in the
app — and, for a simulated log, ``/overlays/true_contacts`` (the simulator's contacts and normals).
The time series are JSON channels with a JSON schema, for Foxglove's plots: ``/tactile`` (each
tip's reading), ``/angles`` (φᵢ and ½Σφᵢ sensed, averaged as the stability decision judged them,
and true, in degrees, beside the threshold in force), ``/mode``, ``/qp`` (status, iterations, the
commanded joint velocities), ``/joints`` (q) and ``/events`` (parameter changes, outcomes, the
result). Log time is the episode's own clock (simulated time, or the robot's for an LCM log).
The log's header is the file's ``reflexviz`` metadata record.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import mujoco
import numpy as np
from foxglove import messages as fg
from mcap.writer import Writer

from reflexviz.app.overlays import (ARC_RADIUS, CONTACT, LINE, NORMAL, NORMAL_LENGTH, angle_colour, arc_points,
                                    dashed_segments, turned)
from reflexviz.app.replay import ReplayScene, params_at
from reflexviz.app.scene_view import COLLISION_GROUP, geom_mesh
from reflexviz.app.truth_overlay import COLOUR as TRUTH_COLOUR
from reflexviz.backends.mujoco_sim import OBJECT_BODY
from reflexviz.backends.truth import ContactTruth
from reflexviz.log import plain
from reflexviz.recording import Recording
from reflexviz.robot import SceneSpec
from reflexviz.runtime.session import Frame

PROFILE = "reflexviz"
CONTACT_RADIUS = 0.004  # m, as the app's contact markers
OBJECT_ALPHA = 0.5  # the object translucent, so that the overlays inside it show
JSON_CHANNELS: dict[str, dict[str, Any]] = {  # topic: the JSON schema of its messages
    "/tactile": {"t": "number", "tips": "array"},
    "/angles": {"t": "number", "sensed_deg": "array", "sensed_mean_deg": "number", "averaged_deg": "array",
                "averaged_mean_deg": "number", "true_deg": "array", "true_mean_deg": "number",
                "stable_threshold_deg": "number"},
    "/mode": {"t": "number", "mode": "string"},
    "/qp": {"t": "number", "status": "string", "iterations": "number", "qdot_cmd": "array",
            "max_abs_qdot_cmd": "number"},
    "/joints": {"t": "number", "q": "array"},
    "/events": {"t": "number", "event": "object"},
}
SCENE_TOPICS = ("/scene/robot", "/scene/object", "/overlays/contacts", "/overlays/normals", "/overlays/contact_line",
                "/overlays/arcs", "/overlays/true_contacts")


def _json_schema(topic: str) -> bytes:
    kinds = JSON_CHANNELS[topic]
    props = {k: {"type": [v, "null"]} if v == "number" else {"type": v} for k, v in kinds.items()}
    return json.dumps({"title": f"reflexviz{topic.replace('/', '.')}", "type": "object", "properties": props}).encode()


def _time(t: float) -> tuple[int, fg.Timestamp]:
    ns = max(0, round(t * 1e9))
    return ns, fg.Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)


def _colour(rgb: tuple[int, int, int], alpha: float = 1.0) -> fg.Color:
    return fg.Color(r=rgb[0] / 255, g=rgb[1] / 255, b=rgb[2] / 255, a=alpha)


def _point(p: np.ndarray) -> fg.Point3:
    return fg.Point3(x=float(p[0]), y=float(p[1]), z=float(p[2]))


def _quat(wxyz: np.ndarray) -> fg.Quaternion:
    return fg.Quaternion(x=float(wxyz[1]), y=float(wxyz[2]), z=float(wxyz[3]), w=float(wxyz[0]))


def _pose(position: np.ndarray, wxyz: np.ndarray = np.array([1.0, 0.0, 0.0, 0.0])) -> fg.Pose:
    return fg.Pose(position=fg.Vector3(x=float(position[0]), y=float(position[1]), z=float(position[2])),
                   orientation=_quat(wxyz))


def x_to(direction: np.ndarray) -> np.ndarray:
    """The unit quaternion (w, x, y, z) turning +x onto ``direction`` (a Foxglove arrow points along +x)."""
    d = direction / np.linalg.norm(direction)
    if d[0] < -1 + 1e-12:
        return np.array([0.0, 0.0, 0.0, 1.0])  # half a turn about z
    q = np.array([1.0 + d[0], 0.0, -d[2], d[1]])  # (1 + x·d, x × d)
    return q / np.linalg.norm(q)


def _geom_colour(model: mujoco.MjModel, g: int) -> tuple[tuple[int, int, int], float]:
    mat = model.geom_matid[g]
    rgba = model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[g]
    return tuple(int(255 * c) for c in rgba[:3]), float(rgba[3])  # type: ignore[return-value]


def body_name(model: mujoco.MjModel, b: int) -> str:
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}"


def _body_entity(model: mujoco.MjModel, b: int, shown: set[int], stamp: fg.Timestamp, alpha: float | None) -> fg.SceneEntity | None:
    """A body's visible geoms as triangle lists in its own frame (the frame follows ``/tf``)."""
    triangles = []
    for g in np.flatnonzero(model.geom_bodyid == b):
        if model.geom_group[g] >= COLLISION_GROUP and g not in shown:
            continue
        mesh = geom_mesh(model, int(g), fine=False)
        if mesh is None:
            continue
        rgb, a = _geom_colour(model, int(g))
        triangles.append(fg.TriangleListPrimitive(
            pose=_pose(model.geom_pos[g], model.geom_quat[g]), points=[_point(v) for v in mesh.vertices],
            indices=[int(i) for i in mesh.faces.ravel()], color=_colour(rgb, a if alpha is None else min(a, alpha))))
    if not triangles:
        return None
    name = body_name(model, b)
    return fg.SceneEntity(timestamp=stamp, frame_id=name, id=name, frame_locked=True, triangles=triangles)


def _entity(stamp: fg.Timestamp, id: str, **primitives) -> fg.SceneEntity:
    return fg.SceneEntity(timestamp=stamp, frame_id="world", id=id, **primitives)


def contact_entities(c: np.ndarray, n: np.ndarray, phi: np.ndarray, threshold_deg: float,
                     stamp: fg.Timestamp) -> dict[str, list[fg.SceneEntity]]:
    """The sensed overlays of one tick by topic: contacts, normals (arrows along nᵢ), the contact
    line (dashed between two tips, a loop between more) and the arcs φᵢ from nᵢ toward the others."""
    m = len(c)
    touch = np.all(np.isfinite(c), axis=1) & np.all(np.isfinite(n), axis=1)
    spheres = [fg.SpherePrimitive(pose=_pose(c[i]), size=fg.Vector3(x=2 * CONTACT_RADIUS, y=2 * CONTACT_RADIUS,
                                                                  z=2 * CONTACT_RADIUS), color=_colour(CONTACT))
               for i in range(m) if touch[i]]
    arrows = [fg.ArrowPrimitive(pose=_pose(c[i], x_to(n[i])), shaft_length=0.75 * NORMAL_LENGTH, shaft_diameter=0.0015,
                                head_length=0.25 * NORMAL_LENGTH, head_diameter=0.004, color=_colour(NORMAL))
              for i in range(m) if touch[i]]
    lines, arcs = [], []
    if touch.all() and m >= 2:
        pts = dashed_segments(c[0], c[1]).reshape(-1, 3) if m == 2 else np.vstack([c, c[:1]])
        kind = fg.LinePrimitiveLineType.LineList if m == 2 else fg.LinePrimitiveLineType.LineStrip
        lines.append(fg.LinePrimitive(type=kind, thickness=2.0, scale_invariant=True, points=[_point(p) for p in pts],
                                      color=_colour(LINE)))
        for i in range(m):
            if not math.isfinite(float(phi[i])):
                continue
            others = (np.sum(c, axis=0) - c[i]) / (m - 1)
            pts = arc_points(c[i], n[i], turned(n[i], others - c[i], float(phi[i])), ARC_RADIUS)
            arcs.append(fg.LinePrimitive(type=fg.LinePrimitiveLineType.LineStrip, thickness=4.0, scale_invariant=True,
                                         points=[_point(p) for p in pts],
                                         color=_colour(angle_colour(float(phi[i]), math.radians(threshold_deg)))))
    return {"/overlays/contacts": [_entity(stamp, "contacts", spheres=spheres)],
            "/overlays/normals": [_entity(stamp, "normals", arrows=arrows)],
            "/overlays/contact_line": [_entity(stamp, "contact_line", lines=lines)],
            "/overlays/arcs": [_entity(stamp, "arcs", lines=arcs)]}


def _true_entity(truth: ContactTruth, stamp: fg.Timestamp) -> fg.SceneEntity:
    c, n = truth.contacts, truth.normals
    touch = np.all(np.isfinite(c), axis=1) & np.all(np.isfinite(n), axis=1)
    colour = _colour(TRUTH_COLOUR, 0.6)
    return _entity(stamp, "true_contacts",
                   spheres=[fg.SpherePrimitive(pose=_pose(c[k]), size=fg.Vector3(x=0.009, y=0.009, z=0.009), color=colour)
                            for k in np.flatnonzero(touch)],
                   lines=[fg.LinePrimitive(type=fg.LinePrimitiveLineType.LineList, thickness=1.0, scale_invariant=True,
                                           points=[_point(c[k]), _point(c[k] + NORMAL_LENGTH * n[k])], color=colour)
                          for k in np.flatnonzero(touch)])


def _degrees(x: np.ndarray) -> Any:
    return plain(np.degrees(x))


def _mean_degrees(x: np.ndarray) -> float | None:
    v = float(np.degrees(np.mean(x)))
    return v if math.isfinite(v) else None


def _json(record: dict) -> bytes:
    return json.dumps(plain(record), allow_nan=False).encode()


def event_message(t: float, event: dict) -> bytes:
    """An ``/events`` message: a parameter change, an outcome or an episode's result at ``t``."""
    return _json({"t": t, "event": event})


@dataclass(frozen=True)
class TickState:
    """What one tick's messages are built from: a log's tick (:func:`logged_tick`) or a live
    frame (:func:`frame_tick`). NaN where the source has no value (null in the JSON channels)."""

    t: float  # s: the source's clock (simulated time, or the robot's)
    q: np.ndarray  # (n,) joint positions
    phase: str  # the controller's mode
    body_xpos: np.ndarray  # (nbody, 3) MuJoCo body positions
    body_xquat: np.ndarray  # (nbody, 4) wxyz
    contacts: np.ndarray  # (m, 3) the sensed cᵢ in the world
    normals: np.ndarray  # (m, 3) nᵢ
    angles: np.ndarray  # (m,) φᵢ (eq. 10), rad
    estimated_angles: np.ndarray  # (m,) φ̂ᵢ at the averaged contacts, as the stability decision judged them
    truth: ContactTruth | None  # the simulator's contacts (None on a robot)
    probability: np.ndarray  # (m,) each tip's reading
    force: np.ndarray
    stamp: np.ndarray
    point_tip: np.ndarray  # (m, 3)
    qp_status: str
    qp_iterations: float
    qdot_cmd: np.ndarray  # (n,) the commanded joint velocities
    threshold_deg: float  # the stable threshold in force


def logged_tick(rec: Recording, scene: ReplayScene, i: int) -> TickState:
    """Tick ``i`` of a recorded episode, its bodies posed on the episode's model, under the threshold it ran with."""
    frame = scene.frame(i)
    t = float(rec.t[i])
    threshold = float(params_at(rec, t - float(rec.t[0])).get("stable_threshold_deg", math.nan))
    return TickState(t, rec.q[i], rec.phase[i], frame.body_xpos, frame.body_xquat, rec.contacts[i], rec.normals[i],
                     rec.angles[i], rec.estimated_angles[i], rec.truth_at(i), rec.probability[i], rec.force[i],
                     rec.stamp[i], rec.point_tip[i], rec.qp_status[i], float(rec.qp_iterations[i]), rec.qdot_cmd[i],
                     threshold)


def frame_tick(frame: Frame, threshold_deg: float) -> TickState:
    """A live frame (a session's, a control process's or a replay's) as a tick. A frame carries no
    commanded velocities and no reading's stamp or tip point: those are NaN (the log has them)."""
    info, m, n = frame.info, frame.robot.num_fingers, len(frame.q)
    none = np.full((m, 3), np.nan)
    estimated = info.estimated_angles if info is not None and info.estimated_angles is not None else np.full(m, np.nan)
    return TickState(frame.time, frame.q, frame.phase.value, frame.body_xpos, frame.body_xquat,
                     info.contacts if info is not None else none, info.normals if info is not None else none,
                     info.angles if info is not None else np.full(m, np.nan), estimated, frame.truth,
                     frame.probabilities, frame.forces, np.full(m, np.nan), none, info.qp_status if info else "",
                     float(info.qp_iterations) if info is not None else math.nan, np.full(n, np.nan), threshold_deg)


class ChannelSpec(NamedTuple):
    topic: str
    schema_name: str
    schema_encoding: str  # "protobuf" (a FileDescriptorSet) or "jsonschema"
    schema: bytes
    message_encoding: str  # "protobuf" or "json"


class FoxgloveScene:
    """A model's channels and messages, the same for a file (:func:`export_mcap`) and a live
    stream (:mod:`reflexviz.app.foxglove_live`): the bodies ``/tf`` moves, the robot's and the
    object's entities, and each tick's frames, overlays and JSON records."""

    def __init__(self, model: mujoco.MjModel, spec: SceneSpec):
        self.model = model
        self.tips = {model.geom(t.geom).id for t in spec.fingertips}  # drawn whatever their geom group
        self.object_id = next((b for b in range(model.nbody) if body_name(model, b) == OBJECT_BODY), None)
        self.bodies = [b for b in range(1, model.nbody) if np.any(model.geom_bodyid == b)]

    def channels(self, has_truth: bool) -> list[ChannelSpec]:
        """Every channel of the module's docstring (``/scene/object`` with an object, the true
        contacts with the simulator's truth)."""
        out = []
        for topic, cls in (("/tf", fg.FrameTransforms), *((t, fg.SceneUpdate) for t in SCENE_TOPICS)):
            if (topic == "/overlays/true_contacts" and not has_truth) or (topic == "/scene/object" and self.object_id is None):
                continue
            schema = cls.get_schema()
            out.append(ChannelSpec(topic, schema.name, schema.encoding, schema.data, "protobuf"))
        out += [ChannelSpec(t, f"reflexviz{t.replace('/', '.')}", "jsonschema", _json_schema(t), "json")
                for t in JSON_CHANNELS]
        return out

    def scene_messages(self, t: float) -> dict[str, bytes]:
        """``/scene/robot`` and ``/scene/object``: each body's geoms locked to its frame (the object translucent)."""
        stamp = _time(t)[1]
        model = self.model
        robot = [e for b in [0, *self.bodies] if b != self.object_id
                 for e in [_body_entity(model, b, self.tips, stamp, None)] if e is not None]
        out = {"/scene/robot": fg.SceneUpdate(entities=robot).encode()}
        if self.object_id is not None:
            out["/scene/object"] = fg.SceneUpdate(entities=[_body_entity(model, self.object_id, self.tips, stamp,
                                                                         OBJECT_ALPHA)]).encode()
        return out

    def tick_messages(self, tick: TickState) -> dict[str, bytes]:
        """One tick's message on every per-tick channel: the bodies' frames, the sensed overlays
        (and the true contacts, with truth) and the JSON records."""
        t, model = tick.t, self.model
        stamp = _time(t)[1]
        out = {"/tf": fg.FrameTransforms(transforms=[
            fg.FrameTransform(timestamp=stamp, parent_frame_id="world", child_frame_id=body_name(model, b),
                              translation=fg.Vector3(x=float(tick.body_xpos[b][0]), y=float(tick.body_xpos[b][1]),
                                                     z=float(tick.body_xpos[b][2])),
                              rotation=_quat(tick.body_xquat[b])) for b in self.bodies]).encode()}
        for topic, entities in contact_entities(tick.contacts, tick.normals, tick.angles, tick.threshold_deg,
                                                stamp).items():
            out[topic] = fg.SceneUpdate(entities=entities).encode()
        if tick.truth is not None:
            out["/overlays/true_contacts"] = fg.SceneUpdate(entities=[_true_entity(tick.truth, stamp)]).encode()
        true_angles = tick.truth.angles if tick.truth is not None else np.full(len(tick.angles), np.nan)
        out["/tactile"] = _json({"t": t, "tips": [
            {"stamp": tick.stamp[k], "probability": tick.probability[k], "force": tick.force[k],
             "point_tip": tick.point_tip[k]} for k in range(len(tick.force))]})
        out["/angles"] = _json({"t": t, "sensed_deg": _degrees(tick.angles), "sensed_mean_deg": _mean_degrees(tick.angles),
                                "averaged_deg": _degrees(tick.estimated_angles),
                                "averaged_mean_deg": _mean_degrees(tick.estimated_angles),
                                "true_deg": _degrees(true_angles), "true_mean_deg": _mean_degrees(true_angles),
                                "stable_threshold_deg": tick.threshold_deg})
        out["/mode"] = _json({"t": t, "mode": tick.phase})
        qdot = tick.qdot_cmd
        out["/qp"] = _json({"t": t, "status": tick.qp_status, "iterations": tick.qp_iterations, "qdot_cmd": qdot,
                            "max_abs_qdot_cmd": float(np.max(np.abs(qdot))) if np.isfinite(qdot).all() else None})
        out["/joints"] = _json({"t": t, "q": tick.q})
        return out


def export_mcap(rec: Recording, path: Path) -> Path:
    """Write ``rec`` to the MCAP file ``path`` (the channels of this module's docstring)."""
    scene = ReplayScene(rec)
    foxglove = FoxgloveScene(scene.model, scene.spec)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("wb") as f:
        writer = Writer(f)
        writer.start(profile=PROFILE, library="reflexviz")
        channels: dict[str, int] = {}
        for c in foxglove.channels(rec.has_truth):
            sid = writer.register_schema(name=c.schema_name, encoding=c.schema_encoding, data=c.schema)
            channels[c.topic] = writer.register_channel(topic=c.topic, message_encoding=c.message_encoding, schema_id=sid)
        sequence = 0

        def put(messages: dict[str, bytes], t: float) -> None:
            nonlocal sequence
            ns = _time(t)[0]
            for topic, data in messages.items():
                writer.add_message(channel_id=channels[topic], log_time=ns, publish_time=ns, data=data, sequence=sequence)
                sequence += 1

        put(foxglove.scene_messages(float(rec.t[0])), float(rec.t[0]))  # once: a file is read from its start
        for i in range(len(rec.t)):
            put(foxglove.tick_messages(logged_tick(rec, scene, i)), float(rec.t[i]))
        for t, e in sorted(((float(e.get("t", rec.t[-1])), e) for e in rec.events), key=lambda te: te[0]):
            put({"/events": event_message(t, e)}, t)
        writer.add_metadata("reflexviz", {k: json.dumps(plain(v)) for k, v in rec.header.items()})
        writer.finish()
    return path
