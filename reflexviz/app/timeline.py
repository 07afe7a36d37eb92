"""The app's timeline: replay any recent or loaded episode log in the scene (robot, object,
overlays and plots in sync, play/pause/speed), its tuning marks with "restore", export, and
the compare run whose other methods follow the live one as ghosts.

What the app asks of it: :meth:`Timeline.current` (the replayed frame, or None when live),
:meth:`plot_series`, :attr:`cursor`, :meth:`ghost_curves`, :meth:`overlay_params`,
:meth:`readout`, :meth:`follow_live`, :meth:`poll_new_logs` and :meth:`clear_ghosts`. What it
asks of the app: a :class:`Feedback` to answer with, ``on_restored`` (the fields show the
session's parameters again) and ``offset`` (the perception error a compared reach uses)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

import numpy as np
import viser

from reflexviz.app.export import add_ghost
from reflexviz.app.feedback import Feedback
from reflexviz.app.page_files import PageFiles
from reflexviz.app.replay import ReplayScene, describe, params_at, replay_series
from reflexviz.app.scene_view import MujocoSceneView
from reflexviz.config import METHODS, logged_params
from reflexviz.log import LogError
from reflexviz.recording import Recording
from reflexviz.runtime.history import PlotSeries
from reflexviz.runtime.session import Frame, FrameSource

SPEEDS = ("0.25", "0.5", "1", "2", "4")
NONE = "(live)"
TICK = 0.005  # s: the scrubber's step, one control tick


@dataclass
class Ghost:
    rec: Recording
    scene: ReplayScene
    view: MujocoSceneView

    def curve(self) -> tuple[str, np.ndarray, np.ndarray]:
        """(method, t from its first tick, ½(φ₁+φ₂)) for the angle plot."""
        return self.rec.method, self.rec.t - self.rec.t[0], self.rec.mean_angle_deg()


@dataclass
class ReplayState:
    rec: Recording
    scene: ReplayScene
    series: PlotSeries
    t: float = 0.0
    playing: bool = False
    ghosts: list[Ghost] = field(default_factory=list)


class Timeline:
    """Builds its controls in the current GUI container (the app's Replay tab)."""

    def __init__(self, server: viser.ViserServer, session: FrameSource, feedback: Feedback,
                 on_restored: Callable[[], None], files: PageFiles, offset: Callable[[], np.ndarray] = lambda: np.zeros(3),
                 out_dir: Path = Path("out")):
        self.server, self.session, self.feedback, self.on_restored = server, session, feedback, on_restored
        self.files = files  # the paths the page may read
        self.out_dir = out_dir
        self.replay: ReplayState | None = None
        self.live_ghosts: list[Ghost] = []
        # GUI callbacks (viser's thread pool), the compare worker and the render thread all
        # touch the replay state and the ghosts.
        self._lock = threading.RLock()
        self._labels: dict[str, Path] = {}  # the episode list: label → log
        self._described: dict[Path, str] = {}
        self._last_wall = time.perf_counter()
        gui = server.gui
        self.episode = gui.add_dropdown("Episode", (NONE,), initial_value=NONE,
                                        hint="This session's episodes (method · object · outcome · angle at lift), "
                                             "and opened logs")
        self.time = gui.add_slider("Time (s)", 0.0, 1.0, TICK, 0.0, hint="Scrub the replayed episode")
        self.play = gui.add_checkbox("Play", False)
        self.speed = gui.add_dropdown("Speed", SPEEDS, initial_value="1")
        self.btn_live = gui.add_button("Back to live", icon=viser.Icon.PLAYER_PLAY)
        self.btn_export = gui.add_button("Export replay", icon=viser.Icon.DOWNLOAD,
                                         hint="A self-contained HTML viewer (no Python needed), downloaded "
                                              "and written on the server")
        with gui.add_folder("Open a log", expand_by_default=False):
            self.path = gui.add_text("Log file", "", hint="An episode log from reflexviz episode, study or this app")
            self.btn_open = gui.add_button("Open log file")
            self.upload = gui.add_upload_button("Upload a log", mime_type="*/*")
        with gui.add_folder("Tuning marks", expand_by_default=False):
            self.history = gui.add_markdown("")
            self.mark = gui.add_dropdown("Tuning mark", ("–",), initial_value="–")
            self.btn_restore = gui.add_button("Restore settings at mark")
        with gui.add_folder("Compare methods"):
            self.btn_compare = gui.add_button(
                "Compare methods", icon=viser.Icon.LAYERS_SUBTRACT,
                hint="Simulate the other two methods from this initial state, then run this one live "
                     "beside them as ghosts (each on its own table)")
            self.btn_clear = gui.add_button("Clear ghosts", icon=viser.Icon.ERASER)
        fb = feedback
        self.episode.on_update(lambda e: fb.guard(self._pick_episode, e.client))
        self.btn_open.on_click(lambda e: fb.guard(lambda: self.open(self.files.readable(self.path.value)), e.client))
        self.upload.on_upload(lambda e: fb.guard(self._uploaded, e.client))
        self.time.on_update(lambda _: self._scrub())
        self.play.on_update(lambda _: self._set_playing())
        self.btn_live.on_click(lambda _: self.back_to_live())
        self.btn_export.on_click(lambda e: self._export(e.client))
        self.btn_restore.on_click(lambda e: fb.guard(self._restore, e.client))
        self.btn_clear.on_click(lambda e: fb.guard(self.clear_ghosts, e.client, done="Ghosts cleared"))
        self.btn_compare.on_click(lambda e: self._compare(offset(), e.client))

    # Loading ----------------------------------------------------------------------------------
    def open(self, path: Path, ghosts: tuple[Path, ...] = ()) -> Recording:
        """Replay a log in the scene (LogError: a clear message naming the file)."""
        rec = Recording.load(path)  # the slow part, outside the lock: the render thread keeps going
        scene = ReplayScene(rec)
        ghost_recs = [Recording.load(g) for g in ghosts]
        with self._lock:
            self.clear_ghosts()
            self._drop_replay_ghosts()
            self.replay = ReplayState(rec, scene, replay_series(rec))
            for k, g in enumerate(ghost_recs):
                self.replay.ghosts.append(self._ghost(g, k))
            self.time.max = max(round(rec.duration / TICK) * TICK, TICK)
            self.time.value = 0.0
            label = self._add(path, rec)
            if self.episode.value != label:
                self.episode.value = label
            marks = rec.param_marks
            self.history.content = ("**Tuning history**  \n" + "  \n".join(
                f"{t:.3f} s: " + ", ".join(f"{k}={v}" for k, v in p.items() if rec.header.get("params", {}).get(k) != v)
                for t, p in marks)) if marks else "No parameter changes in this episode."
            self.mark.options = tuple(f"{t:.3f} s" for t, _ in marks) or ("–",)
            return rec

    def _ghost(self, rec: Recording, k: int) -> Ghost:
        scene = ReplayScene(rec)
        return Ghost(rec, scene, add_ghost(self.server, scene, k))

    def _add(self, path: Path, rec: Recording | None = None) -> str:
        """The episode's entry in the list (added if new)."""
        if path not in self._described:
            text = describe(rec if rec is not None else Recording.load(path))
            label = text if text not in self._labels else f"{text} ({path.stem})"
            self._described[path], self._labels[label] = label, path
            self.episode.options = (NONE, *self._labels)
        return self._described[path]

    def poll_new_logs(self) -> None:
        """List the session's episodes whose recording has ended (a log being written is not yet)."""
        for p in self.session.logs:
            if p not in self._described and p not in self._recording():
                try:
                    self._add(p)
                except (LogError, OSError):  # an episode that recorded nothing: nothing to list
                    self._described[p] = ""

    def _recording(self) -> tuple[Path, ...]:
        log = self.session.recording
        return () if log is None else (log,)

    def _pick_episode(self) -> None:
        if self.episode.value == NONE:
            self.back_to_live()
            return
        path = self._labels.get(self.episode.value)
        if path is not None and (self.replay is None or self.replay.rec.path != path):
            self.open(path)

    def _uploaded(self) -> None:
        f = self.upload.value
        target = self.out_dir / "uploads" / Path(f.name).name
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(f.content)
        self.open(target)

    # Playback ---------------------------------------------------------------------------------
    def _scrub(self) -> None:
        if self.replay is not None:
            self.replay.t = float(self.time.value)

    def _set_playing(self) -> None:
        if self.replay is not None:
            self.replay.playing = bool(self.play.value)
            self._last_wall = time.perf_counter()

    def back_to_live(self) -> None:
        with self._lock:
            self._drop_replay_ghosts()
            self.replay = None
            self.play.value = False
            if self.episode.value != NONE:
                self.episode.value = NONE

    def _drop_replay_ghosts(self) -> None:
        if self.replay is not None:
            for g in self.replay.ghosts:
                g.view.remove()
            self.replay.ghosts.clear()

    @property
    def replaying(self) -> bool:
        return self.replay is not None

    def current(self) -> Frame | None:
        """The replay frame to show now, or None when live (advances the playback clock)."""
        with self._lock:
            now = time.perf_counter()
            dt, self._last_wall = now - self._last_wall, now
            r = self.replay
            if r is None:
                return None
            if r.playing:
                r.t = min(r.t + dt * float(self.speed.value), r.rec.duration)
                self.time.value = round(r.t / TICK) * TICK
                if r.t >= r.rec.duration:
                    r.playing = False
                    self.play.value = False
            frame = r.scene.frame(r.rec.index_at(r.t))
            for g in r.ghosts:
                self._pose_ghost(g, r.t)
            return frame

    def shown(self) -> Frame | None:
        """The replay frame at the cursor, or None when live (the playback clock left as it is:
        a stream beside the page reads what the page shows)."""
        with self._lock:
            r = self.replay
            return None if r is None else r.scene.frame(r.rec.index_at(r.t))

    def _pose_ghost(self, g: Ghost, t: float) -> None:
        gf = g.scene.frame(g.rec.index_at(t))
        g.view.update(gf.body_xpos, gf.body_xquat)

    def follow_live(self, frame: Frame) -> None:
        """Live compare: the ghosts sit at the live episode's simulated time."""
        with self._lock:
            for g in self.live_ghosts:
                self._pose_ghost(g, frame.time)

    # What the app shows -------------------------------------------------------------------------
    def plot_series(self) -> PlotSeries | None:
        """The replayed episode's plots, or None when live."""
        r = self.replay
        return None if r is None else r.series

    @property
    def cursor(self) -> float | None:
        """The replayed time (s from the first tick), None when live."""
        r = self.replay
        return None if r is None else r.t

    def ghost_curves(self) -> tuple[tuple[str, np.ndarray, np.ndarray], ...]:
        with self._lock:
            ghosts = self.replay.ghosts if self.replay is not None else self.live_ghosts
            return tuple(g.curve() for g in ghosts)

    def overlay_params(self) -> tuple[float, float] | None:
        """(stable threshold, δ) in degrees that the replayed episode ran with at the time shown
        (its log's own), None when live."""
        r = self.replay
        if r is None:
            return None
        p = params_at(r.rec, r.t)
        return float(p.get("stable_threshold_deg", np.nan)), float(p.get("delta_deg", np.nan))

    def readout(self, frame: Frame) -> str:
        """The replay's line of the readouts: where in the episode the frame is."""
        r = self.replay
        assert r is not None
        return (f"**replay** · t = {frame.time - r.rec.t[0]:.3f} s of {r.rec.duration:.3f} s · "
                f"tick {frame.tick + 1} of {len(r.rec.t)} · {r.rec.path.name}")

    # Tuning marks, export, compare -------------------------------------------------------------
    def _restore(self) -> None:
        if self.replay is None or not self.replay.rec.param_marks:
            raise ValueError("no tuning mark to restore: open an episode with parameter changes")
        labels = [f"{t:.3f} s" for t, _ in self.replay.rec.param_marks]
        if self.mark.value not in labels:
            raise ValueError("pick a tuning mark first")
        params = self.replay.rec.param_marks[labels.index(self.mark.value)][1]
        p = logged_params(params)
        self.session.set_params(p)
        self.on_restored()
        self.feedback.ok(f"Restored the settings of {self.mark.value}")

    def _export(self, client: viser.ClientHandle | None) -> Path | None:
        from reflexviz.app.export import export_replay

        if self.replay is None:
            self.feedback.refused("open an episode to export first (Episode, above)", client)
            return None
        r = self.replay
        progress = self.feedback.progress("Export replay", f"writing {r.rec.path.stem} …", client)
        try:
            out = self.out_dir / "exports" / r.rec.path.stem
            path = export_replay(r.rec, out, tuple(g.rec for g in r.ghosts))
        except (ValueError, OSError) as e:
            progress.failed(str(e))
            return None
        if client is not None:
            client.send_file_download(f"{r.rec.path.stem}.html", path.read_bytes(), save_immediately=True)
        progress.done(f"Exported {path}" + (" (downloaded)" if client is not None else ""))
        return path

    def _compare(self, offset: np.ndarray, client: viser.ClientHandle | None) -> None:
        try:
            self.start_compare(offset, client)  # its progress toast answers from here on
        except ValueError as e:
            self.feedback.refused(str(e), client)

    def clear_ghosts(self) -> None:
        with self._lock:
            for g in self.live_ghosts:
                g.view.remove()
            self.live_ghosts.clear()

    def start_compare(self, offset: np.ndarray, client: viser.ClientHandle | None = None,
                      done: Callable[[], None] | None = None) -> threading.Thread:
        """Simulate the other two methods from the session's initial state (in the background),
        then reset the live session and run its method beside them as ghosts."""
        from reflexviz.studies.compare import run_methods
        from reflexviz.studies.episode import EpisodeConfig, Simulation

        s = self.session
        if s.simulation is None:
            raise ValueError("compare runs in simulation only")
        method = s.params.method
        cfg = EpisodeConfig(object=s.object_spec, method=method, offset=tuple(map(float, offset)),  # type: ignore[arg-type]
                            yaw_deg=float(np.degrees(s.simulation.start_pose.yaw)), seed=s.seed, controller=s.params,
                            sensor=s.sensor, scene=s.robot.spec.path)
        out = self.out_dir / "compare" / datetime.now().strftime("%Y%m%d-%H%M%S")
        others = tuple(m for m in METHODS if m != method)
        progress = self.feedback.progress("Compare methods", f"simulating {others[0]} (1 of {len(others)}) …", client)

        sim = Simulation(s.robot, s.collision)  # the scene's one model; each run evaluates its own data

        def work() -> None:
            try:
                logs = []
                for k, m in enumerate(others):
                    progress.update(f"simulating {m} ({k + 1} of {len(others)}) …")
                    logs.append(Path(run_methods(cfg, out, sim, (m,))[m]["log"]))
                ghosts = [Recording.load(p) for p in logs]
                with self._lock:
                    self.clear_ghosts()
                    for k, rec in enumerate(ghosts):
                        self.live_ghosts.append(self._ghost(rec, k))
                s.reset()
                s.reach(offset)
                progress.done(f"{method} live, {', '.join(others)} as ghosts beside it ({out})")
            except Exception as e:  # shown, never raised into viser's thread pool
                progress.failed(str(e))
            if done:
                done()

        thread = threading.Thread(target=work, daemon=True)
        thread.start()
        return thread
