"""An episode as an MCAP file that Foxglove opens with no reflexviz installed.

The 3D scene uses Foxglove's well-known schemas (protobuf, their descriptors embedded in the
file): ``/tf`` holds every body's pose as ``foxglove.FrameTransforms`` (``world`` → body name, one
message per tick); ``/scene/robot`` and ``/scene/object`` are ``foxglove.SceneUpdate`` entities,
sent once, locked to those frames (each geom's surface as a triangle list, as the app draws it);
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
from pathlib import Path
from typing import Any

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
from reflexviz.log import plain
from reflexviz.recording import Recording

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


def _frames(scene: ReplayScene, i: int, bodies: list[int], stamp: fg.Timestamp) -> fg.FrameTransforms:
    frame = scene.frame(i)
    return fg.FrameTransforms(transforms=[
        fg.FrameTransform(timestamp=stamp, parent_frame_id="world", child_frame_id=body_name(scene.model, b),
                          translation=fg.Vector3(x=float(frame.body_xpos[b][0]), y=float(frame.body_xpos[b][1]),
                                                 z=float(frame.body_xpos[b][2])),
                          rotation=_quat(frame.body_xquat[b])) for b in bodies])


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


def _true_entity(rec: Recording, i: int, stamp: fg.Timestamp) -> fg.SceneEntity:
    c, n = rec.true_contacts[i], rec.true_normals[i]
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


def export_mcap(rec: Recording, path: Path) -> Path:
    """Write ``rec`` to the MCAP file ``path`` (the channels of this module's docstring)."""
    scene = ReplayScene(rec)
    model = scene.model
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tips = {model.geom(t.geom).id for t in scene.spec.fingertips}
    object_id = next((b for b in range(model.nbody) if body_name(model, b) == OBJECT_BODY), None)
    bodies = [b for b in range(1, model.nbody) if np.any(model.geom_bodyid == b)]
    with path.open("wb") as f:
        writer = Writer(f)
        writer.start(profile=PROFILE, library="reflexviz")
        channels: dict[str, int] = {}

        def channel(topic: str, schema_name: str, encoding: str, data: bytes, message_encoding: str) -> None:
            sid = writer.register_schema(name=schema_name, encoding=encoding, data=data)
            channels[topic] = writer.register_channel(topic=topic, message_encoding=message_encoding, schema_id=sid)

        for topic, cls in (("/tf", fg.FrameTransforms), *((t, fg.SceneUpdate) for t in SCENE_TOPICS)):
            if topic == "/overlays/true_contacts" and not rec.has_truth:
                continue
            if topic == "/scene/object" and object_id is None:
                continue
            schema = cls.get_schema()
            channel(topic, schema.name, schema.encoding, schema.data, "protobuf")
        for topic in JSON_CHANNELS:
            channel(topic, f"reflexviz{topic.replace('/', '.')}", "jsonschema", _json_schema(topic), "json")
        sequence = 0

        def put(topic: str, ns: int, data: bytes) -> None:
            nonlocal sequence
            writer.add_message(channel_id=channels[topic], log_time=ns, publish_time=ns, data=data, sequence=sequence)
            sequence += 1

        def put_json(topic: str, ns: int, record: dict) -> None:
            put(topic, ns, json.dumps(plain(record), allow_nan=False).encode())

        t0, stamp0 = _time(float(rec.t[0]))
        robot = [e for b in [0, *bodies] if b != object_id
                 for e in [_body_entity(model, b, tips, stamp0, None)] if e is not None]
        put("/scene/robot", t0, fg.SceneUpdate(entities=robot).encode())
        if object_id is not None:
            put("/scene/object", t0, fg.SceneUpdate(entities=[_body_entity(model, object_id, tips, stamp0,
                                                                           OBJECT_ALPHA)]).encode())
        events = sorted((float(e.get("t", rec.t[-1])), e) for e in rec.events)
        for i in range(len(rec.t)):
            t = float(rec.t[i])
            ns, stamp = _time(t)
            threshold = float(params_at(rec, t - float(rec.t[0])).get("stable_threshold_deg", math.nan))
            put("/tf", ns, _frames(scene, i, bodies, stamp).encode())
            for topic, entities in contact_entities(rec.contacts[i], rec.normals[i], rec.angles[i], threshold,
                                                    stamp).items():
                put(topic, ns, fg.SceneUpdate(entities=entities).encode())
            if rec.has_truth:
                put("/overlays/true_contacts", ns, fg.SceneUpdate(entities=[_true_entity(rec, i, stamp)]).encode())
            put_json("/tactile", ns, {"t": t, "tips": [
                {"stamp": rec.stamp[i, k], "probability": rec.probability[i, k], "force": rec.force[i, k],
                 "point_tip": rec.point_tip[i, k]} for k in range(rec.force.shape[1])]})
            put_json("/angles", ns, {"t": t, "sensed_deg": _degrees(rec.angles[i]), "sensed_mean_deg": _mean_degrees(rec.angles[i]),
                                     "averaged_deg": _degrees(rec.estimated_angles[i]),
                                     "averaged_mean_deg": _mean_degrees(rec.estimated_angles[i]),
                                     "true_deg": _degrees(rec.true_angles[i]), "true_mean_deg": _mean_degrees(rec.true_angles[i]),
                                     "stable_threshold_deg": threshold})
            put_json("/mode", ns, {"t": t, "mode": rec.phase[i]})
            qdot = rec.qdot_cmd[i]
            put_json("/qp", ns, {"t": t, "status": rec.qp_status[i], "iterations": rec.qp_iterations[i], "qdot_cmd": qdot,
                                 "max_abs_qdot_cmd": float(np.max(np.abs(qdot))) if np.isfinite(qdot).all() else None})
            put_json("/joints", ns, {"t": t, "q": rec.q[i]})
        for t, e in events:
            put_json("/events", _time(t)[0], {"t": t, "event": e})
        writer.add_metadata("reflexviz", {k: json.dumps(plain(v)) for k, v in rec.header.items()})
        writer.finish()
    return path
