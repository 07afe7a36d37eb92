"""Scenario scripts: UI actions and expectations run against the app, headless.

A scenario is a TOML file::

    name = "CFGD lifts a rotated box"
    object = "box:0.05x0.07x0.10"        # optional: the session's object
    [[step]]
    method = "cfgd"                       # the Method dropdown
    [[step]]
    set = "stable_threshold_deg"          # a parameter field, by name
    value = 8.0
    [[step]]
    object_pose = [0.5, 0.0, 0.05]        # drag the object's gizmo there and hold it
    yaw_deg = 20                          # (teleport when idle; during a grasp a spring pulls)
    [[step]]
    press = "reach"                       # reach, grasp, lift, release, home, reset, step
    [[step]]
    wait_until = "holding"                # a mode; or wait_s = 1.5 (simulated time)
    timeout_s = 15
    [[step]]
    pause = true                          # the Pause box (the runner's ticks still run)
    [[step]]
    expect_mode = "holding"
    [[step]]
    expect_angle_below_deg = 10           # ½(φ₁+φ₂) when the lift began, as the decision judged it
    [[step]]
    expect_lifted_m = 0.08                # object above its start by this much
    [[step]]
    expect_refused = "closing_speed"      # this value must be refused by the GUI
    value = 5.0

Each step changes the GUI exactly as a user would (the same handles and callbacks),
then the session is ticked in simulated time, so a scenario is fast and deterministic.
Each step's line in the report checks what it did (a press, the mode it leads to; a drag,
where the object went); a wait only reports.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import viser

from reflexviz.app._quiet import quiet_viser
from reflexviz.app.access import free_port
from reflexviz.app.app import App
from reflexviz.runtime.session import Session
from reflexviz.backends.objects import parse_object
from reflexviz.config import ControllerParams, SensorParams
from reflexviz.control.controller import Phase

RENDER_EVERY = 7  # ticks per rendered frame (about 30 Hz of simulated time)
BUTTONS = ("reach", "grasp", "lift", "release", "home", "reset", "step")
LEADS_TO = {"reach": Phase.REACHING, "grasp": Phase.CLOSING, "lift": Phase.LIFTING, "release": Phase.RELEASING,
            "home": Phase.HOMING,
            "reset": Phase.IDLE}  # the mode each button starts ("step" runs one tick)
PHASES = {p.value for p in Phase}
KEYS = {"method", "set", "value", "object_pose", "yaw_deg", "press", "wait_until", "wait_s", "timeout_s",
        "expect_mode", "expect_angle_below_deg", "expect_lifted_m", "expect_refused", "pause"}


class ScenarioError(ValueError):
    """A malformed scenario file (names the file and the step)."""


@dataclass
class Report:
    name: str
    results: list[tuple[bool | None, str]] = field(default_factory=list)
    """(passed, text) per line; None for an action that checks nothing (a wait)."""

    def check(self, ok: bool, text: str) -> None:
        self.results.append((bool(ok), text))

    def did(self, text: str) -> None:
        self.results.append((None, text))

    @property
    def failed(self) -> list[str]:
        return [t for ok, t in self.results if ok is False]

    @property
    def ok(self) -> bool:
        return not self.failed

    def text(self) -> str:
        lines = [f"scenario: {self.name}"]
        lines += [f"  {'    ' if ok is None else 'ok  ' if ok else 'FAIL'}  {t}" for ok, t in self.results]
        checks = sum(ok is not None for ok, _ in self.results)
        lines.append("passed" if self.ok else f"FAILED ({len(self.failed)} of {checks})")
        return "\n".join(lines)


def drag(gizmo: viser.TransformControlsHandle, position: np.ndarray, wxyz: np.ndarray | None = None,
         phases: tuple[str, ...] = ("start", "update", "end")) -> None:
    """Drag ``gizmo`` to a pose as a user does in the page: viser sets the handle's pose, then
    runs the callbacks registered with ``on_update`` once per drag phase."""
    if wxyz is not None:
        gizmo.wxyz = tuple(map(float, wxyz))
    gizmo.position = tuple(map(float, position))
    for phase in phases:
        event = viser.TransformControlsEvent(client=None, client_id=None, target=gizmo, phase=phase)
        for callback in list(gizmo._impl_aux.update_cb):  # where on_update keeps them
            callback(event)


def load_scenario(path: Path) -> dict:
    try:
        raw = tomllib.loads(Path(path).read_text())
    except OSError as e:
        raise ScenarioError(f"{path}: cannot read scenario: {e}") from e
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"{path}: not valid TOML: {e}") from e
    if "object" in raw:
        if not isinstance(raw["object"], str):
            raise ScenarioError(f"{path}: object must be a spec string, got {raw['object']!r}")
        try:
            parse_object(raw["object"])
        except ValueError as e:
            raise ScenarioError(f"{path}: {e}") from None
    steps = raw.get("step")
    if not isinstance(steps, list) or not steps:
        raise ScenarioError(f"{path}: a scenario needs at least one [[step]]")
    for k, step in enumerate(steps, 1):
        check_step(step, f"{path}: step {k}")
    return raw


def check_step(step: dict, where: str) -> None:
    """A ScenarioError naming ``where`` if ``step`` is not one a scenario can have."""
    unknown = set(step) - KEYS
    if unknown:
        raise ScenarioError(f"{where} has unknown keys {sorted(unknown)}; known: {sorted(KEYS)}")
    if "press" in step and step["press"] not in BUTTONS:
        raise ScenarioError(f"{where}: press must be one of {BUTTONS}, got {step['press']!r}")
    for key in ("wait_until", "expect_mode"):
        if key in step and step[key] not in PHASES:
            raise ScenarioError(f"{where}: {key} must be a mode {sorted(PHASES)}, got {step[key]!r}")
    if ("set" in step or "expect_refused" in step) and "value" not in step:
        raise ScenarioError(f"{where}: 'set' and 'expect_refused' need a 'value'")


class ScenarioRunner:
    """Runs scenarios against an :class:`App` whose session is ticked by the runner."""

    def __init__(self, app: App):
        self.app = app
        self.session: Session = app.session
        self.start_z = float(self.session.frame.object_position[2])
        self.angle_at_lift: float = math.nan

    def _tick_for(self, seconds: float) -> None:
        end = self.session.frame.time + seconds
        while self.session.frame.time < end - 1e-9:
            self._tick()

    def _tick(self) -> None:
        before = self.session.frame.phase
        f = self.session.tick()
        if f.phase is Phase.LIFTING and before is not Phase.LIFTING and f.info is not None:
            self.angle_at_lift = math.degrees(f.info.decided_mean_angle) if f.info.in_contact.all() else math.nan
        if f.tick % RENDER_EVERY == 0:
            self.app.render(f)

    def run(self, scenario: dict) -> Report:
        report = Report(scenario.get("name", "scenario"))
        for k, step in enumerate(scenario["step"], 1):
            self.step(step, report, f"step {k}")
        return report

    def step(self, step: dict, report: Report, where: str) -> None:
        """One step of a scenario (its keys as in the module's docstring): its lines go to ``report``."""
        a = self.app
        if "method" in step:
            a.method.value = step["method"]
            self._tick()
            ok = self.session.params.method == step["method"]
            report.check(ok, f"{where}: method {step['method']}"
                                                          + ("" if ok else f" (session has {self.session.params.method})"))
        if "set" in step:
            handle = a.sliders.get(step["set"])
            if handle is None:
                report.check(False, f"{where}: no parameter field named {step['set']!r}")
                return
            handle.value = float(step["value"])
            self._tick()
            current = getattr(self.session.params if hasattr(self.session.params, step["set"]) else self.session.sensor, step["set"])
            ok = math.isclose(current, float(step["value"]))
            report.check(ok, 
                f"{where}: {step['set']} = {step['value']}" + ("" if ok else f" (session has {current}; {a.message.content})"))
        if "expect_refused" in step:
            name = step["expect_refused"]
            handle = a.sliders.get(name)
            if handle is None:
                report.check(False, f"{where}: no parameter field named {name!r}")
                return
            before = getattr(self.session.params if hasattr(self.session.params, name) else self.session.sensor, name)
            handle.value = float(step["value"])
            self._tick()
            after = getattr(self.session.params if hasattr(self.session.params, name) else self.session.sensor, name)
            ok = after == before and "Refused" in a.message.content and handle.value == before
            report.check(ok, 
                f"{where}: {name} = {step['value']} refused" + ("" if ok else f" (session has {after}, field {handle.value})"))
        if "object_pose" in step:
            a.object_yaw.value = float(step.get("yaw_deg", a.object_yaw.value))
            target = np.asarray(step["object_pose"], dtype=float)
            drag(a.object_gizmo, a.object_gizmo_at(target), phases=("start", "update"))  # held: a spring keeps pulling
            self._tick()
            f = self.session.frame
            if f.phase in (Phase.IDLE, Phase.REACHING):  # teleported
                self.start_z = float(f.object_position[2])
                w, _, _, z = f.body_xquat[f.model.body("object").id]
                yaw = math.degrees(2 * math.atan2(z, w))
                ok = np.allclose(f.object_position[:2], target[:2], atol=1e-3) and abs(yaw - a.object_yaw.value) < 0.5
                report.check(ok, f"{where}: object moved to {step['object_pose']}, yaw {a.object_yaw.value:g}°"
                             + ("" if ok else f" (object at {np.round(f.object_position, 3).tolist()}, "
                                              f"yaw {yaw:.1f}°; {a.message.content or f.message})"))
            else:
                ok = "Refused" not in a.message.content and not f.message
                report.check(ok, f"{where}: object pulled toward {step['object_pose']}"
                             + ("" if ok else f" ({a.message.content or f.message})"))
        if "pause" in step:
            a.pause.value = bool(step["pause"])
            self._tick()
            ok = self.session.frame.paused == bool(step["pause"])
            report.check(ok, f"{where}: pause {bool(step['pause'])}"
                         + ("" if ok else f" (the session has paused={self.session.frame.paused})"))
        if "press" in step:
            press = step["press"]
            button = {"reach": a.btn_reach, "grasp": a.btn_grasp, "lift": a.btn_lift, "release": a.btn_release,
                      "home": a.btn_home, "reset": a.btn_reset, "step": a.btn_step}[press]
            before = self.session.frame
            button.value = True  # what a click does: the button's callbacks run
            self._tick()
            f = self.session.frame
            if press == "reset":
                self.start_z = float(f.object_position[2])
                self.angle_at_lift = math.nan
            if press == "step":
                report.did(f"{where}: pressed step (one tick)")
            else:
                refused = a.message.content if "Refused" in a.message.content else f.message
                ok = f.phase is LEADS_TO[press] and not refused and (press != "reset" or f.time < before.time)
                report.check(ok, f"{where}: pressed {press}, mode {LEADS_TO[press].value}"
                             + ("" if ok else f" (mode {f.phase.value}, t = {f.time:.3f} s{'; ' + refused if refused else ''})"))
        if "wait_s" in step:
            self._tick_for(float(step["wait_s"]))
            report.did(f"{where}: waited {step['wait_s']} s")
        if "wait_until" in step:
            target = Phase(step["wait_until"])
            timeout = float(step.get("timeout_s", 20.0))
            end = self.session.frame.time + timeout
            while self.session.frame.phase is not target and self.session.frame.time < end:
                self._tick()
            ok = self.session.frame.phase is target
            report.check(ok, 
                f"{where}: reached {target.value}" + ("" if ok else f" (still {self.session.frame.phase.value} after {timeout} s)"))
        if "expect_mode" in step:
            a.render(self.session.frame)
            got = self.session.frame.phase.value
            ok = got == step["expect_mode"] and a.banner.content.find(f"data-mode='{got}'") >= 0
            report.check(ok, 
                f"{where}: mode is {step['expect_mode']}" + ("" if ok else f" (mode {got})"))
        if "expect_angle_below_deg" in step:
            limit = float(step["expect_angle_below_deg"])
            ok = self.angle_at_lift < limit
            report.check(ok, f"{where}: mean angle at lift (as the decision judged it) {self.angle_at_lift:.1f}° < {limit}°")
        if "expect_lifted_m" in step:
            rise = float(self.session.frame.object_position[2]) - self.start_z
            ok = rise >= float(step["expect_lifted_m"])
            report.check(ok, 
                f"{where}: object rose {rise:.3f} m (≥ {step['expect_lifted_m']} m)")


def run_scenario_file(path: Path, scene: Path | None = None, port: int | None = None,
                      params: ControllerParams = ControllerParams(), sensor: SensorParams = SensorParams()) -> Report:
    """Run the scenario at ``path`` on a fresh session with ``params`` and ``sensor`` (its viser
    server serves no one and prints nothing; on ``port``, default a free one)."""
    scenario = load_scenario(path)
    session = Session.simulated(scene=scene, object_spec=scenario.get("object", "box:0.05x0.07x0.10"), params=params,
                                sensor=sensor, record_dir=None)
    with quiet_viser():
        app = App(session, port=port if port is not None else free_port())
        try:
            return ScenarioRunner(app).run(scenario)
        finally:
            app.close()
            session.close()
