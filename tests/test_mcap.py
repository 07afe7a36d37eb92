"""Episodes out to Foxglove: the MCAP file reads back with the `mcap` reader alone (each message
decoded by the schema the file carries), and what it draws is what the controller sensed."""

import json
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from reflexviz.app.mcap_export import body_name
from reflexviz.app.replay import ReplayScene
from reflexviz.cli import main
from reflexviz.grasp.geometry import angle
from reflexviz.recording import Recording
from reflexviz.studies.episode import EpisodeConfig, Simulation, run_episode

from test_lcm import robot_log

PER_TICK = ("/tf", "/overlays/contacts", "/overlays/normals", "/overlays/contact_line", "/overlays/arcs",
            "/tactile", "/angles", "/mode", "/qp", "/joints")
SCHEMAS = {"/tf": "foxglove.FrameTransforms", "/scene/robot": "foxglove.SceneUpdate",
           "/scene/object": "foxglove.SceneUpdate", "/overlays/contacts": "foxglove.SceneUpdate",
           "/overlays/normals": "foxglove.SceneUpdate", "/overlays/contact_line": "foxglove.SceneUpdate",
           "/overlays/arcs": "foxglove.SceneUpdate", "/overlays/true_contacts": "foxglove.SceneUpdate",
           **{t: f"reflexviz.{t[1:]}" for t in ("/tactile", "/angles", "/mode", "/qp", "/joints", "/events")}}


@pytest.fixture(scope="module")
def grasp_log(tmp_path_factory):
    """The ticks around the first two-finger contact of a grasp (a log cut short reads as one)."""
    folder = tmp_path_factory.mktemp("mcap")
    full = folder / "box.jsonl"
    run_episode(EpisodeConfig(object="box:0.05x0.07x0.10", yaw_deg=20, log=full), Simulation.for_scene(None))
    lines = full.read_text().splitlines()
    ticks = [k for k, line in enumerate(lines) if '"type": "tick"' in line]
    first = next(k for k in ticks if all(a is not None for a in json.loads(lines[k])["angles"]))
    path = folder / "contact.jsonl"
    path.write_text("\n".join([lines[0], *lines[first - 40:first + 160], lines[-1]]) + "\n")
    return path


def read_mcap(path: Path):
    """Channels by topic as (schema name, schema encoding, message encoding), the decoded messages
    by topic (protobuf by the file's own descriptors, JSON as JSON) and the file's metadata."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        channels = {c.topic: (summary.schemas[c.schema_id].name, summary.schemas[c.schema_id].encoding,
                              c.message_encoding) for c in summary.channels.values()}
        counts = {c.topic: summary.statistics.channel_message_counts.get(k, 0) for k, c in summary.channels.items()}
        messages: dict[str, list] = {t: [] for t in channels}
        for _, channel, message, decoded in _decoded(reader):
            messages[channel.topic].append((message.log_time, decoded))
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert {t: len(v) for t, v in messages.items()} == counts
    return channels, messages, metadata


def _decoded(reader):
    protobuf = DecoderFactory()
    for schema, channel, message in reader.iter_messages():
        if channel.message_encoding == "json":
            yield schema, channel, message, json.loads(message.data)
        else:
            yield schema, channel, message, protobuf.decoder_for(channel.message_encoding, schema)(message.data)


def test_an_exported_episode_has_every_channel_schema_and_message(grasp_log, tmp_path):
    assert main(["export", str(grasp_log), "--format", "mcap", "-o", str(tmp_path / "ep.mcap")]) == 0
    rec = Recording.load(grasp_log)
    channels, messages, metadata = read_mcap(tmp_path / "ep.mcap")
    assert {t: c[0] for t, c in channels.items()} == SCHEMAS
    assert all(c[1:] == ("protobuf", "protobuf") for t, c in channels.items() if c[0].startswith("foxglove."))
    assert all(c[1:] == ("jsonschema", "json") for t, c in channels.items() if c[0].startswith("reflexviz."))
    n = len(rec.t)
    for topic in (*PER_TICK, "/overlays/true_contacts"):
        assert len(messages[topic]) == n, topic
        assert [ns for ns, _ in messages[topic]] == [round(t * 1e9) for t in rec.t], topic
    assert len(messages["/scene/robot"]) == len(messages["/scene/object"]) == 1
    assert len(messages["/events"]) == len(rec.events) == 1 and messages["/events"][0][1]["event"]["result"]
    # The robot's and the object's entities are locked to frames /tf moves: every one of them, each tick.
    robot = messages["/scene/robot"][0][1].entities
    frames = {e.frame_id for e in robot} | {e.frame_id for e in messages["/scene/object"][0][1].entities}
    model = ReplayScene(rec).model
    tips = {body_name(model, int(model.geom(t.geom).bodyid[0])) for t in ReplayScene(rec).spec.fingertips}
    assert {"object", *tips} <= frames and all(e.frame_locked and e.triangles for e in robot)
    for _, tf in messages["/tf"]:
        assert frames - {"world"} <= {f.child_frame_id for f in tf.transforms}
    i = len(rec.t) - 1
    obj = next(f for f in messages["/tf"][i][1].transforms if f.child_frame_id == "object")
    np.testing.assert_allclose([obj.translation.x, obj.translation.y, obj.translation.z], rec.object_position[i],
                               atol=1e-12)
    modes = [m["mode"] for _, m in messages["/mode"]]
    assert modes == rec.phase
    tips = messages["/tactile"][i][1]["tips"]
    assert [tip["force"] for tip in tips] == list(rec.force[i])
    assert json.loads(metadata["reflexviz"]["config"])["object"] == "box:0.05x0.07x0.10"
    qp = [m for _, m in messages["/qp"]]
    assert {m["status"] for m in qp} <= {"solved", "hold", "idle", "unconstrained", "solved inaccurate"} and \
        all(isinstance(m["iterations"], int | float) for m in qp)


def _rotate_x(q) -> np.ndarray:
    """+x turned by the quaternion q (an arrow's direction)."""
    w, v = q.w, np.array([q.x, q.y, q.z])
    x = np.array([1.0, 0.0, 0.0])
    return x + 2 * w * np.cross(v, x) + 2 * np.cross(v, np.cross(v, x))


def test_the_angles_re_derived_from_the_exported_contacts_are_the_ones_plotted(grasp_log, tmp_path):
    """φᵢ = ∠(nᵢ, c_j − cᵢ) (eq. 10) from the contact spheres and normal arrows of /overlays, as a
    Foxglove user could read them, is the /angles channel's sensed φᵢ and the log's."""
    rec = Recording.load(grasp_log)
    _, messages, _ = read_mcap(_export(grasp_log, tmp_path))
    checked = 0
    for i, ((_, contacts), (_, normals), (_, angles)) in enumerate(zip(
            messages["/overlays/contacts"], messages["/overlays/normals"], messages["/angles"])):
        spheres, arrows = contacts.entities[0].spheres, normals.entities[0].arrows
        if not np.isfinite(rec.angles[i]).all():
            assert angles["sensed_mean_deg"] is None and not messages["/overlays/arcs"][i][1].entities[0].lines
            continue
        c = np.array([[s.pose.position.x, s.pose.position.y, s.pose.position.z] for s in spheres])
        n = np.array([_rotate_x(a.pose.orientation) for a in arrows])
        phi = np.degrees([float(angle(n[0], c[1] - c[0])), float(angle(n[1], c[0] - c[1]))])
        np.testing.assert_allclose(phi, angles["sensed_deg"], atol=1e-9)
        np.testing.assert_allclose(phi, np.degrees(rec.angles[i]), atol=1e-9)
        assert len(messages["/overlays/arcs"][i][1].entities[0].lines) == 2
        checked += 1
    assert checked > 100
    true = [m["true_mean_deg"] for _, m in messages["/angles"]]
    np.testing.assert_allclose(np.array(true, dtype=float), rec.true_mean_angle_deg(), equal_nan=True)


def _export(log: Path, folder: Path) -> Path:
    assert main(["export", str(log), "--format", "mcap", "--out", str(folder)]) == 0
    return folder / f"{log.stem}.mcap"


def test_an_lcm_log_from_a_robot_exports_the_same_way(tmp_path, robot):
    """A robot's recording has no object and no truth: those channels are absent, the rest there."""
    path = tmp_path / "robot.lcmlog"
    log, t0 = robot_log(path, robot)
    log.close()
    channels, messages, _ = read_mcap(_export(path, tmp_path))
    assert set(channels) == set(SCHEMAS) - {"/scene/object", "/overlays/true_contacts"}
    assert all(len(messages[t]) == 20 for t in PER_TICK) and not messages["/events"]
    assert abs(messages["/tf"][0][0] - t0 * 1000) < 1000  # the robot's own clock (to the µs a float of epoch seconds keeps)
    joints = [m["q"] for _, m in messages["/joints"]]
    np.testing.assert_allclose(joints[-1], robot.spec.home + 0.019)


def test_ghosts_are_refused_for_mcap(grasp_log, tmp_path, capsys):
    assert main(["export", str(grasp_log), "--format", "mcap", "--ghost", str(grasp_log)]) == 2
    assert "--ghost" in capsys.readouterr().err
