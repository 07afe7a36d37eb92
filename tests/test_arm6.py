"""The second built-in robot (scenes/arm6.toml): a 6-DoF arm with a three-finger hand, a thumb
against two fingers, checked, grasping with CFGD and shown by the app."""

import re
from pathlib import Path

import numpy as np
import pytest

from reflexviz.cli import main
from reflexviz.log import read_log
from reflexviz.robot import RobotModel, load_scene
from reflexviz.studies.episode import EpisodeConfig, Simulation, run_episode


def test_scene_check_passes_the_three_finger_robot(capsys):
    assert main(["scene", "check", "arm6"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[-1] == "arm6: passed"
    assert "agree on 7 sites" in out and "fingertip thumb" in out and "fingertip middle" in out
    assert "15 named otherwise, e.g. shoulder_pan → servo_shoulder_pan" in out


def test_its_hand_opposes_a_thumb_to_a_pair():
    robot = RobotModel(load_scene("arm6"))
    assert robot.num_fingers == 3 and robot.nv == 15 and robot.finger_groups == (0, 1, 1)
    kin = robot.kinematics(robot.spec.home, robot.create_data())
    centre = kin.centre()  # between the thumb and the pair's midpoint, not the tips' centroid
    assert abs(centre[1]) < 1e-12 and kin.x.mean(axis=0)[1] < -0.015


@pytest.fixture(scope="module")
def sim():
    return Simulation.for_scene(Path("arm6"))


@pytest.mark.slow
@pytest.mark.parametrize("spec", ["box:0.05x0.07x0.10", "cylinder:0.03x0.12", "ellipsoid:0.035x0.04x0.03"])
def test_cfgd_closes_on_the_object_together_then_lifts_and_holds_it(sim, spec, tmp_path):
    log = tmp_path / "e.jsonl"
    result = run_episode(EpisodeConfig(object=spec, method="cfgd", log=log), sim)
    assert result["outcome"] == "lifted" and result["held"] and result["stable"], result
    assert result["true_angle_at_lift_deg"] < 10 and result["object_rise_m"] > 0.08, result
    # The three tips reach the object together: it has hardly moved when the last one touches
    # (8.5 mm on the cylinder, and the box and ellipsoid reaches blocked, when every tip closed at
    # one speed on the tips' centroid).
    _, ticks, _ = read_log(log)
    first = next(t for t in ticks if all(c[0] is not None for c in t["contacts"]))
    moved = np.linalg.norm((np.array(first["object"]) - np.array(ticks[0]["object"]))[:2])
    assert moved < 0.002, moved


@pytest.mark.slow
def test_the_app_starts_on_it_with_three_finger_labels_and_the_mean_of_the_angles():
    from reflexviz.app.app import App
    from reflexviz.runtime.session import Session

    session = Session.simulated(scene="arm6", record_dir=None)
    app = App(session, port=8340)
    try:
        assert len(app.overlays.labels) == 3
        session.reach()
        for _ in range(3000):
            session.tick()
            if session.frame.info is not None and session.frame.info.in_contact.all():
                break
        assert session.frame.info.in_contact.all(), session.frame.phase
        for _ in range(20):
            session.tick()
            app.render()
        texts = [label.text for label in app.overlays.labels]
        assert all(re.search(rf"φ{i + 1} [-\d.]+°", t) for i, t in enumerate(texts)), texts
        assert app.overlays.mean_label.text.startswith("mean of φᵢ = "), app.overlays.mean_label.text
    finally:
        app.close()
        session.close()


@pytest.mark.slow
def test_a_pair_finger_fading_during_the_lift_is_no_drop_while_its_side_still_holds(sim, tmp_path):
    """A wide box yawed 25°: the thumb and the index carry it (about 10 N each) and the middle
    finger's contact fades to nothing during the lift. The object is still held between the
    hand's two sides; read as a drop (any finger's contact lost), the lift stopped 4 mm up."""
    log = tmp_path / "e.jsonl"
    result = run_episode(EpisodeConfig(object="box:0.08x0.06x0.12", method="cfgd", yaw_deg=25, log=log), sim)
    assert result["outcome"] == "lifted" and result["held"] and result["object_rise_m"] > 0.08, result
    _, ticks, _ = read_log(log)
    lifting = [t for t in ticks if t["phase"] in ("lifting", "holding")]
    assert any(t["tactile"][2]["probability"] < 0.5 for t in lifting)  # the middle finger lost
