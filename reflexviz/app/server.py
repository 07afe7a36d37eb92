"""``reflexviz`` / ``reflexviz app``: build the session, serve the app, run until Ctrl-C."""

from __future__ import annotations

import logging
import signal
import socket
import sys
import threading
from pathlib import Path

from reflexviz.app.access import is_local
from reflexviz.app.app import App
from reflexviz.app.replay import RecordingSource
from reflexviz.config import FoxgloveSettings, validated
from reflexviz.log import LogError
from reflexviz.runtime.control_process import ControlOptions, ControlProcess
from reflexviz.runtime.session import Session

log = logging.getLogger(__name__)


def host_warning(host: str) -> str | None:
    if is_local(host):
        return None
    return (f"WARNING: serving on {host}: anyone who can reach this machine and has the printed URL (its token "
            "included) can open the app and move the robot. Use --host 127.0.0.1 (the default) unless you mean it.")


def page_reads(args, *logs: Path) -> tuple[Path, ...]:
    """What the page may read besides the output folder and the scenes: the paths on the command line."""
    given = [*logs, getattr(args, "preset", None), getattr(args, "scene", None), getattr(args, "record", None)]
    obj = getattr(args, "object", "")
    if obj.startswith("mesh:"):
        given.append(Path(obj[5:].partition(":")[0]))
    return tuple(Path(p) for p in given if p is not None)


def build_session(args) -> Session | ControlProcess:
    """The session of ``reflexviz app`` / ``hw``: ``args.controller``, ``.sensor`` and ``.bridge`` are the
    typed parameters with any preset and flags already applied. ``hw`` runs it in a control process."""
    if args.backend == "lcm" and hasattr(args, "in_process") and not args.in_process:
        options = ControlOptions(str(args.scene) if args.scene else None, args.bridge, validated(args.controller),
                                 validated(args.sensor), args.record)
        return ControlProcess(options, args.attach)
    if args.backend == "lcm":
        return Session.on_robot(scene=args.scene, bridge=args.bridge, params=args.controller, sensor=args.sensor,
                                record_dir=args.record)
    return Session.simulated(scene=args.scene, object_spec=args.object, params=args.controller, sensor=args.sensor,
                             seed=args.seed, record_dir=args.record)


def _run_until_stopped(app: App, session: Session) -> int:
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        while not stop.wait(0.5):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        app.close()
        session.close()
    return 0


def _with_stream(app: App, foxglove: FoxgloveSettings | None) -> bool:
    """The app's Foxglove stream, if asked; False (the app closed, the error logged) if its port is taken."""
    if foxglove is None:
        return True
    try:
        app.stream_to_foxglove(foxglove)
    except OSError as e:
        app.close()
        log.error("error: %s", e)
        return False
    return True


def serve_replay(args, rec, foxglove: FoxgloveSettings | None = None) -> int:
    """The app on the log's scene and object, paused, with the log open in the timeline (and
    streamed to Foxglove as it plays, with ``foxglove``)."""
    warning = host_warning(args.host)
    if warning:
        log.warning(warning)
    try:
        session = RecordingSource(rec)  # the log, and nothing live behind it
    except LogError as e:  # its scene or object cannot be rebuilt
        print(f"error: {e}", file=sys.stderr)
        return 2
    app = App(session, host=args.host, port=args.port, page_reads=page_reads(args, rec.path, *args.ghost))
    if not _with_stream(app, foxglove):
        return 2
    app.timeline.open(rec.path, tuple(args.ghost))
    app.timeline.play.value = True
    session.start()
    app.start()
    print(f"reflexviz replay of {rec.path}: {app.url}  (Ctrl-C stops)", flush=True)
    return _run_until_stopped(app, session)


def serve(args, foxglove: FoxgloveSettings | None = None) -> int:
    """``reflexviz app`` / ``hw``: the session, the app on it (and a Foxglove stream, with ``foxglove``), until Ctrl-C."""
    warning = host_warning(args.host)
    if warning:
        log.warning(warning)
    try:
        session = build_session(args)
    except ValueError as e:  # bad scene or object spec
        print(f"error: {e}", file=sys.stderr)
        return 2
    app = App(session, host=args.host, port=args.port, page_reads=page_reads(args), view=args.view)
    if not _with_stream(app, foxglove):
        return 2
    try:
        session.start()
    except (OSError, EOFError, ValueError) as e:  # a controller to attach to that is not there
        app.close()
        print(f"error: cannot attach: {e}", file=sys.stderr)
        return 2
    app.start()
    print(f"reflexviz app: {app.url}  (scene {session.robot.spec.name}; Ctrl-C stops)", flush=True)
    if app.token:
        print(f"  from another machine: http://{socket.gethostname()}:{app.server.get_port()}/?token={app.token}",
              flush=True)
    return _run_until_stopped(app, session)
