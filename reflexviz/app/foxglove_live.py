"""The live session in Foxglove: ``reflexviz app --foxglove`` (and ``hw``, ``replay``) serves
Foxglove's WebSocket protocol with the channels of the MCAP export (:mod:`reflexviz.app.mcap_export`,
whose :class:`~reflexviz.app.mcap_export.FoxgloveScene` builds every message of both).

The stream is a frame consumer like the app's views: its own thread reads the frame shown (the
session's, a control process's, or a replay's at its cursor) at its rate, and sends it when it is
a new tick — only while a client subscribes to something. The control loop never waits on it.
``/scene/robot`` and ``/scene/object`` go to each new subscriber (and to all again when the model
is replaced: another object, another replayed log); a reset, whose clock starts again, begins a
new session for the clients. ``/events`` tells the parameters in force (at the start and at each
change) and each motion that ended not as asked, as the episode log does.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable
from dataclasses import asdict

import foxglove
from foxglove import messages as fg
from foxglove.websocket import ServerListener

from reflexviz._pacing import Deadline, LoopThread
from reflexviz.app.access import is_local
from reflexviz.app.mcap_export import ChannelSpec, FoxgloveScene, event_message, frame_tick
from reflexviz.config import FoxgloveSettings, validated
from reflexviz.log import outcome_event
from reflexviz.runtime.session import Frame, FrameSource

log = logging.getLogger(__name__)

SCENE = ("/scene/robot", "/scene/object")
Shown = Callable[[], tuple[Frame, float, bool]]
"""What to stream now: the frame, the stable threshold (deg) it is judged by, and whether it is a replay's."""


class _Subscriptions(ServerListener):
    """The server's listener (the protocol's other callbacks do nothing): the scene topics
    clients subscribed to since the stream last looked."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._new: set[str] = set()

    def on_subscribe(self, client, channel) -> None:
        if channel.topic in SCENE:
            with self._lock:
                self._new.add(channel.topic)

    def take(self) -> set[str]:
        with self._lock:
            new, self._new = self._new, set()
        return new


class FoxgloveStream:
    """A Foxglove WebSocket server showing one frame source, on a thread of its own.

    ``shown`` (default: the source's latest frame and its threshold in force) is what the app's
    views show; the app passes its own, so that a replay streams as it is drawn. The server
    starts here: a port in use is an ``OSError`` now, not a failure later."""

    def __init__(self, session: FrameSource, settings: FoxgloveSettings = FoxgloveSettings(),
                 shown: Shown | None = None):
        self.session = session
        self.settings = validated(settings)
        self._shown: Shown = shown or (lambda: (session.frame, session.params.stable_threshold_deg, False))
        self._context = foxglove.Context()  # this stream's channels and server only
        self._subscriptions = _Subscriptions()
        host, port = self.settings.host, int(self.settings.port)
        if not is_local(host):
            log.warning("WARNING: streaming to Foxglove on %s: anyone who can reach port %d sees the session "
                        "(the stream has no token). Use --foxglove-host 127.0.0.1 (the default) unless you mean it.",
                        host, port)
        try:
            self.server = foxglove.start_server(name="reflexviz", host=host, port=port, context=self._context,
                                                server_listener=self._subscriptions)
        except RuntimeError as e:  # the SDK's FoxgloveError
            why = "the port is in use (--foxglove-port picks another)" if "in use" in str(e) else str(e)
            raise OSError(f"cannot stream to Foxglove on {host}:{port}: {why}") from None
        self._channels: dict[str, foxglove.Channel] = {}
        self._scene: FoxgloveScene | None = None
        self._model = None
        self._last: tuple | None = None  # the tick sent last
        self._listening: set[str] = set()  # the topics someone subscribed to, as the last round saw them
        self._time = -math.inf  # the live clock last seen
        self._outcome = ""
        self._params = None
        self._thread = LoopThread(self._run, "reflexviz-foxglove")
        self._closed = False
        self.sent = 0
        """Ticks sent so far."""
        frame = self._shown()[0]
        self._use(frame)
        log.info("Foxglove: %s (in Foxglove: Open connection → Foxglove WebSocket)", self.url)

    @property
    def port(self) -> int:
        return self.server.port

    @property
    def url(self) -> str:
        """The address a Foxglove on this machine opens."""
        host = self.settings.host
        return f"ws://{'127.0.0.1' if host in ('0.0.0.0', '') else host}:{self.port}"

    # Channels and the scene ------------------------------------------------------------------
    def _use(self, frame: Frame) -> None:
        """The frame's model: its channels advertised (the ones it adds to those there) and its
        scene sent to every subscriber, the previous model's removed."""
        has_truth = self.session.simulation is not None or frame.truth is not None
        scene = FoxgloveScene(frame.model, frame.robot.spec)
        for c in scene.channels(has_truth):
            if c.topic not in self._channels:
                self._advertise(c)
        replaced = self._scene is not None
        self._scene, self._model = scene, frame.model
        self._send_scene(set(SCENE), frame.time, replaced)

    def _send_scene(self, topics: set[str], t: float, replaced: bool = False) -> None:
        assert self._scene is not None
        messages = self._scene.scene_messages(t)
        ns = max(0, round(t * 1e9))
        for topic in topics & self._channels.keys():
            if replaced:  # the old model's entities go first (a topic the new model lacks is left empty)
                self._channels[topic].log(fg.SceneUpdate(deletions=[fg.SceneEntityDeletion(
                    type=fg.SceneEntityDeletionType.All)]).encode(), log_time=ns)
            if topic in messages:
                self._channels[topic].log(messages[topic], log_time=ns)

    def _advertise(self, c: ChannelSpec) -> None:
        self._channels[c.topic] = foxglove.Channel(
            c.topic, schema=foxglove.Schema(name=c.schema_name, encoding=c.schema_encoding, data=c.schema),
            message_encoding=c.message_encoding, context=self._context)

    def _channel(self, topic: str) -> foxglove.Channel:
        if topic not in self._channels:  # a frame with truth where none was expected (a simulated log replayed on a robot)
            assert self._scene is not None
            self._advertise(next(c for c in self._scene.channels(True) if c.topic == topic))
        return self._channels[topic]

    # One round -------------------------------------------------------------------------------
    def send(self) -> bool:
        """Send what is shown now if it is a new tick (and a client listens); True if sent.
        The stream's thread calls it at its rate; a test may call it itself."""
        frame, threshold, replaying = self._shown()
        if frame.model is not self._model:
            self._use(frame)
        if not replaying:
            if frame.time < self._time:  # a reset: the session's clock starts again, and so do the clients
                self.server.clear_session()
                self._send_scene(set(SCENE), frame.time)
            self._time = frame.time
        if new := self._subscriptions.take():
            self._send_scene(new, frame.time)
        ns = max(0, round(frame.time * 1e9))
        for e in [] if replaying else self._events(frame):
            self._channels["/events"].log(event_message(frame.time, e), log_time=ns)
        key = (frame.episode, frame.tick, frame.time, id(frame.model))
        listening = {t for t, c in self._channels.items() if c.has_sinks()}
        fresh, self._listening = listening - self._listening, listening
        if not listening or (key == self._last and not fresh):
            return False  # nobody subscribes, or the tick sent last (paused, or no new tick yet): nothing built
        again = key == self._last  # the tick sent, to the channels that got their first subscriber since
        self._last = key
        for topic, data in self._scene.tick_messages(frame_tick(frame, threshold)).items():
            if not again or topic in fresh:
                self._channel(topic).log(data, log_time=ns)
        self.sent += not again
        return not again

    def _events(self, frame: Frame) -> list[dict]:
        """The live session's events since the last round: the parameters when they change (and
        at the start), an outcome when one is told (as the episode log writes them)."""
        out = []
        params = self.session.params
        if params != self._params:
            self._params = params
            out.append({"t": frame.time, "params": asdict(params)})
        outcome = frame.info.outcome if frame.info is not None else self._outcome
        if outcome != self._outcome:
            self._outcome = outcome
            if outcome:
                out.append(outcome_event(frame.time, outcome, frame.info.reason))
        return out

    # The thread ------------------------------------------------------------------------------
    def _run(self) -> None:
        period = 1.0 / self.settings.rate_hz
        deadline = Deadline(max_lag=period)  # fell behind: skip rounds rather than burst
        failed = ""
        while self._thread.running:
            try:
                self.send()
                failed = ""
            except Exception as e:  # a stream error must not take the session down: said once, retried
                if repr(e) != failed:
                    log.exception("Foxglove stream: a frame could not be sent")
                    failed = repr(e)
            deadline.wait(period)

    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        """Stop the thread and the server (the clients are disconnected)."""
        self._thread.close()
        if not self._closed:
            self._closed = True
            self.server.stop()
