"""The web app: a viser view on a :class:`~reflexviz.runtime.session.FrameSource` (a live
session, or a robot's control process).

It owns no control state. GUI callbacks validate and forward requests to the session and
answer in place (:mod:`reflexviz.app.feedback`); a render thread reads the session's latest
frame and moves body frames, overlays, the mode banner, readouts and plots: at the view rate
while a body moves or the shown state changes, at the still rate otherwise, and only what moved
(:mod:`reflexviz.app.changes`).

Layout: the controls dock on the right in tabs (Grasp · Tune · Plots · Replay, and Hardware
on a robot); the mode banner, the status line and the readouts float in the 3D view's bottom
right corner, so they stay in sight whatever tab is open (toasts come top left). ``?`` lists the keyboard shortcuts.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import fields
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin
import viser

from reflexviz._pacing import Deadline
from reflexviz.app.camera import DEFAULT, VIEWS, Follow, focus, place
from reflexviz.app.changes import QUAT_EPS, ViewRate, assign
from reflexviz.app.export import GHOST_SPACING
from reflexviz.studies.compare import METHOD_COLOURS
from reflexviz.app.feedback import Feedback
from reflexviz.app.overlays import NAMES as OVERLAY_NAMES
from reflexviz.app.overlays import Overlays
from reflexviz.app.plots import Plots
from reflexviz.app.access import is_local, new_token, viser_server
from reflexviz.app.page_files import PageFiles
from reflexviz.app.reach_target import ReachTarget
from reflexviz.app.rendering import Rendering
from reflexviz.app.safety_panel import SafetyPanel, control_readout, safety_banner_html
from reflexviz.app.scene_view import MujocoSceneView
from reflexviz.app.timeline import Timeline
from reflexviz.app.truth_overlay import TruthOverlay
from reflexviz.config import (ControllerParams, FoxgloveSettings, Preset, SensorParams, ViewSettings, metadata,
                              validated)
from reflexviz.control.controller import Phase
from reflexviz.runtime.session import Frame, FrameSource

if TYPE_CHECKING:
    from reflexviz.app.foxglove_live import FoxgloveStream

PHASE_COLOURS = {
    Phase.IDLE: "#6c757d", Phase.REACHING: "#0d6efd", Phase.CLOSING: "#fd7e14", Phase.ADJUSTING: "#d63384",
    Phase.STABLE: "#198754", Phase.LIFTING: "#20c997", Phase.HOLDING: "#198754", Phase.RELEASING: "#6f42c1",
    Phase.DROPPED: "#c2410c", Phase.HOMING: "#0b7285", Phase.FAULT: "#dc3545",
}
PLOT_EVERY = 3  # frames drawn per refresh of the readouts, the labels' text and the safety panel
PLOT_PERIOD_S = 0.5  # s: the live plots are drawn again at most this often (each is 18 series of up to 600 points)
PANEL_WIDTH = 370  # px of the docked control panel
STATUS_WIDTH = 350  # px of the floating status panel
SEE_THROUGH = 0.2  # the object's opacity during a grasp (when "See-through object" is on)
OVERVIEW_ROW = (1.6, -0.5, 0.9)  # the overview's offset with compared runs: from +x, the row across the view
GRASPING = (Phase.CLOSING, Phase.ADJUSTING, Phase.STABLE, Phase.LIFTING, Phase.HOLDING, Phase.RELEASING)
GIZMO_ABOVE = 0.06  # m: the object gizmo floats this far above the object's top, clear of the contacts
SETTLE_S = 0.8  # s: a typed number is applied once it has not changed for this long, or on Enter

SHORTCUTS = (("G", "Reflexive grasp"), ("H", "Home"), ("R", "Reset"), ("P", "Pause / resume"), ("S", "Step one tick (pauses)"),
             ("1 · 2 · 3", "Camera: hand · side · overview"), ("F", "Follow the hand"), ("E", "E-stop (robot only)"),
             ("Ctrl+K", "All commands"), ("?", "This help"))


def gui_fields(cls: type) -> tuple:
    """The parameters of ``cls`` that get a field in the GUI (``slider`` in their metadata)."""
    return tuple(f for f in fields(cls) if f.metadata.get("slider"))


def field_label(f) -> str:
    """The field's label (the paper's symbol) with its unit, from its metadata."""
    unit = f.metadata["unit"]
    return f"{f.metadata['label']} ({unit})" if unit else f.metadata["label"]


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


def told(frame: Frame) -> str:
    """What the banner says under the mode: a fault's cause, or how the last motion ended when
    not as asked ("lost the object at t = … s", "closed on nothing …", "reach blocked …")."""
    info = frame.info
    if info is None or not (frame.phase is Phase.FAULT or info.outcome):
        return ""
    return info.reason


def help_markdown() -> str:
    rows = "\n".join(f"| **{k}** | {what} |" for k, what in SHORTCUTS)
    return ("| Key | Does |\n|---|---|\n" + rows +
            "\n\nKeys act when the 3D view (not a field) has the focus. Plots: drag to zoom, double-click to reset.")


class App:
    """One viser server showing one session."""

    def __init__(self, session: FrameSource, host: str = "127.0.0.1", port: int = 8080,
                 presets_dir: Path = Path("out/presets"), page_reads: tuple[Path, ...] = (),
                 view: ViewSettings = ViewSettings()):
        self.session = session
        self.view_settings = validated(view)
        self.rate = ViewRate(self.view_settings)
        self.presets_dir = presets_dir
        self.out_dir = presets_dir.parent
        self.files = PageFiles(presets_dir.parent, tuple(page_reads))  # what the page may write and read
        self.token = None if is_local(host) else new_token()  # served to the network: the URL carries it
        self.server = viser_server(host, port, self.token, label="reflexviz", verbose=False)
        self.server.scene.set_up_direction("+z")
        self.server.gui.configure_theme(show_share_button=False)
        self.server.gui.main_panel.dock_right()  # beside the 3D view, not over it
        self.server.gui.main_panel.set_width(PANEL_WIDTH)
        self.hardware = session.safety is not None  # a robot link: the Safety panel in the status panel, no object controls
        self.safety_panel: SafetyPanel | None = None
        place(self.server.initial_camera, VIEWS[DEFAULT], self._focus(session.frame), **self._framing())
        self._model = None
        self._rebuild = False  # the scene's meshes to be made again (fine or coarse ones asked)
        self._object_body: int | None = None
        self.view: MujocoSceneView | None = None
        robot = session.robot
        self.overlays = Overlays(self.server, robot.num_fingers, robot.tip_radii, robot.reference_directions)
        self.follow = Follow(self.server)
        self._rendered = 0
        self._render_times: list[float] = []
        self._running = threading.Event()
        self._thread: threading.Thread | None = None
        self._dragging_palm = False
        self._dragging_object = False
        self._reverting = False
        self._settling: dict[str, tuple[threading.Timer, tuple]] = {}  # fields being typed in
        self._settle_lock = threading.Lock()
        self._plotted: tuple | None = None
        self._plotted_at = -math.inf
        self.streams: list[FoxgloveStream] = []  # what else shows the session, closed with the app
        self._build_status()
        self.feedback = Feedback(self.server, self.message)
        self._build_tabs()
        self._build_gizmos()
        self._build_shortcuts()

    # GUI -----------------------------------------------------------------------------------
    def _build_status(self) -> None:
        """The mode banner, the status line and the readouts, floating over the 3D view."""
        gui = self.server.gui
        self.status_panel = gui.add_panel()
        with self.status_panel.add_tab("Status", viser.Icon.ACTIVITY):
            self.banner = gui.add_html(banner_html(Phase.IDLE))
            self.message = gui.add_markdown("")
            self.readout = gui.add_markdown("")
            if self.hardware:  # the safety state, the robot link and Arm / Disarm / E-stop: always in sight
                self.safety_panel = SafetyPanel(gui, self.session, lambda act: self.feedback.guard(act, None))
        self.status_panel.float(x=-12, y=-12, width=STATUS_WIDTH)  # bottom right: toasts come top left

    def _build_tabs(self) -> None:
        gui, s = self.server.gui, self.session
        tabs = gui.add_tab_group()
        self.tab_grasp = tabs.add_tab("Grasp", viser.Icon.HAND_GRAB)
        self.tab_tune = tabs.add_tab("Tune", viser.Icon.ADJUSTMENTS)
        self.tab_plots = tabs.add_tab("Plots", viser.Icon.CHART_LINE)
        self.tab_replay = tabs.add_tab("Replay", viser.Icon.PLAYER_TRACK_PREV)
        with self.tab_grasp:
            self._build_grasp_tab()
        with self.tab_tune:
            self._build_tune_tab()
        with self.tab_plots:
            self.plots = Plots(gui, METHOD_COLOURS, float(np.max(s.robot.spec.velocity_limits)), s.robot.num_fingers)
            self.btn_csv = gui.add_button("Download CSV", icon=viser.Icon.FILE_SPREADSHEET,
                                          hint="The plotted series, one row per sample (also written on the server)")
        with self.tab_replay:
            self.timeline = Timeline(self.server, s, self.feedback, self.sync_fields, self.files,
                                     lambda: np.array(self.perception_error.value), out_dir=self.out_dir)
        self._wire()

    def _build_grasp_tab(self) -> None:
        gui, s = self.server.gui, self.session
        method = metadata(ControllerParams, "method")
        self.method = gui.add_dropdown(method["label"], method["choices"], initial_value=s.params.method,
                                       hint=method["doc"])
        self.btn_reach = gui.add_button("Reach + grasp", icon=viser.Icon.TARGET,
                                        hint="Reach the object (plus the perception error below), then grasp; "
                                             "on a robot, reach the target marker's point")
        self.btn_grasp = gui.add_button("Reflexive grasp", color="green", icon=viser.Icon.HAND_GRAB,
                                        hint="Close → adjust → stable → lift, from the current pose (G)")
        self.btn_lift = gui.add_button("Lift", icon=viser.Icon.ARROW_UP)
        self.btn_release = gui.add_button("Release", icon=viser.Icon.HAND_STOP,
                                          hint="Open the fingers to the home finger posture, then idle")
        self.btn_home = gui.add_button("Home", icon=viser.Icon.HOME,
                                       hint="Arm and hand back to the scene's home pose through the QP (H)")
        self.btn_reset = gui.add_button("Reset", color="red", icon=viser.Icon.REFRESH,
                                        hint="Robot home, object back, compared ghosts cleared (R)")
        self.pause = gui.add_checkbox("Pause", False, hint="Hold the control loop (P)")
        self.btn_step = gui.add_button("Step one tick", icon=viser.Icon.PLAYER_TRACK_NEXT,
                                       hint="One control tick (5 ms); pauses first (S)")
        self.perception_error = gui.add_vector3("Perception error (m)", (0.0, 0.0, 0.0), step=0.001,
                                                hint="Reach target minus object centre, as in Sec. IV-C",
                                                visible=not self.hardware)
        self.reach_target = ReachTarget(self.server, s.object_place, s.check_reach_target, self.feedback) \
            if self.hardware else None
        with gui.add_form("Object", visible=not self.hardware) as self.object_form:
            self.object_spec = gui.add_text("Spec", s.object_spec, hint="box:XxYxZ, cylinder:RxH, ellipsoid:AxBxC, "
                                            "sphere:R, capsule:RxL, mesh:FILE[:SCALE] (m); Enter applies")
            self.btn_object = gui.add_button("Apply object")
            self.btn_randomise = gui.add_button("Randomise object", icon=viser.Icon.DICE)
            yaw = math.degrees(s.simulation.start_pose.yaw) if s.simulation is not None else 0.0
            self.object_yaw = gui.add_slider("Yaw (deg)", -90.0, 90.0, 1.0, round(yaw))
        with gui.add_folder("View"):
            self.camera_views = gui.add_button_group("Camera", tuple(VIEWS),
                                                     hint="; ".join(f"{k}: {v.hint}" for k, v in VIEWS.items()))
            self.follow_hand = gui.add_checkbox("Follow hand", False, hint="The camera keeps its offset from the hand (F)")
            self.see_through = gui.add_checkbox("See-through object", True,
                                                hint="Draw the object translucent during a grasp, so the contacts, "
                                                     "normals and arcs inside it show")
            self.show_collision = gui.add_checkbox("Collision geoms", False)
            self.rendering = Rendering(self.server, self.view_settings, lambda: setattr(self, "_rebuild", True))
        with gui.add_folder("Overlays", expand_by_default=False):
            self.overlay_toggles = {n: gui.add_checkbox(n, True) for n in OVERLAY_NAMES}
            self.truth_overlay = TruthOverlay(self.server, s.robot.num_fingers)

    def _build_tune_tab(self) -> None:
        gui, s = self.server.gui, self.session
        self.sliders: dict[str, viser.GuiInputHandle] = {}
        self._fields = {f.name: f for f in gui_fields(ControllerParams) + gui_fields(SensorParams)}
        with gui.add_form(None) as self.tune_form:  # Enter applies what is being typed
            for f in gui_fields(ControllerParams):
                self.sliders[f.name] = self._slider(f, getattr(s.params, f.name), "controller")
            estimate = metadata(ControllerParams, "stability_estimate")
            self.stability_estimate = gui.add_dropdown(estimate["label"], estimate["choices"],
                                                       initial_value=s.params.stability_estimate, hint=estimate["doc"])
            with gui.add_folder("Sensor", expand_by_default=False, visible=not self.hardware):
                for f in gui_fields(SensorParams):
                    self.sliders[f.name] = self._slider(f, getattr(s.sensor, f.name), "sensor")
        with gui.add_folder("Presets", expand_by_default=False):
            self.preset_path = gui.add_text("File", str(self.presets_dir / "preset.toml"))
            self.btn_save = gui.add_button("Save preset", icon=viser.Icon.DEVICE_FLOPPY,
                                           hint="Written on the server and downloaded")
            self.btn_load = gui.add_button("Load preset", icon=viser.Icon.FOLDER_OPEN)

    def _wire(self) -> None:
        s, fb = self.session, self.feedback
        self.method.on_update(lambda e: fb.guard(lambda: s.set_param("method", self.method.value), e.client))
        self.stability_estimate.on_update(lambda e: fb.guard(
            lambda: s.set_param("stability_estimate", self.stability_estimate.value), e.client))
        self.btn_reach.on_click(lambda e: fb.guard(lambda: s.reach(
            np.array(self.perception_error.value), target=self.reach_target.value if self.reach_target else None), e.client))
        self.btn_grasp.on_click(lambda e: fb.guard(s.grasp, e.client))
        self.btn_lift.on_click(lambda e: fb.guard(s.lift, e.client))
        self.btn_release.on_click(lambda e: fb.guard(s.release, e.client))
        self.btn_home.on_click(lambda e: fb.guard(s.home, e.client))
        self.btn_reset.on_click(lambda e: fb.guard(self._reset, e.client))
        self.pause.on_update(lambda e: fb.guard(lambda: s.set_paused(self.pause.value), e.client))
        self.btn_step.on_click(lambda e: fb.guard(self._step, e.client))
        self.object_form.on_submit(lambda e: self._apply_object(e.client))
        self.tune_form.on_submit(lambda _: self._settled())
        self.btn_object.on_click(lambda e: self._apply_object(e.client))
        self.btn_randomise.on_click(lambda e: fb.guard(self._randomise, e.client))
        self.object_yaw.on_update(lambda e: fb.guard(self._set_yaw, e.client))
        self.camera_views.on_click(lambda e: self.set_camera(e.target.value, e.client))
        self.follow_hand.on_update(lambda _: setattr(self.follow, "on", bool(self.follow_hand.value)))
        self.show_collision.on_update(lambda _: self.view and self.view.show_collision(self.show_collision.value))
        for toggle in (self.see_through, self.truth_overlay.toggle):
            toggle.on_update(lambda _: self.rate.poke())
        for name, toggle in self.overlay_toggles.items():
            toggle.on_update(lambda e, name=name: self._toggle_overlay(name, e.target.value))
        self.btn_save.on_click(lambda e: fb.guard(lambda: self._save_preset(e.client), e.client))
        self.btn_load.on_click(lambda e: fb.guard(self._load_preset, e.client))
        self.btn_csv.on_click(lambda e: fb.guard(lambda: self._download_csv(e.client), e.client))

    def _build_shortcuts(self) -> None:
        gui, s, fb = self.server.gui, self.session, self.feedback
        commands = [("Reflexive grasp", "G", None, lambda e: fb.guard(s.grasp, e.client)),
                    ("Home", "H", None, lambda e: fb.guard(s.home, e.client)),
                    ("Reset", "R", None, lambda e: fb.guard(self._reset, e.client)),
                    ("Pause / resume", "P", None, lambda _: setattr(self.pause, "value", not self.pause.value)),
                    ("Step one tick", "S", None, lambda e: fb.guard(self._step, e.client)),
                    ("Follow the hand", "F", None, lambda _: setattr(self.follow_hand, "value", not self.follow_hand.value)),
                    ("Keyboard shortcuts", "?", "shift", lambda e: self.show_help(e.client))]
        commands += [(f"Camera: {name.lower()}", str(k), None, lambda e, name=name: self.set_camera(name, e.client))
                     for k, name in enumerate(VIEWS, 1)]
        if self.hardware:
            commands.append(("E-stop", "E", None, lambda e: fb.guard(s.estop, e.client)))
        for label, key, modifier, fn in commands:
            gui.add_command(label, hotkey=key, modifier=modifier).on_trigger(fn)  # type: ignore[arg-type]

    def show_help(self, client: viser.ClientHandle | None) -> None:
        """The keyboard shortcuts, in a dialog in the browser that asked."""
        if client is None:
            return
        with client.gui.add_modal("Keyboard shortcuts") as modal:
            client.gui.add_markdown(help_markdown())
            client.gui.add_button("Close").on_click(lambda _: modal.close())

    def set_camera(self, name: str, client: viser.ClientHandle | None) -> None:
        """A camera preset, around the hand and the object (the overview takes in the ghosts)."""
        view = VIEWS[name]
        target = self._focus(self.session.frame)
        ghosts = len(self.timeline.ghost_curves())
        if name == "Overview" and ghosts:  # the live scene and the ghosts' tables in a row along +y
            target = target + np.array([0.0, 0.5 * GHOST_SPACING * ghosts, 0.0])
            view = type(view)(tuple((1.0 + 0.5 * ghosts) * np.array(OVERVIEW_ROW)), view.hint)
        for c in [client] if client is not None else self.server.get_clients().values():
            place(c.camera, view, target, **self._framing())

    def _framing(self) -> dict:
        """With a robot the status panel, carrying the Safety panel, stands tall at the view's right:
        the hand is framed in the part it leaves free (a 1280×720 window's, until a page reports its own)."""
        if not self.hardware:
            return {}
        return dict(clear_right_px=STATUS_WIDTH + 12, canvas_px=(1280 - PANEL_WIDTH, 720))

    @property
    def rendered(self) -> int:
        """Scene updates sent to the viewers since the app started (the render rate's count)."""
        return self._rendered

    @staticmethod
    def _focus(frame: Frame) -> np.ndarray:
        return focus(frame.tip_x, frame.object_position)

    # Fields --------------------------------------------------------------------------------
    def _slider(self, f, value: float, group: str) -> viser.GuiInputHandle:
        lo, hi = f.metadata["range"]
        unit = f.metadata["unit"]
        handle = self.server.gui.add_number(field_label(f), float(value), min=float(lo), max=float(hi),
                                            step=_step(lo, hi), hint=f"{f.metadata['doc']}; range [{lo}, {hi}] {unit}")
        handle.on_update(lambda e, name=f.name, group=group, h=handle: self._set_value(group, name, h, e.client))
        return handle

    def _set_value(self, group: str, name: str, handle: viser.GuiInputHandle,
                   client: viser.ClientHandle | None = None) -> None:
        """A field changed: from a browser, applied once the typing has settled (typing 1000
        must not apply 1, 10 and 100 on the way); set here (a script), at once."""
        if client is None or self._reverting:
            self._apply_value(group, name, handle, client)
            return
        with self._settle_lock:
            if name in self._settling:
                self._settling[name][0].cancel()
            timer = threading.Timer(SETTLE_S, self._settled, (name,))
            timer.daemon = True
            self._settling[name] = (timer, (group, name, handle, client))
            timer.start()

    def _settled(self, name: str | None = None) -> None:
        """Apply the field ``name`` once its typing has settled; None: every field being typed in (Enter)."""
        with self._settle_lock:
            names = [name] if name is not None else list(self._settling)
            pending = [self._settling.pop(n) for n in names if n in self._settling]
        for timer, args in pending:
            timer.cancel()
            self._apply_value(*args)

    def _apply_value(self, group: str, name: str, handle: viser.GuiInputHandle,
                     client: viser.ClientHandle | None) -> None:
        """Validate a field's value; out of range is refused with the field's label and range,
        and the field shows the value in force again."""
        s = self.session
        current = getattr(s.params if group == "controller" else s.sensor, name)
        if self._reverting or handle.value == current:
            return
        f = self._fields[name]
        try:
            if group == "controller":
                s.set_param(name, float(handle.value))
            else:
                s.set_sensor_param(name, float(handle.value))
            self.feedback.clear()
        except (ValueError, TypeError):
            lo, hi = f.metadata["range"]
            unit = f.metadata["unit"]
            label = f.metadata["label"]
            self.feedback.refused(f"{label} = {handle.value} {unit} is outside its range [{lo}, {hi}] {unit}; "
                                  f"it stays {current} {unit}", client, title=f"Refused: {label}")
            self._reverting = True
            try:
                handle.value = current  # the field shows the value in force
            finally:
                self._reverting = False

    def sync_fields(self) -> None:
        """Show the session's parameters in the fields (after a preset or a restored mark)."""
        s = self.session
        self._reverting = True
        try:
            for name, h in self.sliders.items():
                h.value = getattr(s.params if hasattr(s.params, name) else s.sensor, name)
            self.method.value = s.params.method
            self.stability_estimate.value = s.params.stability_estimate
        finally:
            self._reverting = False

    def _toggle_overlay(self, name: str, on: bool) -> None:
        self.overlays.set_enabled(name, on)
        self.rate.poke()

    # Actions -------------------------------------------------------------------------------
    def _reset(self) -> None:
        self.timeline.clear_ghosts()  # compared runs started from the state being left
        self.session.reset()

    def _step(self) -> None:
        if not self.pause.value:
            self.pause.value = True  # stepping a running loop means nothing: pause it first
        self.session.step_once()

    def _apply_object(self, client: viser.ClientHandle | None) -> None:
        """Apply the Spec field (its button, or Enter in it); a refused spec puts the object's back."""
        spec = self.object_spec.value.strip()
        if spec == self.session.object_spec:
            return
        if self.feedback.guard(lambda: self.session.set_object_spec(self.files.object_spec(spec)), client,
                               done=f"Object {spec}"):
            self.timeline.clear_ghosts()
        else:
            self.object_spec.value = self.session.object_spec

    def _randomise(self) -> None:
        spec = self.session.randomise(np.random.default_rng())
        self.timeline.clear_ghosts()
        self.object_spec.value = spec

    def _set_yaw(self) -> None:
        s = self.session
        s.set_object(s.frame.object_position, math.radians(float(self.object_yaw.value)))

    def _download(self, client: viser.ClientHandle | None, path: Path, content: bytes) -> str:
        """Write ``content`` on the server and send it to the browser that asked; says where it went."""
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(content)
        if client is None:
            return f"written {path}"
        client.send_file_download(path.name, content, save_immediately=True)
        return f"downloaded {path.name} (also written {path})"

    def _save_preset(self, client: viser.ClientHandle | None) -> None:
        path = self.files.writable(self.preset_path.value)
        path.parent.mkdir(parents=True, exist_ok=True)
        Preset(self.session.params, self.session.sensor).save(path)
        where = self._download(client, path, path.read_bytes())
        self.feedback.ok(f"Preset saved: {where}", client)

    def _load_preset(self) -> None:
        path = self.files.readable(self.preset_path.value)
        preset = Preset.load(path)
        s = self.session
        s.set_params(preset.controller)
        if s.simulation is not None:
            for f in gui_fields(SensorParams):
                s.set_sensor_param(f.name, getattr(preset.sensor, f.name))
        self.sync_fields()
        self.feedback.ok(f"Preset loaded: {path}")

    def _download_csv(self, client: viser.ClientHandle | None) -> None:
        if not self.plots.last:
            raise ValueError("nothing plotted yet: run a grasp or open an episode")
        kind = "replay" if self.timeline.replaying else "live"
        path = self.out_dir / "plots" / f"plots-{kind}-{datetime.now().strftime('%Y%m%d-%H%M%S')}.csv"
        self.feedback.ok(f"Plot data {self._download(client, path, self.plots.csv().encode())}", client)

    # Gizmos --------------------------------------------------------------------------------
    def gizmo_lift(self) -> np.ndarray:
        """How far above the object's centre its gizmo sits (clear of the contact area)."""
        obj = self.session.object
        return np.array([0.0, 0.0, (obj.half_height() if obj is not None else 0.0) + GIZMO_ABOVE])

    def object_gizmo_at(self, position: np.ndarray) -> np.ndarray:
        """Where the object's gizmo stands for the object at ``position`` (above it, clear of the
        contacts): drag the gizmo there to move the object there."""
        return np.asarray(position, dtype=float) + self.gizmo_lift()

    def _build_gizmos(self) -> None:
        f = self.session.frame
        self.palm_gizmo = self.server.scene.add_transform_controls(
            "/gizmos/pre_closure", scale=0.12, position=f.palm.translation, wxyz=pin.Quaternion(f.palm.rotation).coeffs()[[3, 0, 1, 2]])
        self.object_gizmo = self.server.scene.add_transform_controls(
            "/gizmos/object", scale=0.06, disable_rotations=True,
            position=self.object_gizmo_at(np.nan_to_num(f.object_position)), visible=not self.hardware)
        self._pull: np.ndarray | None = None  # where the object is pulled to, while dragged

        @self.palm_gizmo.on_update
        def _(event) -> None:
            self._dragging_palm = event.phase != "end"
            g = self.palm_gizmo
            w, x, y, z = g.wxyz
            target = pin.SE3(pin.Quaternion(w, x, y, z).normalized().matrix(), np.array(g.position))
            self.feedback.guard(lambda: self.session.move_palm(target), event.client)

        @self.object_gizmo.on_update
        def _(event) -> None:
            s = self.session
            if event.phase == "end":
                self._dragging_object = False
                self._pull = None
                s.release_object()  # the spring lets go when the drag ends
                return
            self._dragging_object = True
            target = np.array(self.object_gizmo.position) - self.gizmo_lift()
            self._pull = target
            self.feedback.guard(lambda: s.set_object(target, math.radians(float(self.object_yaw.value))), event.client)

    # Rendering -------------------------------------------------------------------------------
    def render(self, frame: Frame | None = None) -> None:
        """Show one frame: the replayed one if the timeline is replaying, else the session's (a
        scenario passes the live frame); the readouts, plots and labels' text every
        ``PLOT_EVERY`` calls."""
        replaying = False
        if frame is None:
            frame, replaying = self._frame()
        self._draw(frame, replaying, refresh=self._rendered % PLOT_EVERY == 0)

    def _frame(self) -> tuple[Frame, bool]:
        """The frame to show now and whether it is a replay's (advances the replay's clock)."""
        replayed = self.timeline.current()
        return (replayed, True) if replayed is not None else (self.session.frame, False)

    def streamed(self) -> tuple[Frame, float, bool]:
        """What a stream beside the page shows now: the frame the views show (a replay's at its
        cursor), the stable threshold (deg) it is judged by, and whether it is a replay's."""
        replayed, params = self.timeline.shown(), self.timeline.overlay_params()
        if replayed is not None and params is not None:
            return replayed, params[0], True
        return self.session.frame, self.session.params.stable_threshold_deg, False

    def stream_to_foxglove(self, settings: FoxgloveSettings = FoxgloveSettings()) -> FoxgloveStream:
        """Serve what the app shows to Foxglove as well (:mod:`reflexviz.app.foxglove_live`),
        from ``start`` until ``close``; a port in use is an ``OSError`` here."""
        from reflexviz.app.foxglove_live import FoxgloveStream  # the SDK's server, only when asked

        stream = FoxgloveStream(self.session, settings, shown=self.streamed)
        self.streams.append(stream)
        if self._running.is_set():
            stream.start()
        return stream

    def _banner(self, frame: Frame, replaying: bool) -> str:
        return safety_banner_html(frame) or banner_html(frame.phase, told(frame), replay=replaying)

    def _shown_state(self, frame: Frame, banner: str) -> tuple:
        """What, besides the bodies' poses, a change of which is drawn at once (the banner tells the
        mode, the safety state and a replay)."""
        safety = frame.safety
        return (banner, id(frame.model), frame.paused, frame.message, self._rebuild,
                None if safety is None else (safety.state, safety.link_ok))

    def _draw(self, frame: Frame, replaying: bool, refresh: bool) -> None:
        if not replaying:
            self.timeline.follow_live(frame)
        html = self._banner(frame, replaying)
        # The banner first and alone: a page busy drawing the 3D view applies an update of its
        # panels at once, and one that comes with scene updates only with the next frame it draws.
        if self.banner.content != html:
            self.banner.content = html
        with self.server.atomic():
            self._show_scene(frame, replaying, refresh)
            self.truth_overlay.update(frame.truth)
            self._show_gizmos(frame, replaying)
        if refresh:
            if self.safety_panel is not None and not replaying:
                self.safety_panel.update(frame)
            self._update_readouts(frame, replaying)
            self._update_plots()
            self.timeline.poll_new_logs()
        self.follow.update(np.mean(frame.tip_x, axis=0))
        self.rate.drawn(self._shown_state(frame, html), frame.body_xpos, frame.body_xquat)
        self._rendered += 1
        self._render_times.append(time.perf_counter())
        if frame.message and not replaying and not self.message.content:
            self.message.content = f"**{frame.message}**"

    def _show_scene(self, frame: Frame, replaying: bool, refresh: bool) -> None:
        if frame.model is not self._model or self._rebuild:
            if self.view is not None:
                self.view.remove()
            tips = {frame.model.geom(t.geom).id for t in self.session.robot.spec.fingertips}
            self._rebuild = False
            self.view = MujocoSceneView(self.server, frame.model, always_show=tips, fine=self.rendering.fine_meshes.value)
            self.view.show_collision(self.show_collision.value)
            self._model = frame.model
            self._object_body = next((b for b in range(frame.model.nbody) if frame.model.body(b).name == "object"), None)
        assert self.view is not None
        self.view.update(frame.body_xpos, frame.body_xquat)
        if self._object_body is not None:
            self.view.see_through(self._object_body,
                                  SEE_THROUGH if self.see_through.value and frame.phase in GRASPING else None)
        params = self.timeline.overlay_params() if replaying else None
        p = self.session.params
        threshold, delta = params if params is not None else (p.stable_threshold_deg, p.delta_deg)
        self.overlays.update(frame, threshold, delta, text=refresh)
        pulling = self._dragging_object and frame.phase not in (Phase.IDLE, Phase.REACHING) and not replaying
        self.overlays.show_spring(frame.object_position if pulling else None, self._pull)

    def _show_gizmos(self, frame: Frame, replaying: bool) -> None:
        # The pre-closure gizmo is a tool for the idle robot; during a grasp it would hide the hand.
        self.palm_gizmo.visible = (frame.phase is Phase.IDLE and not replaying) or self._dragging_palm
        if not self._dragging_palm and (frame.phase is not Phase.IDLE or frame.palm_target is None):
            assign(self.palm_gizmo, "position", frame.palm.translation)
            assign(self.palm_gizmo, "wxyz", pin.Quaternion(frame.palm.rotation).coeffs()[[3, 0, 1, 2]], QUAT_EPS)
        self.object_gizmo.visible = not self.hardware and not replaying
        if not self._dragging_object and not self.hardware and np.all(np.isfinite(frame.object_position)):
            assign(self.object_gizmo, "position", self.object_gizmo_at(frame.object_position))

    def _update_readouts(self, frame: Frame, replaying: bool) -> None:
        info = frame.info
        # Each tip's contact probability; its force F_i is on its label in the view, which the page
        # draws a frame after this HTML (the two side by side disagreed while the force moved).
        tips = " · ".join(f"tip {i + 1}: p={frame.probabilities[i]:.2f}" for i in range(len(frame.probabilities)))
        if replaying:
            first = self.timeline.readout(frame)
        else:
            first = f"t = {frame.time:.3f} s · tick {frame.tick} · " + (
                f"**paused** (Step one tick: +{1000 * self.session.backend.control_period:.0f} ms)" if frame.paused else
                control_readout(frame))
            if info is not None and info.outcome:
                first += f"  \n**{info.reason}**"
        qp = "" if replaying else f"QP {info.qp_status if info else '–'} in {frame.qp_time_us:.0f} µs · "
        gizmo = "" if replaying or self.hardware or frame.phase is Phase.IDLE else \
            "  \n*The hand's pose gizmo is back when the robot is idle.*"
        self.readout.content = (
            f"{first}  \n"
            f"{qp}render {self.render_rate_hz():.0f} Hz  \n"
            f"{tips}{gizmo}")  # ½(φ₁+φ₂) is a label in the view, beside the fingers' (overlays.py)

    def _update_plots(self) -> None:
        """Draw the plots again when what they show changed: at once for another episode, replay
        or set of ghosts, else (the live series, a replay's cursor) at most every ``PLOT_PERIOD_S``."""
        replayed = self.timeline.plot_series()
        ghosts = self.timeline.ghost_curves()
        shown = (id(replayed), tuple(m for m, _, _ in ghosts))
        live = replayed is None
        now = time.perf_counter()
        moving = self.session.history.recorded if live else self.timeline.cursor
        if self._plotted is not None and self._plotted[0] == shown and (
                self._plotted[1] == moving or now - self._plotted_at < PLOT_PERIOD_S):
            return  # nothing new (paused), or drawn a moment ago
        self._plotted, self._plotted_at = (shown, moving), now
        if live:
            self.plots.show(self.session.history.series(), None, ghosts)
        else:
            self.plots.show(replayed, self.timeline.cursor, ghosts)

    def render_rate_hz(self) -> float:
        times = self._render_times[-60:]
        if len(times) < 2:
            return 0.0
        return (len(times) - 1) / max(times[-1] - times[0], 1e-9)

    def _render_loop(self) -> None:
        """At the view rate: draw the frame if the shown state changed or a body moved; else once
        per still period (the readouts, and the overlays' noise while nothing moves)."""
        period = self.rate.period_s
        deadline = Deadline(max_lag=period)  # fell behind: skip frames rather than burst
        while self._running.is_set():
            try:
                frame, replaying = self._frame()
                still = self.rate.still_due()
                if still or self.rate.changed(self._shown_state(frame, self._banner(frame, replaying)),
                                              frame.body_xpos, frame.body_xquat):
                    self._draw(frame, replaying, refresh=still or self._rendered % PLOT_EVERY == 0)
            except Exception as e:  # a view error must not take the session down
                self.message.content = f"**render error:** {e!r}"
            if len(self._render_times) > 600:
                del self._render_times[:300]
            deadline.wait(period)

    def start(self) -> None:
        self.render()
        self._running.set()
        self._thread = threading.Thread(target=self._render_loop, name="reflexviz-render", daemon=True)
        self._thread.start()
        for stream in self.streams:
            stream.start()

    def close(self) -> None:
        with self._settle_lock:
            for timer, _ in self._settling.values():
                timer.cancel()
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        for stream in self.streams:
            stream.close()
        self.server.stop()

    @property
    def url(self) -> str:
        """The page's address (with the token when served to the network)."""
        host = self.server.get_host()
        token = f"/?token={self.token}" if self.token else ""
        return f"http://{'127.0.0.1' if host in ('0.0.0.0', '') else host}:{self.server.get_port()}{token}"
