"""The app's timeline: replay any recent or loaded episode log in the scene (robot, object,
overlays and plots in sync, play/pause/speed), its tuning marks with "restore", export, and
the compare run whose other methods follow the live one as ghosts."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

import numpy as np
import viser

from reflexviz.app.export import add_ghost
from reflexviz.app.replay import ReplayScene
from reflexviz.app.scene_view import MujocoSceneView
from reflexviz.runtime.session import Frame, Session
from reflexviz.config import METHODS, ControllerParams, validated
from reflexviz.recording import Recording

SPEEDS = ("0.25", "0.5", "1", "2", "4")
NONE = "(live)"


@dataclass
class Ghost:
    rec: Recording
    scene: ReplayScene
    view: MujocoSceneView


@dataclass
class ReplayState:
    rec: Recording
    scene: ReplayScene
    t: float = 0.0
    playing: bool = False
    ghosts: list[Ghost] = field(default_factory=list)


class Timeline:
    def __init__(self, app, out_dir: Path = Path("out")):

        self.app = app
        self.session: Session = app.session
        self.server: viser.ViserServer = app.server
        self.out_dir = out_dir
        self.replay: ReplayState | None = None
        self.live_ghosts: list[Ghost] = []
        # GUI callbacks (viser's thread pool), the compare worker and the render thread all
        # touch the replay state and the ghosts.
        self._lock = threading.RLock()
        self._known: list[Path] = []
        self._last_wall = time.perf_counter()
        gui = self.server.gui
        with gui.add_folder("Replay", expand_by_default=False):
            self.episode = gui.add_dropdown("Episode", (NONE,), initial_value=NONE,
                                            hint="Recent episodes of this session, and opened logs")
            self.path = gui.add_text("Log file", "", hint="An episode log from reflexviz episode, study or this app")
            self.btn_open = gui.add_button("Open log file")
            self.upload = gui.add_upload_button("Upload a log", mime_type="*/*")
            self.time = gui.add_slider("Time (s)", 0.0, 1.0, 0.005, 0.0)
            self.play = gui.add_checkbox("Play", False)
            self.speed = gui.add_dropdown("Speed", SPEEDS, initial_value="1")
            self.btn_live = gui.add_button("Back to live", icon=viser.Icon.PLAYER_PLAY)
            self.btn_export = gui.add_button("Export replay", icon=viser.Icon.DOWNLOAD,
                                             hint="A self-contained HTML viewer, no Python needed")
            self.history = gui.add_markdown("")
            self.mark = gui.add_dropdown("Tuning mark", ("–",), initial_value="–")
            self.btn_restore = gui.add_button("Restore settings at mark")
        self.episode.on_update(lambda _: app._guard(self._pick_episode))
        self.btn_open.on_click(lambda _: app._guard(lambda: self.open(app.files.readable(self.path.value))))
        self.upload.on_upload(lambda _: app._guard(self._uploaded))
        self.time.on_update(lambda _: self._scrub())
        self.play.on_update(lambda _: self._set_playing())
        self.btn_live.on_click(lambda _: self.back_to_live())
        self.btn_export.on_click(lambda _: app._guard(self._export))
        self.btn_restore.on_click(lambda _: app._guard(self._restore))

    # Loading ----------------------------------------------------------------------------------
    def open(self, path: Path, ghosts: tuple[Path, ...] = ()) -> Recording:
        """Replay a log in the scene (LogError: a clear message naming the file)."""
        rec = Recording.load(path)  # the slow part, outside the lock: the render thread keeps going
        scene = ReplayScene(rec)
        ghost_recs = [Recording.load(g) for g in ghosts]
        with self._lock:
            self.clear_ghosts()
            self._drop_replay_ghosts()
            self.replay = ReplayState(rec, scene)
            for k, g in enumerate(ghost_recs):
                self.replay.ghosts.append(self._ghost(g, k))
            self.time.max = max(rec.duration, 0.005)
            self.time.value = 0.0
            if path not in self._known:
                self._known.append(path)
                self._refresh_episodes()
            self.episode.value = self._label(path)
            marks = rec.param_marks
            self.history.content = ("**Tuning history**  \n" + "  \n".join(
                f"{t:.2f} s: " + ", ".join(f"{k}={v}" for k, v in p.items() if rec.header.get("params", {}).get(k) != v)
                for t, p in marks)) if marks else "No parameter changes in this episode."
            self.mark.options = tuple(f"{t:.2f} s" for t, _ in marks) or ("–",)
            return rec

    def _ghost(self, rec: Recording, k: int) -> Ghost:
        scene = ReplayScene(rec)
        return Ghost(rec, scene, add_ghost(self.server, scene, k))

    def _label(self, path: Path) -> str:
        return path.name

    def _refresh_episodes(self) -> None:
        for p in self.session.logs:
            if p not in self._known:
                self._known.append(p)
        self.episode.options = (NONE, *(self._label(p) for p in self._known))

    def poll_new_logs(self) -> None:
        if any(p not in self._known for p in self.session.logs):
            self._refresh_episodes()

    def _pick_episode(self) -> None:
        if self.episode.value == NONE:
            self.back_to_live()
            return
        for p in self._known:
            if self._label(p) == self.episode.value and (self.replay is None or self.replay.rec.path != p):
                self.open(p)
                return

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
                self.time.value = round(r.t / 0.005) * 0.005
                if r.t >= r.rec.duration:
                    r.playing = False
                    self.play.value = False
            frame = r.scene.frame(r.rec.index_at(r.t))
            for g in r.ghosts:
                self._pose_ghost(g, r.t)
            return frame

    def _pose_ghost(self, g: Ghost, t: float) -> None:
        gf = g.scene.frame(g.rec.index_at(t))
        g.view.update(gf.body_xpos, gf.body_xquat)

    def follow_live(self, frame: Frame) -> None:
        """Live compare: the ghosts sit at the live episode's simulated time."""
        with self._lock:
            for g in self.live_ghosts:
                self._pose_ghost(g, frame.time)

    def plot_series(self) -> tuple[np.ndarray, ...] | None:
        """(t, mean angle, both-contact marks, f) of the replayed episode, or None when live."""
        if self.replay is None:
            return None
        rec = self.replay.rec
        t = rec.t - rec.t[0]
        mean = rec.mean_angle_deg()
        return t, mean, np.where(np.isfinite(mean), mean, np.nan), 2 * mean

    # Tuning marks, export, compare -------------------------------------------------------------
    def _restore(self) -> None:
        if self.replay is None or not self.replay.rec.param_marks:
            raise ValueError("no tuning mark to restore: open an episode with parameter changes")
        labels = [f"{t:.2f} s" for t, _ in self.replay.rec.param_marks]
        if self.mark.value not in labels:
            raise ValueError("pick a tuning mark first")
        params = self.replay.rec.param_marks[labels.index(self.mark.value)][1]
        p = validated(ControllerParams(**params))
        self.session.set_params(p)
        self.app.sync_fields()
        self.app.message.content = f"Restored the settings of {self.mark.value}"

    def _export(self) -> Path:
        from reflexviz.app.export import export_replay

        if self.replay is None:
            raise ValueError("open an episode to export first")
        r = self.replay
        out = self.out_dir / "exports" / r.rec.path.stem
        path = export_replay(r.rec, out, tuple(g.rec for g in r.ghosts))
        self.app.message.content = f"Exported {path}"
        return path

    def clear_ghosts(self) -> None:
        with self._lock:
            for g in self.live_ghosts:
                g.view.remove()
            self.live_ghosts.clear()

    def start_compare(self, offset: np.ndarray, done=None) -> threading.Thread:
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
        self.app.message.content = f"Compare: simulating {', '.join(others)} …"

        sim = Simulation(s.robot, s.collision)  # the scene's one model; each run evaluates its own data

        def work() -> None:
            try:
                results = run_methods(cfg, out, sim, others)
                ghosts = [Recording.load(Path(results[m]["log"])) for m in others]
                with self._lock:
                    self.clear_ghosts()
                    for k, rec in enumerate(ghosts):
                        self.live_ghosts.append(self._ghost(rec, k))
                s.reset()
                s.reach(offset)
                self.app.message.content = f"Compare: {method} live, {', '.join(others)} as ghosts ({out})"
            except Exception as e:  # shown, never raised into viser's thread pool
                self.app.message.content = f"**Compare failed:** {e}"
            if done:
                done()

        thread = threading.Thread(target=work, daemon=True)
        thread.start()
        return thread

