"""The web app: a viser view on a :class:`~reflexviz.runtime.session.Session`.

It owns no control state. GUI callbacks validate and forward requests to the session;
a render thread reads the session's latest frame at ``fps`` and moves body frames,
overlays, the mode banner, readouts and plots.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import fields
from pathlib import Path

import numpy as np
import pinocchio as pin
import viser
import viser.uplot

from reflexviz._pacing import Deadline
from reflexviz.app.access import is_local, new_token, viser_server
from reflexviz.app.overlays import NAMES as OVERLAY_NAMES
from reflexviz.app.overlays import Overlays
from reflexviz.app.page_files import PageFiles
from reflexviz.app.reach_target import ReachTarget
from reflexviz.app.safety_panel import SafetyPanel, control_readout, safety_banner_html
from reflexviz.app.scene_view import MujocoSceneView
from reflexviz.runtime.session import Frame, Session
from reflexviz.app.timeline import Timeline
from reflexviz.config import ControllerParams, Preset, SensorParams, metadata
from reflexviz.control.controller import Phase

PHASE_COLOURS = {
    Phase.IDLE: "#6c757d", Phase.REACHING: "#0d6efd", Phase.CLOSING: "#fd7e14", Phase.ADJUSTING: "#d63384",
    Phase.STABLE: "#198754", Phase.LIFTING: "#20c997", Phase.HOLDING: "#198754", Phase.RELEASING: "#6f42c1",
    Phase.FAULT: "#dc3545",
}
PLOT_EVERY = 3  # render frames per plot update


def gui_fields(cls: type) -> tuple:
    """The parameters of ``cls`` that get a field in the GUI (``slider`` in their metadata)."""
    return tuple(f for f in fields(cls) if f.metadata.get("slider"))


def _step(lo: float, hi: float) -> float:
    """A slider step of about 1/200 of the range, rounded to a power of ten."""
    return 10.0 ** math.floor(math.log10((hi - lo) / 200.0))


def banner_html(phase: Phase, reason: str = "", replay: bool = False) -> str:
    colour = PHASE_COLOURS[phase]
    extra = f"<div style='font-size:0.8em;font-weight:normal'>{reason}</div>" if reason else ""
    border = "border:4px dashed #212529;" if replay else ""
    return (f"<div id='reflexviz-mode' data-mode='{phase.value}' data-replay='{str(replay).lower()}' "
            f"style='background:{colour};color:white;{border}"
            f"padding:6px 10px;border-radius:6px;font-weight:bold;font-size:1.3em;text-align:center'>"
            f"{'REPLAY · ' if replay else ''}{phase.value.upper()}{extra}</div>")


class App:
    """One viser server showing one session."""

    def __init__(self, session: Session, host: str = "127.0.0.1", port: int = 8080, fps: float = 30.0,
                 presets_dir: Path = Path("out/presets"), page_reads: tuple[Path, ...] = ()):
        self.session = session
        self.fps = fps
        self.presets_dir = presets_dir
        self.files = PageFiles(presets_dir.parent, tuple(page_reads))  # what the page may write and read
        self.token = None if is_local(host) else new_token()  # served to the network: the URL carries it
        self.server = viser_server(host, port, self.token, label="reflexviz", verbose=False)
        self.server.scene.set_up_direction("+z")
        self.server.initial_camera.position = (1.05, -0.55, 0.55)
        self.server.initial_camera.look_at = (0.5, 0.0, 0.12)
        self._model = None
        self.view: MujocoSceneView | None = None
        robot = session.robot
        self.overlays = Overlays(self.server, robot.num_fingers, robot.tip_radii, robot.reference_directions)
        self._rendered = 0
        self._render_times: list[float] = []
        self._running = threading.Event()
        self._thread: threading.Thread | None = None
        self._dragging_palm = False
        self._reverting = False
        self._dragging_object = False
        self._build_gui()
        self._build_gizmos()
        self.timeline = Timeline(self, out_dir=presets_dir.parent)
        self.btn_compare.on_click(lambda _: self._guard(
            lambda: self.timeline.start_compare(np.array(self.perception_error.value))))

    # GUI -----------------------------------------------------------------------------------
    def _build_gui(self) -> None:
        gui = self.server.gui
        s = self.session
        self.banner = gui.add_html(banner_html(Phase.IDLE))
        self.message = gui.add_markdown("")
        self.hardware = s.safety is not None  # a robot link: the Safety panel, no object controls
        self.safety_panel = SafetyPanel(gui, s, self._guard) if self.hardware else None
        with gui.add_folder("Grasp"):
            method = metadata(ControllerParams, "method")
            self.method = gui.add_dropdown(method["label"], method["choices"], initial_value=s.params.method,
                                           hint=method["doc"])
            self.btn_reach = gui.add_button("Reach + grasp", icon=viser.Icon.TARGET,
                                            hint="Reach the object (plus the perception error below), then grasp")
            self.btn_grasp = gui.add_button("Reflexive grasp", color="green", icon=viser.Icon.HAND_GRAB,
                                            hint="Close → adjust → stable → lift, from the current pose (g)")
            self.btn_lift = gui.add_button("Lift", icon=viser.Icon.ARROW_UP)
            self.btn_release = gui.add_button("Release", icon=viser.Icon.HAND_STOP)
            self.btn_reset = gui.add_button("Reset", color="red", icon=viser.Icon.REFRESH, hint="(r)")
            self.pause = gui.add_checkbox("Pause", False, hint="(p)")
            self.btn_step = gui.add_button("Step one tick", icon=viser.Icon.PLAYER_TRACK_NEXT)
            self.btn_compare = gui.add_button("Compare methods", icon=viser.Icon.LAYERS_SUBTRACT,
                                              hint="Simulate the other two methods from this initial state and "
                                                   "show them as ghosts beside the live one")
            self.perception_error = gui.add_vector3("Perception error (m)", (0.0, 0.0, 0.0), step=0.001,
                                                    hint="Reach target minus object centre, as in Sec. IV-C")
            self.reach_target = ReachTarget(self.server, s.frame.tip_x.mean(axis=0)) if self.hardware else None
        with gui.add_folder("Object", visible=not self.hardware):
            self.object_spec = gui.add_text("Spec", s.object_spec, hint="box:XxYxZ, cylinder:RxH, ellipsoid:AxBxC, sphere:R, capsule:RxL, mesh:FILE[:SCALE]")
            self.btn_object = gui.add_button("Apply object")
            self.btn_randomise = gui.add_button("Randomise object", icon=viser.Icon.DICE)
            self.object_yaw = gui.add_slider("Yaw (deg)", -90.0, 90.0, 1.0, 0.0)
        with gui.add_folder("Controller"):
            self.sliders: dict[str, viser.GuiInputHandle] = {}
            for f in gui_fields(ControllerParams):
                self.sliders[f.name] = self._slider(f, getattr(s.params, f.name), "controller")
        with gui.add_folder("Sensor", expand_by_default=False):
            for f in gui_fields(SensorParams):
                self.sliders[f.name] = self._slider(f, getattr(s.sensor, f.name), "sensor")
        with gui.add_folder("Presets", expand_by_default=False):
            self.preset_path = gui.add_text("File", str(self.presets_dir / "preset.toml"))
            self.btn_save = gui.add_button("Save preset")
            self.btn_load = gui.add_button("Load preset")
        with gui.add_folder("Overlays", expand_by_default=False):
            self.overlay_toggles = {n: gui.add_checkbox(n, True) for n in OVERLAY_NAMES}
            self.show_collision = gui.add_checkbox("collision geoms", False)
        with gui.add_folder("Readouts"):
            self.readout = gui.add_markdown("")
        with gui.add_folder("Plots") as self.plots_folder:
            empty = (np.zeros(1), np.full(1, np.nan), np.full(1, np.nan))
            self._angle_ghosts: tuple[str, ...] | None = None
            self.angle_plot = self._angle_plot(())
            self.f_plot = gui.add_uplot(
                empty, (viser.uplot.Series(label="t (s)"),
                        viser.uplot.Series(label="f (deg)", stroke="#0d6efd", width=2),
                        viser.uplot.Series(label="threshold 2·thr (deg)", stroke="#198754", dash=[6, 4])),
                title="Stability f and threshold", aspect=1.6)
            self.qp_plot = gui.add_uplot(
                (np.zeros(1), np.zeros(1)),
                (viser.uplot.Series(label="t (s)"), viser.uplot.Series(label="QP solve (µs)", stroke="#6f42c1")),
                title="QP solve time", aspect=1.6)

        self.method.on_update(lambda _: self._guard(lambda: s.set_param("method", self.method.value)))
        self.btn_reach.on_click(lambda _: self._guard(lambda: s.reach(
            np.array(self.perception_error.value), target=self.reach_target.value if self.reach_target else None)))
        self.btn_grasp.on_click(lambda _: self._guard(s.grasp))
        self.btn_lift.on_click(lambda _: self._guard(s.lift))
        self.btn_release.on_click(lambda _: self._guard(s.release))
        self.btn_reset.on_click(lambda _: self._guard(s.reset))
        self.pause.on_update(lambda _: s.set_paused(self.pause.value))
        self.btn_step.on_click(lambda _: s.step_once())
        self.btn_object.on_click(lambda _: self._guard(
            lambda: s.set_object_spec(self.files.object_spec(self.object_spec.value))))
        self.btn_randomise.on_click(lambda _: self._guard(self._randomise))
        self.object_yaw.on_update(lambda _: self._guard(self._set_yaw))
        self.btn_save.on_click(lambda _: self._guard(self._save_preset))
        self.btn_load.on_click(lambda _: self._guard(self._load_preset))
        for name, toggle in self.overlay_toggles.items():
            toggle.on_update(lambda e, name=name: self.overlays.set_enabled(name, e.target.value))
        self.show_collision.on_update(lambda _: self.view and self.view.show_collision(self.show_collision.value))
        # Keyboard shortcuts (viser commands with hotkeys).
        for label, key, fn in (("Reflexive grasp", "G", s.grasp), ("Reset", "R", s.reset),
                               ("Pause / resume", "P", lambda: setattr(self.pause, "value", not self.pause.value))):
            cmd = gui.add_command(label, hotkey=key)  # type: ignore[arg-type]
            cmd.on_trigger(lambda _, fn=fn: self._guard(fn))

    def _slider(self, f, value: float, group: str) -> viser.GuiInputHandle:
        lo, hi = f.metadata["range"]
        unit = f.metadata["unit"]
        label = f"{f.metadata['label']} ({unit})" if unit else f.metadata["label"]
        handle = self.server.gui.add_number(label, float(value), min=float(lo), max=float(hi), step=_step(lo, hi),
                                            hint=f"{f.metadata['doc']}; range [{lo}, {hi}] {unit}")
        handle.on_update(lambda _, name=f.name, group=group, h=handle: self._set_value(group, name, h))
        return handle

    def _set_value(self, group: str, name: str, handle: viser.GuiInputHandle) -> None:
        """Validate a typed or slid value; out of range is refused with a message and the field reverts."""
        s = self.session
        current = getattr(s.params if group == "controller" else s.sensor, name)
        if self._reverting or handle.value == current:
            return
        try:
            if group == "controller":
                s.set_param(name, float(handle.value))
            else:
                s.set_sensor_param(name, float(handle.value))
            self.message.content = ""
        except (ValueError, TypeError) as e:
            self.message.content = f"**Refused:** {e}"
            self._reverting = True
            try:
                handle.value = current  # the field shows the value in force
            finally:
                self._reverting = False

    def _guard(self, fn) -> None:
        try:
            fn()
            self.message.content = ""
        except (ValueError, OSError) as e:
            self.message.content = f"**Refused:** {e}"

    def _randomise(self) -> None:
        spec = self.session.randomise(np.random.default_rng())
        self.object_spec.value = spec

    def _set_yaw(self) -> None:
        s = self.session
        s.set_object(s.frame.object_position, math.radians(float(self.object_yaw.value)))

    def _save_preset(self) -> None:
        path = self.files.writable(self.preset_path.value)
        path.parent.mkdir(parents=True, exist_ok=True)
        Preset(self.session.params, self.session.sensor).save(path)
        self.message.content = f"Saved {path}"

    def _load_preset(self) -> None:
        preset = Preset.load(self.files.readable(self.preset_path.value))
        s = self.session
        s.set_params(preset.controller)
        for f in gui_fields(SensorParams):
            s.set_sensor_param(f.name, getattr(preset.sensor, f.name))
        self.sync_fields()

    # Gizmos --------------------------------------------------------------------------------
    def _build_gizmos(self) -> None:
        f = self.session.frame
        self.palm_gizmo = self.server.scene.add_transform_controls(
            "/gizmos/pre_closure", scale=0.12, position=f.palm.translation, wxyz=pin.Quaternion(f.palm.rotation).coeffs()[[3, 0, 1, 2]])
        self.object_gizmo = self.server.scene.add_transform_controls(
            "/gizmos/object", scale=0.08, disable_rotations=True,
            position=np.nan_to_num(f.object_position), visible=not self.hardware)  # no object pose on hardware

        @self.palm_gizmo.on_update
        def _(event) -> None:
            self._dragging_palm = event.phase != "end"
            g = self.palm_gizmo
            w, x, y, z = g.wxyz
            target = pin.SE3(pin.Quaternion(w, x, y, z).normalized().matrix(), np.array(g.position))
            self._guard(lambda: self.session.move_palm(target))

        @self.object_gizmo.on_update
        def _(event) -> None:
            s = self.session
            if event.phase == "end":
                self._dragging_object = False
                s.release_object()  # the spring lets go when the drag ends
                return
            self._dragging_object = True
            self._guard(lambda: s.set_object(np.array(self.object_gizmo.position), math.radians(float(self.object_yaw.value))))

    # Rendering -------------------------------------------------------------------------------
    def sync_fields(self) -> None:
        """Show the session's parameters in the fields (after a preset or a restored mark)."""
        s = self.session
        for name, h in self.sliders.items():
            h.value = getattr(s.params if hasattr(s.params, name) else s.sensor, name)
        self.method.value = s.params.method

    def render(self, frame: Frame | None = None) -> None:
        """Show one frame: the replayed one if the timeline is replaying, else the session's
        (the render thread calls this at ``fps``)."""
        replaying = False
        if frame is None:
            replayed = self.timeline.current()
            replaying = replayed is not None
            frame = replayed or self.session.frame
        if not replaying:
            self.timeline.follow_live(frame)
        with self.server.atomic():
            if frame.model is not self._model:
                if self.view is not None:
                    self.view.remove()
                tips = {frame.model.geom(t.geom).id for t in self.session.robot.spec.fingertips}
                self.view = MujocoSceneView(self.server, frame.model, always_show=tips)
                self.view.show_collision(self.show_collision.value)
                self._model = frame.model
            assert self.view is not None
            self.view.update(frame.body_xpos, frame.body_xquat)
            p = self.session.params
            self.overlays.update(frame, p.stable_threshold_deg, p.delta_deg)
            reason = frame.info.reason if frame.info is not None and frame.phase is Phase.FAULT else ""
            html = safety_banner_html(frame) or banner_html(frame.phase, reason, replay=replaying)
            if self.banner.content != html:
                self.banner.content = html
            # The pre-closure gizmo is a tool for the idle robot; during a grasp it would hide the hand.
            self.palm_gizmo.visible = frame.phase is Phase.IDLE or self._dragging_palm
            if not self._dragging_palm and (frame.phase is not Phase.IDLE or frame.palm_target is None):
                self.palm_gizmo.position = frame.palm.translation
                self.palm_gizmo.wxyz = pin.Quaternion(frame.palm.rotation).coeffs()[[3, 0, 1, 2]]
            if not self._dragging_object and not self.hardware:
                self.object_gizmo.position = frame.object_position
            if self._rendered % PLOT_EVERY == 0:
                if self.safety_panel is not None and not replaying:
                    self.safety_panel.update(frame)
                self._update_readouts(frame)
                self._update_plots()
                self.timeline.poll_new_logs()
        self._rendered += 1
        self._render_times.append(time.perf_counter())
        if frame.message and not self.message.content:
            self.message.content = f"**{frame.message}**"

    def _update_readouts(self, frame: Frame) -> None:
        info = frame.info
        tips = " · ".join(f"tip {i + 1}: p={frame.probabilities[i]:.2f}, F={frame.forces[i]:.1f} N"
                          for i in range(len(frame.probabilities)))
        mean = f"{math.degrees(info.mean_angle):.1f}°" if info is not None and np.all(np.isfinite(info.angles)) else "–"
        self.readout.content = (
            f"t = {frame.time:.2f} s · episode {frame.episode}  \n"
            f"{control_readout(frame)} · render {self.render_rate_hz():.0f} Hz  \n"
            f"QP {info.qp_status if info else '–'} in {frame.qp_time_us:.0f} µs  \n"
            f"½(φ₁+φ₂) = {mean}  \n{tips}")

    def _angle_plot(self, ghosts: tuple[str, ...]) -> viser.GuiUplotHandle:
        """The mean-angle plot (Fig. 11): the run, its both-contact marks, tuning marks, and one
        curve per compared method (rebuilt when that set changes)."""
        from reflexviz.studies.compare import METHOD_COLOURS

        first = self._angle_ghosts is None  # built inside the Plots folder's own with-block
        order = None if first else self.angle_plot.order
        if not first:
            self.angle_plot.remove()
        self._angle_ghosts = ghosts
        series = [viser.uplot.Series(label="t (s)"),
                  viser.uplot.Series(label="½(φ₁+φ₂) (deg)", stroke="#d63384", width=2),
                  viser.uplot.Series(label="both in contact", stroke="#198754", width=0, points={"show": True, "size": 3}),
                  viser.uplot.Series(label="tuning mark", stroke="#000000", width=0, points={"show": True, "size": 9})]
        series += [viser.uplot.Series(label=f"{m} (ghost)", stroke="#%02x%02x%02x" % METHOD_COLOURS.get(m, (120, 120, 120)),
                                      width=1.5) for m in ghosts]
        data = tuple(np.full(1, np.nan) if k else np.zeros(1) for k in range(len(series)))
        if first:
            return self.server.gui.add_uplot(data, tuple(series), title="Mean angle (Fig. 11)", aspect=1.6)
        with self.plots_folder:
            return self.server.gui.add_uplot(data, tuple(series), title="Mean angle (Fig. 11)", aspect=1.6, order=order)

    def _update_plots(self) -> None:
        r = self.timeline.replay
        ghosts = r.ghosts if r is not None else self.timeline.live_ghosts
        methods = tuple(g.rec.method for g in ghosts)
        if methods != self._angle_ghosts:
            self.angle_plot = self._angle_plot(methods)
        replay = self.timeline.plot_series()
        if replay is not None:
            t, mean, marks, f = replay
            tuning = np.full_like(t, np.nan)
            for tm, _ in r.rec.param_marks:
                k = int(np.clip(np.searchsorted(t, tm), 0, t.size - 1))
                tuning[k] = mean[k] if np.isfinite(mean[k]) else self.session.params.stable_threshold_deg
            curves = [np.interp(t, g.rec.t - g.rec.t[0], g.rec.mean_angle_deg(), left=np.nan, right=np.nan) for g in ghosts]
            self.angle_plot.data = (t, mean, marks, tuning, *curves)
            self.f_plot.data = (t, f, np.full_like(t, 2 * self.session.params.stable_threshold_deg))
            return
        t, mean, both, f, qp = self.session.history.arrays()
        if t.size == 0:
            return
        marks = np.where(both > 0, mean, np.nan)
        curves = [np.interp(t, g.rec.t, g.rec.mean_angle_deg(), left=np.nan, right=np.nan) for g in ghosts]
        self.angle_plot.data = (t, mean, marks, np.full_like(t, np.nan), *curves)
        thr = np.full_like(t, 2 * self.session.params.stable_threshold_deg)
        self.f_plot.data = (t, f, thr)
        self.qp_plot.data = (t, qp)

    def render_rate_hz(self) -> float:
        times = self._render_times[-60:]
        if len(times) < 2:
            return 0.0
        return (len(times) - 1) / max(times[-1] - times[0], 1e-9)

    def _render_loop(self) -> None:
        deadline = Deadline(max_lag=1.0 / self.fps)  # fell behind: skip frames rather than burst
        while self._running.is_set():
            try:
                self.render()
            except Exception as e:  # a view error must not take the session down
                self.message.content = f"**render error:** {e!r}"
            if len(self._render_times) > 600:
                del self._render_times[:300]
            deadline.wait(1.0 / self.fps)

    def start(self) -> None:
        self.render()
        self._running.set()
        self._thread = threading.Thread(target=self._render_loop, name="reflexviz-render", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.server.stop()

    @property
    def url(self) -> str:
        """The page's address (with the token when served to the network)."""
        host = self.server.get_host()
        token = f"/?token={self.token}" if self.token else ""
        return f"http://{'127.0.0.1' if host in ('0.0.0.0', '') else host}:{self.server.get_port()}{token}"
