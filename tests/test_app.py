"""The session and the app's GUI wiring, headless (the browser layer is test_browser.py)."""

import math
from dataclasses import replace

import numpy as np
import pytest

from reflexviz.app.app import App, gui_fields
from reflexviz.app.camera import VIEWS, place
from reflexviz.app.overlays import View, angle_colour, arc_points, cap_circle, dashed_segments, under_on_screen
from reflexviz.app.script import ScenarioError, drag, load_scenario, run_scenario_file
from reflexviz.app.server import host_warning
from reflexviz.backends.mujoco_sim import MujocoSim, default_pose
from reflexviz.backends.objects import parse_object
from reflexviz.robot import RobotModel, load_scene
from reflexviz.runtime.session import Session
from reflexviz.cli import with_default_verb
from reflexviz.config import METHODS, STABILITY_ESTIMATES, ControllerParams, SensorParams
from reflexviz.control.controller import Phase

from conftest import wait



@pytest.fixture()
def session(reflexviz_session):
    return reflexviz_session  # the plugin's (reflexviz.testing): recording into tmp_path


@pytest.fixture()
def app(reflexviz_ui):
    return reflexviz_ui.app  # the plugin's, on a free port; the page's output folder: tmp_path


def test_requests_apply_at_the_next_tick_and_bad_values_are_refused(session):
    session.set_param("closing_speed", 0.05)
    assert session.controller.params.closing_speed == 0.03  # not yet: the control thread applies it
    session.tick()
    assert session.controller.params.closing_speed == 0.05
    with pytest.raises(ValueError, match="outside its range"):
        session.set_param("closing_speed", 5.0)
    with pytest.raises(ValueError, match="finite"):
        session.set_param("horizon", float("nan"))
    with pytest.raises(ValueError, match="finite"):
        session.set_object(np.array([np.nan, 0, 0]))
    with pytest.raises(ValueError):
        session.set_object_spec("cylinder:0.03")
    session.tick()
    assert session.controller.params.closing_speed == 0.05


def test_the_frames_kinematics_are_the_views_own_not_the_controllers(session):
    """The view evaluates its own data at the pose after the physics step, when it reads the
    frame (not on the control thread); the controller's data still holds the configuration its
    step saw (reading it would fail were it re-evaluated)."""
    session.reach(target=np.array([0.5, 0.05, 0.1]), then_grasp=False)
    for _ in range(20):
        frame = session.tick()
    assert "_kinematics" not in frame.__dict__  # the tick did not evaluate the view's kinematics
    kin = session.controller.data.current
    np.testing.assert_array_equal(kin.q, session._last_obs.q)
    assert not np.allclose(kin.q, frame.q)  # the physics moved the robot after the step
    fresh = session.robot.kinematics(kin.q, session.robot.create_data())
    np.testing.assert_array_equal(kin.palm_pose().homogeneous, fresh.palm_pose().homogeneous)
    view = session.robot.kinematics(frame.q, session.robot.create_data())
    np.testing.assert_array_equal(frame.tip_x, view.x)
    np.testing.assert_array_equal(frame.palm.homogeneous, view.palm_pose().homogeneous)


def test_object_teleports_when_idle_and_is_pulled_by_a_spring_during_a_grasp(session):
    session.set_object(np.array([0.52, 0.01, 0.05]), math.radians(10))
    session.tick()
    assert np.allclose(session.frame.object_position[:2], [0.52, 0.01], atol=1e-3)
    session.grasp()
    session.tick()
    assert session.frame.phase is Phase.CLOSING
    session.set_object(np.array([0.52, 0.2, 0.05]))
    for _ in range(100):
        session.tick()
    y = session.frame.object_position[1]
    assert 0.02 < y < 0.2  # pulled toward the target, not teleported
    session.release_object()
    session.tick()
    assert np.all(session.backend.data.xfrc_applied == 0)


def test_reset_rebuilds_the_episode(session):
    session.reach()
    for _ in range(20):
        session.tick()
    assert session.frame.phase is Phase.REACHING
    session.reset()
    session.tick()
    assert session.frame.phase is Phase.IDLE and session.frame.time == pytest.approx(0.005)


def test_pause_holds_the_control_loop_and_step_once_runs_one_tick(session):
    runner = session.runner

    def rounds_held(n: int) -> bool:
        """The paused thread went round ``n`` more times looking for a Step, and ran no tick."""
        start = runner.held_rounds
        return wait(lambda: runner.held_rounds >= start + n)

    session.set_paused(True)
    session.start()  # the session's own loop, paused from its first tick
    session.grasp()
    assert rounds_held(20)
    assert session.frame.tick == 0 and session.frame.phase is Phase.IDLE  # nothing ran, the request waits
    session.step_once()
    assert wait(lambda: session.frame.tick == 1)
    assert rounds_held(20)
    one = session.frame
    assert one.tick == 1 and one.paused and one.phase is Phase.CLOSING  # one tick, which took the request
    session.step_once()
    assert wait(lambda: session.frame.tick == 2)
    assert rounds_held(20)
    two = session.frame
    assert two.tick == 2 and two.time == pytest.approx(2 * one.time)
    session.set_paused(False)
    assert wait(lambda: session.frame.tick > 20)
    assert not session.frame.paused


def test_the_gui_drives_the_session(app, session):
    assert app.sliders["closing_speed"].label == "V_c closing (m/s)"  # from the field's metadata
    assert set(app.sliders) == {f.name for cls in (ControllerParams, SensorParams) for f in gui_fields(cls)}
    assert tuple(app.method.options) == METHODS
    assert tuple(app.stability_estimate.options) == STABILITY_ESTIMATES
    app.method.value = "pgd"
    app.stability_estimate.value = "debiased"
    app.sliders["delta_deg"].value = 30.0
    app.sliders["noise_m"].value = 0.001
    session.tick()
    assert session.params.method == "pgd" and session.params.delta_deg == 30.0 and session.sensor.noise_m == 0.001
    assert session.params.stability_estimate == "debiased"
    app.sliders["stable_threshold_deg"].value = 500.0
    assert app.message.content == ("**Refused: Stable threshold:** Stable threshold = 500.0 deg is outside its range "
                                   "[0.5, 90.0] deg; it stays 10.0 deg")
    assert app.sliders["stable_threshold_deg"].value == 10.0
    session.tick()
    assert session.params.stable_threshold_deg == 10.0
    app.btn_grasp.value = True  # a click
    session.tick()
    app.render()
    assert session.frame.phase is Phase.CLOSING and "data-mode='closing'" in app.banner.content
    app.btn_reset.value = True
    session.tick()
    app.render()
    assert "data-mode='idle'" in app.banner.content


def test_presets_round_trip_through_the_gui(app, session, tmp_path):
    app.sliders["adjust_speed"].value = 0.002
    session.tick()
    app.preset_path.value = str(tmp_path / "p.toml")
    app.btn_save.value = True
    app.sliders["adjust_speed"].value = 0.001
    session.tick()
    app.btn_load.value = True
    session.tick()
    assert session.params.adjust_speed == 0.002 and app.sliders["adjust_speed"].value == 0.002
    (tmp_path / "bad.toml").write_text("[controller]\nclosing_speed = 9.0\n")
    app.preset_path.value = str(tmp_path / "bad.toml")
    app.btn_load.value = True
    assert "Refused" in app.message.content and "V_c closing = 9.0 is outside its range [0.001, 0.2] m/s" in app.message.content


def test_the_palm_gizmo_moves_the_arm_through_the_qp(app, session):
    import pinocchio as pin

    start = pin.SE3(session.frame.palm)
    assert session.frame.palm_target is None
    target = pin.SE3(start.rotation, start.translation + np.array([0.0, 0.05, -0.05]))
    drag(app.palm_gizmo, target.translation, app.palm_gizmo.wxyz)  # as viser runs the gizmo's callbacks
    session.tick()
    assert session.frame.palm_target is not None  # the controller took the gizmo's pose
    np.testing.assert_allclose(session.frame.palm_target.translation, target.translation, atol=1e-6)
    np.testing.assert_allclose(session.frame.palm_target.rotation, start.rotation, atol=1e-6)
    for _ in range(400):
        session.tick()
    assert np.linalg.norm(session.frame.palm.translation - target.translation) < 0.005
    # Bounded speed: the arm never jumped.
    assert np.all(np.abs(session.frame.q - session.robot.spec.home) < 1.0)


def test_a_failing_scenario_says_why(tmp_path):
    """(The passing one, scenarios/cfgd_rotated_box.toml, is a test item of its own: the plugin collects it.)"""
    bad = tmp_path / "fail.toml"
    bad.write_text('name = "wrong"\n[[step]]\npause = true\n[[step]]\npress = "grasp"\n'
                   '[[step]]\nwait_s = 0.1\n[[step]]\nexpect_mode = "holding"\n')
    report = run_scenario_file(bad, port=8320)
    text = report.text()
    assert not report.ok and "FAIL  step 4: mode is holding (mode closing)" in text, text
    assert "ok    step 1: pause True" in text and "ok    step 2: pressed grasp, mode closing" in text
    assert "        step 3: waited 0.1 s" in text and "FAILED (1 of 3)" in text


def test_malformed_scenarios_name_file_and_step(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text("[[step]]\npress = 'jump'\n")
    with pytest.raises(ScenarioError, match=r"s.toml: step 1: press must be one of"):
        load_scenario(f)
    f.write_text("[[step]]\nfly = 1\n")
    with pytest.raises(ScenarioError, match="unknown keys"):
        load_scenario(f)
    f.write_text("name = 'x'\n")
    with pytest.raises(ScenarioError, match="at least one"):
        load_scenario(f)
    f.write_text("object = 'cylinder:abc'\n[[step]]\npress = 'reach'\n")
    with pytest.raises(ScenarioError, match=r"s.toml: object 'cylinder:abc': sizes must be numbers"):
        load_scenario(f)
    f.write_text("object = 3\n[[step]]\npress = 'reach'\n")
    with pytest.raises(ScenarioError, match=r"s.toml: object must be a spec string, got 3"):
        load_scenario(f)


def test_overlay_geometry():
    c = np.zeros(3)
    a, b = np.array([1.0, 0, 0]), np.array([0, 1.0, 0])
    pts = arc_points(c, a, b, radius=0.02)
    np.testing.assert_allclose(pts[0], 0.02 * a, atol=1e-12)
    np.testing.assert_allclose(pts[-1], 0.02 * b, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(pts, axis=1), 0.02)
    circle = cap_circle(c, np.array([0, 0, 1.0]), 0.01, math.radians(45))
    np.testing.assert_allclose(circle[:, 2], 0.01 * math.cos(math.radians(45)))
    dashes = dashed_segments(c, np.ones(3))  # from 0 to (1, 1, 1): a point's position along it is its x
    assert dashes.shape == (12, 2, 3)
    np.testing.assert_allclose(dashes, dashes[..., :1] * np.ones(3), atol=1e-12)  # on the segment
    t = dashes[..., 0].ravel()
    assert t[0] == 0.0 and t[-1] == pytest.approx(1.0) and np.all(np.diff(t) > 0)  # end to end, in order
    np.testing.assert_allclose(np.diff(t), 1.0 / 23)  # 12 dashes and 11 gaps of one length
    assert angle_colour(0.05, 0.2)[1] > angle_colour(0.5, 0.2)[1]  # greener below the threshold


def _on_screen(view: View, p: np.ndarray) -> np.ndarray:
    """p's pixel offset from the screen's centre (right, down), an independent pinhole projection."""
    f = (view.target - view.eye) / np.linalg.norm(view.target - view.eye)
    up = view.up - (view.up @ f) * f
    up /= np.linalg.norm(up)
    r = p - view.eye
    scale = view.height_px / (2 * (r @ f) * math.tan(view.fov / 2))
    return np.array([r @ np.cross(f, up), -(r @ up)]) * scale


@pytest.mark.parametrize("eye", [(1.0, 0.5, 0.6), (0.5, -0.8, 0.25), (0.9, 0.0, 1.4), (0.52, 0.0, 0.9)])
def test_the_mean_angle_label_sits_under_the_finger_labels_on_the_pages_screen(eye):
    """Whatever the camera (beside, behind, steeply above), ½(φ₁+φ₂)'s label lands 30 px under
    the lower finger label, across the screen where the fingertips' centre is: in one view it had
    lain 4 cm under the centre in the world, over the second finger's label on the screen."""
    view = View(np.array(eye), np.array([0.5, 0.0, 0.2]), np.array([0.0, 0.0, 1.0]), math.radians(50), 720)
    labels = np.array([[0.45, -0.07, 0.25], [0.55, 0.07, 0.21]])
    centre = np.array([0.5, 0.0, 0.23])
    mean = under_on_screen(labels, centre, view, 30)
    shown = [_on_screen(view, q) for q in labels]
    assert _on_screen(view, mean)[1] == pytest.approx(max(y for _, y in shown) + 30, abs=1e-6)
    assert _on_screen(view, mean)[0] == pytest.approx(_on_screen(view, centre)[0], abs=1e-6)
    behind = view.eye + (view.eye - view.target)  # a label behind the camera has no place on its screen
    assert under_on_screen(np.vstack([labels, behind]), centre, view, 30) is None


@pytest.mark.parametrize("canvas", [(910, 720), (1550, 1080), None])
def test_a_framing_clear_of_the_status_panel_puts_the_hand_mid_way_in_the_free_part(canvas):
    """With a robot, the status panel (the Safety panel in it) stands tall at the view's right and
    covered a finger's label at 1280×720: the hand is framed mid-way across the part it leaves free,
    on the page's canvas, or a 1280×720 window's for a camera that has reported none."""

    class Camera:  # a page's camera as viser holds it, or (no image size) the initial one
        position = look_at = fov = None

    camera = Camera()
    if canvas is not None:
        camera.image_width, camera.image_height = canvas
    width, height = canvas or (910, 720)
    hand = np.array([0.5, 0.0, 0.2])
    for view in VIEWS.values():
        place(camera, view, hand, clear_right_px=362, canvas_px=(910, 720))
        seen = View(np.array(camera.position), np.array(camera.look_at), np.array([0.0, 0.0, 1.0]), camera.fov, height)
        x, y = _on_screen(seen, hand)
        assert width / 2 + x == pytest.approx((width - 362) / 2, abs=1e-6) and y == pytest.approx(0, abs=1e-6)
        np.testing.assert_allclose(np.array(camera.position) - camera.look_at, view.offset)  # the view's own angle
        place(camera, view, hand)  # nothing to clear: the hand in the middle
        assert np.allclose(_on_screen(View(np.array(camera.position), np.array(camera.look_at),
                                           np.array([0.0, 0.0, 1.0]), camera.fov, height), hand), 0)


def test_cli_defaults_to_the_app_and_warns_for_open_hosts():
    assert with_default_verb([]) == ["app"]
    assert with_default_verb(["--port", "8081"]) == ["app", "--port", "8081"]
    assert with_default_verb(["episode", "--json"]) == ["episode", "--json"]
    assert host_warning("127.0.0.1") is None
    assert "anyone who can reach this machine" in host_warning("0.0.0.0")


class _GlitchingSensor(MujocoSim):
    """The simulation behind the backend interface, with a corrupted reading on demand."""

    glitch = False

    def observe(self):
        obs = super().observe()
        return replace(obs, q=np.full(obs.q.shape, np.nan)) if self.glitch else obs


def test_a_nan_reading_is_a_safe_stop_not_a_crash():
    robot = RobotModel(load_scene(None))
    obj = parse_object("box:0.05x0.07x0.10")
    backend = _GlitchingSensor(robot.spec, robot, obj, start_pose=default_pose(robot.spec, obj))
    session = Session(backend, robot, record_dir=None)  # the backend is injected: no monkeypatching
    session.reach()
    for _ in range(5):
        session.tick()
    backend.glitch = True
    frame = session.tick()
    assert "bad observation" in frame.message
    backend.glitch = False
    frame = session.tick()
    assert frame.phase is Phase.FAULT and "bad observation" in frame.info.reason
    assert np.all(backend.qdot_des == 0)  # the command in force is zero velocity
    session.reset()
    assert session.tick().phase is Phase.IDLE  # and the session carries on
    session.close()


def test_every_geom_type_becomes_a_mesh(tmp_path):
    import mujoco
    import trimesh

    from reflexviz.app.scene_view import geom_mesh

    trimesh.creation.box(extents=(0.1, 0.1, 0.1)).export(tmp_path / "cube.stl")
    xml = f"""<mujoco><asset><mesh name="cube" file="{tmp_path / 'cube.stl'}"/>
      <hfield name="terrain" nrow="4" ncol="5" size="0.5 0.4 0.1 0.05"/></asset>
      <worldbody><geom type="plane" size="1 1 0.1"/><geom type="hfield" hfield="terrain"/>
      <body><freejoint/><geom type="box" size="0.1 0.2 0.3"/><geom type="sphere" size="0.1"/>
      <geom type="capsule" size="0.05 0.1"/><geom type="cylinder" size="0.05 0.1"/>
      <geom type="ellipsoid" size="0.1 0.2 0.3"/><geom type="mesh" mesh="cube"/></body></worldbody></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    for g in range(model.ngeom):
        mesh = geom_mesh(model, g)
        assert mesh is not None and len(mesh.faces) > 0, mujoco.mjtGeom(model.geom_type[g]).name
    box = geom_mesh(model, 2)
    np.testing.assert_allclose(box.extents, [0.2, 0.4, 0.6])
    terrain = geom_mesh(model, 1)
    assert len(terrain.vertices) == 20 and np.allclose(terrain.extents[:2], [1.0, 0.8])


def _drag(gizmo, position, phases=("start", "update", "end")) -> None:
    """What a drag in the page does: viser sets the handle's pose, then runs its callbacks."""
    import viser

    gizmo.position = tuple(map(float, position))
    for phase in phases:
        event = viser.TransformControlsEvent(client=None, client_id=None, target=gizmo, phase=phase)
        for callback in list(gizmo._impl_aux.update_cb):
            callback(event)


def test_the_object_gizmo_stands_clear_of_the_object_and_a_pull_draws_its_spring(app, session):
    obj = session.frame.object_position.copy()
    app.render()
    assert app.object_gizmo.position[2] > obj[2] + 0.05  # above the object, not over the contacts
    _drag(app.object_gizmo, app.object_gizmo_at(obj + [0.02, 0.01, 0.0]))
    session.tick()
    np.testing.assert_allclose(session.frame.object_position[:2], obj[:2] + [0.02, 0.01], atol=1e-3)
    session.grasp()
    session.tick()
    _drag(app.object_gizmo, app.object_gizmo_at(obj + [0.0, 0.1, 0.0]), phases=("start", "update"))
    session.tick()
    app.render()
    assert app.overlays.spring.visible  # the pull shows as a line from the object to the target
    np.testing.assert_allclose(app.overlays.spring.points[-1, 1], obj + [0.0, 0.1, 0.0], atol=1e-6)
    _drag(app.object_gizmo, app.object_gizmo.position, phases=("end",))
    app.render()
    assert not app.overlays.spring.visible


def test_readouts_tell_pause_and_step_at_once(app, session):
    from reflexviz.app.app import PLOT_EVERY

    def show() -> str:  # a tenth of a second of rendering: the readouts' refresh
        for _ in range(PLOT_EVERY):
            app.render()
        return app.readout.content

    session.tick()
    app.pause.value = True  # the checkbox, as a click sets it
    assert session.frame.paused and "**paused**" in show()
    t = session.frame.time
    app.btn_step.value = True
    session.tick()  # what the control thread does for one step
    assert session.frame.time == pytest.approx(t + 0.005)
    assert f"t = {t + 0.005:.3f} s" in show()  # shown to the tick
    app.pause.value = False
    assert "running" in show()


def test_the_object_spec_applies_from_the_form_and_a_refused_one_restores_the_field(app, session):
    app.object_spec.value = "cylinder:0.03x0.12"
    app.object_form.submit()  # Enter in the field
    session.tick()
    assert session.object_spec == "cylinder:0.03x0.12"
    app.object_spec.value = "cylinder:abc"
    app.object_form.submit()
    assert "Refused" in app.message.content and app.object_spec.value == "cylinder:0.03x0.12"


def test_a_recording_ends_with_its_episode(tmp_path):
    from reflexviz.log import read_log

    s = Session.simulated(record_dir=tmp_path, yaw=math.radians(20))
    try:
        s.reach()
        assert s.run_until(lambda f: f.phase is Phase.HOLDING, 15)
        assert s.run_until(lambda f: s.recording is None, 5)  # a little into the hold, not until the next action
        header, ticks, events = read_log(s.logs[0])
        assert events[-1]["closed"] == "held" and ticks[-1]["phase"] == "holding"
        s.grasp()
        s.tick()
        s.reset()
        s.tick()
        assert s.flush_logs() and s.recording is None and read_log(s.logs[1])[2][-1]["closed"] == "reset"
    finally:
        s.close()


def test_the_finger_labels_and_the_mean_angle_are_sent_from_the_same_tick(app, session):
    """The labels at the tips and the label of ½(φ₁+φ₂) under them are refreshed in the same
    render call: with a noisy sensor, φ moves by degrees from tick to tick, and a label from one
    tick beside a mean from another would disagree. Each label's φ_i (to 0.1°) averages to the
    shown ½(φ₁+φ₂). The readout (HTML, which the page shows a frame before its canvas labels)
    no longer carries it, nor the forces: test_browser.py checks what the page draws."""
    import re

    session.reach()
    for _ in range(3000):
        session.tick()
        if session.frame.info is not None and session.frame.info.in_contact.all():
            break
    assert session.frame.info.in_contact.all(), session.frame.phase  # both tips on the object
    compared, seen = 0, set()
    for _ in range(300):
        session.tick()
        app.render()
        labels = [label.text for label in app.overlays.labels]
        mean = app.overlays.mean_label
        sensed = re.search(r"= ([-\d.]+)° sensed", mean.text)
        if sensed is None or not mean.visible or not all(
                label.visible and "φ" in text for label, text in zip(app.overlays.labels, labels)):
            continue
        phis = [float(re.search(r"φ\d ([-\d.]+)°", text).group(1)) for text in labels]
        assert abs(np.mean(phis) - float(sensed.group(1))) <= 0.1 + 1e-9, (labels, mean.text)
        assert "sensed" not in app.readout.content and " N" not in app.readout.content  # φ and F: on the labels only
        compared += 1
        seen.add(float(sensed.group(1)))
    assert compared > 50 and len(seen) > 10  # many ticks, and the angle did move meanwhile
