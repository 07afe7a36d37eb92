"""The live session in Foxglove: a real client of Foxglove's WebSocket protocol (over `websockets`)
subscribes to what ``reflexviz app --foxglove`` serves and decodes it by the schemas advertised;
what it gets is what the frames held."""

import base64
import json
import logging
import math
import socket
import struct
import threading

import numpy as np
import pytest
from mcap.records import Schema
from mcap_protobuf.decoder import DecoderFactory
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from reflexviz.app.foxglove_live import FoxgloveStream
from reflexviz.app.mcap_export import body_name
from reflexviz.cli import main
from reflexviz.config import FoxgloveSettings
from reflexviz.control.controller import Phase
from reflexviz.testing import free_port, wait_for

from test_mcap import PER_TICK, SCHEMAS

MESSAGE_DATA = 0x01  # the server's binary opcode of a message


class Client:
    """A Foxglove WebSocket client: it subscribes to every channel advertised and keeps every
    message it gets, by topic, as (log time in ns, payload), reading on a thread of its own."""

    def __init__(self, url: str):
        self.ws = connect(url, subprotocols=["foxglove.websocket.v1", "foxglove.sdk.v1"], open_timeout=10)
        self.channels: dict[int, dict] = {}
        self.messages: dict[str, list[tuple[int, bytes]]] = {}
        self.sessions: list[str] = []  # the server's session ids, as told (a new one: start afresh)
        self.closed = threading.Event()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        try:
            for m in self.ws:
                if isinstance(m, str):
                    op = json.loads(m)
                    if op["op"] == "serverInfo":
                        self.sessions.append(op["sessionId"])
                    elif op["op"] == "advertise":
                        new = [c for c in op["channels"] if c["id"] not in self.channels]
                        self.channels.update({c["id"]: c for c in new})
                        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                            {"id": c["id"], "channelId": c["id"]} for c in new]}))  # subscription id = channel id
                elif m[0] == MESSAGE_DATA:
                    _, sub, ns = struct.unpack_from("<BIQ", m)
                    self.messages.setdefault(self.channels[sub]["topic"], []).append((ns, m[13:]))
        except ConnectionClosed:
            pass
        self.closed.set()

    def count(self, topic: str) -> int:
        return len(self.messages.get(topic, ()))

    def decoded(self, topic: str) -> list[tuple[int, object]]:
        """The topic's messages decoded by its advertised schema (protobuf descriptors, or JSON)."""
        c = next(c for c in self.channels.values() if c["topic"] == topic)
        if c["encoding"] == "json":
            return [(ns, json.loads(data)) for ns, data in self.messages.get(topic, ())]
        schema = Schema(id=c["id"], name=c["schemaName"], encoding=c["schemaEncoding"], data=base64.b64decode(c["schema"]))
        decode = DecoderFactory().decoder_for(c["encoding"], schema)
        return [(ns, decode(data)) for ns, data in self.messages.get(topic, ())]

    def close(self) -> None:
        self.ws.close()
        self._thread.join(timeout=5)


def _sent_until(stream: FoxgloveStream, predicate, what: str) -> None:
    """Rounds of the stream (as its thread runs them) until ``predicate`` holds."""
    wait_for(lambda: (stream.send(), predicate())[1], 10, what)


def _subscribed(stream: FoxgloveStream, session, client: Client) -> None:
    """Ticks streamed until one of them reached the client on every per-tick channel (the client
    subscribes to each in turn), then the client's messages forgotten: from here it gets every one."""
    def every() -> bool:
        session.tick()
        stream.send()
        return bool(set.intersection(*({ns for ns, _ in client.messages.get(t, ())} for t in PER_TICK)))

    wait_for(every, 10, "a tick on every channel")
    last = round(session.frame.time * 1e9)
    wait_for(lambda: all(client.messages[t][-1][0] == last for t in PER_TICK), 10, "the last tick sent")
    client.messages.clear()


def test_a_live_grasp_reaches_foxglove_clients_as_its_frames_held_it(reflexviz_session):
    """A grasp in simulated time, every fifth tick streamed (the view rate's share of a real-time
    session): every channel of the MCAP export is advertised with its schema; ``/angles`` carries the
    frame's sensed ½(φ₁+φ₂), ``/tf`` its palm body's pose; a client connecting later gets the robot."""
    s = reflexviz_session
    frames = {}
    s.on_frame(lambda f: frames.__setitem__(round(f.time * 1e9), f))
    frames[round(s.frame.time * 1e9)] = s.frame
    stream = FoxgloveStream(s, FoxgloveSettings(port=0))
    first = Client(stream.url)
    second = None
    try:
        _sent_until(stream, lambda: first.count("/scene/robot"), "the robot at the first client")
        _subscribed(stream, s, first)
        sent = stream.sent
        assert {c["topic"]: c["schemaName"] for c in first.channels.values()} == SCHEMAS
        for c in first.channels.values():
            json_channel = c["schemaName"].startswith("reflexviz.")
            assert (c["encoding"], c["schemaEncoding"]) == (("json", "jsonschema") if json_channel else ("protobuf", "protobuf"))
        s.reach()
        k = 0
        while s.frame.phase is not Phase.HOLDING:
            assert s.frame.time < 15, f"no hold (still {s.frame.phase.value})"
            s.tick()
            k += 1
            if k % 5 == 0 and stream.send():  # as it arrives: a client's backlog never fills
                wait_for(lambda: first.count("/joints") == stream.sent - sent, 10, "the tick at the client")
        second = Client(stream.url)
        _sent_until(stream, lambda: second.count("/scene/robot"), "the robot at the second client")

        angles = first.decoded("/angles")
        assert len(angles) == stream.sent - sent > 100
        touching = 0
        for ns, m in angles:
            mean = math.degrees(frames[ns].info.mean_angle) if frames[ns].info is not None else math.nan
            if math.isfinite(mean):
                assert m["sensed_mean_deg"] == pytest.approx(mean, abs=1e-12)
                touching += 1
            else:
                assert m["sensed_mean_deg"] is None
        assert touching >= 10
        modes = [m["mode"] for _, m in first.decoded("/mode")]
        assert {"reaching", "closing", "holding"} <= set(modes)

        model = s.frame.model
        palm = int(model.site_bodyid[model.site(s.robot.spec.palm_site).id])
        for ns, tf in first.decoded("/tf"):
            f = next(t for t in tf.transforms if t.child_frame_id == body_name(model, palm))
            np.testing.assert_allclose([f.translation.x, f.translation.y, f.translation.z], frames[ns].body_xpos[palm],
                                       atol=1e-12)
            np.testing.assert_allclose([f.rotation.w, f.rotation.x, f.rotation.y, f.rotation.z],
                                       frames[ns].body_xquat[palm], atol=1e-12)
        (_, robot), = second.decoded("/scene/robot")[-1:]
        child_frames = {t.child_frame_id for t in first.decoded("/tf")[-1][1].transforms}
        assert robot.entities and {e.frame_id for e in robot.entities} - {"world"} <= child_frames
        assert body_name(model, palm) in {e.frame_id for e in robot.entities}
        for topic in (*PER_TICK, "/overlays/true_contacts"):
            assert first.count(topic) == len(angles), topic

        scenes = first.count("/scene/robot")
        s.reset()  # the session's clock starts again: so does each client's session, the scene sent anew
        s.tick()
        _sent_until(stream, lambda: len(first.sessions) == 2 and first.count("/scene/robot") > scenes, "a new session")
        assert first.sessions[0] != first.sessions[1]
    finally:
        stream.close()
        first.close()
        if second is not None:
            second.close()


def test_a_control_process_streams_the_robot_without_object_or_truth(tmp_path):
    """``reflexviz hw --foxglove``: the robot's frames, as its LCM recording exports (no object, no truth)."""
    from reflexviz.config import BridgeSettings, ControllerParams, SensorParams
    from reflexviz.runtime.control_process import ControlOptions, ControlProcess

    source = ControlProcess(ControlOptions(None, BridgeSettings(), ControllerParams(), SensorParams(), tmp_path), None)
    stream = FoxgloveStream(source, FoxgloveSettings(port=0))
    client = Client(stream.url)
    try:
        _sent_until(stream, lambda: client.count("/scene/robot") and client.count("/tf"), "the robot at the client")
    finally:
        stream.close()
        client.close()
    assert {c["topic"] for c in client.channels.values()} == set(SCHEMAS) - {"/scene/object", "/overlays/true_contacts"}
    model, frame = source.frame.model, source.frame
    (_, tf), = client.decoded("/tf")[-1:]
    assert {t.child_frame_id for t in tf.transforms} == {body_name(model, b) for b in range(1, model.nbody)
                                                         if np.any(model.geom_bodyid == b)}
    last = next(t for t in tf.transforms if t.child_frame_id == body_name(model, model.nbody - 1))
    np.testing.assert_allclose([last.translation.x, last.translation.y, last.translation.z],
                               frame.body_xpos[model.nbody - 1], atol=1e-12)


def test_the_app_streams_on_its_thread_and_closing_it_stops_the_server(reflexviz_session, tmp_path):
    from reflexviz.app._quiet import quiet_viser
    from reflexviz.app.app import App

    with quiet_viser():
        app = App(reflexviz_session, port=free_port(), presets_dir=tmp_path / "presets")
    try:
        stream = app.stream_to_foxglove(FoxgloveSettings(port=0, rate_hz=50.0))
        app.start()
        client = Client(stream.url)
        wait_for(lambda: client.count("/scene/robot") and client.count("/tf"), 10, "the stream's thread sent the frame")
    finally:
        app.close()
    assert client.closed.wait(10)  # the server went with the app
    with pytest.raises(OSError):
        connect(stream.url, open_timeout=5)


def test_a_foxglove_port_in_use_is_an_error_at_start(caplog, tmp_path):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with caplog.at_level(logging.ERROR, logger="reflexviz"):
            assert main(["app", "--port", str(free_port()), "--out", str(tmp_path), "--foxglove", "--foxglove-port", str(port)]) == 2
    assert f"cannot stream to Foxglove on 127.0.0.1:{port}: the port is in use" in caplog.text


def test_foxglove_flags_out_of_range_are_refused(capsys):
    assert main(["app", "--foxglove", "--foxglove-rate", "0"]) == 2
    assert "Foxglove rate" in capsys.readouterr().err


def test_a_replay_streams_the_logged_tick_at_its_cursor(reflexviz_session, tmp_path):
    """``reflexviz replay --foxglove``: the stream reads what the timeline shows, the log's ticks."""
    from reflexviz.app._quiet import quiet_viser
    from reflexviz.app.app import App
    from reflexviz.app.replay import ReplayScene, RecordingSource
    from reflexviz.recording import Recording

    s = reflexviz_session
    s.reach()
    for _ in range(300):
        s.tick()
    s.reset()
    s.tick()
    assert s.flush_logs()
    rec = Recording.load(s.logs[0])
    with quiet_viser():
        app = App(RecordingSource(rec), port=free_port(), presets_dir=tmp_path / "presets")
    try:
        app.timeline.open(rec.path)
        stream = app.stream_to_foxglove(FoxgloveSettings(port=0))
        client = Client(stream.url)
        cursor = iter(range(100, len(rec.t)))

        def scrubbed() -> bool:  # a tick further each round, as a playing replay moves
            app.timeline.time.value = float(rec.t[next(cursor)] - rec.t[0])
            stream.send()
            return min(client.count("/joints"), client.count("/tf"), client.count("/mode")) >= 5

        wait_for(scrubbed, 10, "replayed ticks at the client")
    finally:
        app.close()
        client.close()
    ticks = {round(t * 1e9): i for i, t in enumerate(rec.t)}
    scene = ReplayScene(rec)
    model = scene.model
    palm = int(model.site_bodyid[model.site(scene.spec.palm_site).id])
    for ns, joints in client.decoded("/joints"):
        np.testing.assert_array_equal(joints["q"], rec.q[ticks[ns]])
    for ns, mode in client.decoded("/mode"):
        assert mode["mode"] == rec.phase[ticks[ns]]
    for ns, tf in client.decoded("/tf"):
        f = next(t for t in tf.transforms if t.child_frame_id == body_name(model, palm))
        np.testing.assert_allclose([f.translation.x, f.translation.y, f.translation.z],
                                   scene.frame(ticks[ns]).body_xpos[palm], atol=1e-12)
    assert not client.count("/events")  # a replay's events are its log's, not the live session's
