import mujoco
import numpy as np
import pytest

from reflexviz.robot import SceneError, load_scene
from reflexviz.robot.model import RobotModel


def _mujoco(scene):
    m = mujoco.MjModel.from_xml_path(str(scene.mjcf))
    return m, mujoco.MjData(m)


def test_mujoco_and_pinocchio_agree_on_fingertips(scene, robot):
    m, d = _mujoco(scene)
    rng = np.random.default_rng(0)
    lo = np.where(np.isfinite(robot.q_min), robot.q_min, -np.pi)
    hi = np.where(np.isfinite(robot.q_max), robot.q_max, np.pi)
    for _ in range(20):
        q = rng.uniform(lo, hi)
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        kin = robot.fingertip_kinematics(q)
        for i, tip in enumerate(scene.fingertips):
            sid = m.site(tip.centre_site).id
            jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
            mujoco.mj_jacSite(m, d, jacp, jacr, sid)
            np.testing.assert_allclose(kin.x[i], d.site_xpos[sid], atol=1e-9)
            np.testing.assert_allclose(kin.R[i], d.site_xmat[sid].reshape(3, 3), atol=1e-9)
            np.testing.assert_allclose(kin.Jx[i], jacp, atol=1e-9)
            np.testing.assert_allclose(kin.JR[i], jacr, atol=1e-9)


def test_fingertip_geometry_comes_from_the_model(robot):
    np.testing.assert_allclose(robot.tip_radii, [0.010, 0.010])
    np.testing.assert_allclose(np.linalg.norm(robot.reference_directions, axis=1), 1.0)
    assert robot.nv == 15 and robot.num_fingers == 2


def test_rejects_bad_configurations(robot):
    with pytest.raises(ValueError, match="shape"):
        robot.fingertip_kinematics(np.zeros(3))
    with pytest.raises(ValueError, match="NaN"):
        robot.fingertip_kinematics(np.full(15, np.nan))


def _write_scene(tmp_path, scene, **changes):
    text = scene.path.read_text()
    for old, new in changes.items():
        assert old in text
        text = text.replace(old, new)
    for f in (scene.mjcf, scene.robot):
        (tmp_path / f.name).write_text(f.read_text())
    path = tmp_path / "scene.toml"
    path.write_text(text)
    return path


def test_malformed_scene_files_name_the_file_and_element(tmp_path, scene):
    bad = _write_scene(tmp_path, scene, **{'geom = "left_tip"': 'geom = "left_thumb"'})
    with pytest.raises(SceneError, match=r"gen3_two_finger_hand.xml.*left_thumb"):
        RobotModel(load_scene(bad))
    bad = _write_scene(tmp_path, scene, **{'centre_site = "right_tip_centre"': 'centre_site = "nowhere"'})
    with pytest.raises(SceneError, match="nowhere"):
        RobotModel(load_scene(bad))
    bad = _write_scene(tmp_path, scene, **{'palm_site = "palm_site"': 'palm_site = 3'})
    with pytest.raises(SceneError, match=r"scene.toml: the scene.palm_site must be a str"):
        load_scene(bad)
    bad = _write_scene(tmp_path, scene, **{'mjcf = "table.xml"': 'mjcf = "missing.xml"'})
    with pytest.raises(SceneError, match="missing.xml"):
        load_scene(bad)
    (tmp_path / "broken.toml").write_text("name = [")
    with pytest.raises(SceneError, match="broken.toml: not valid TOML"):
        load_scene(tmp_path / "broken.toml")
    with pytest.raises(SceneError, match="not found"):
        load_scene(tmp_path / "absent.toml")


def test_broken_mjcf_is_reported(tmp_path, scene):
    path = _write_scene(tmp_path, scene)
    (tmp_path / scene.robot.name).write_text("<mujoco><worldbody><body name='x'>")
    with pytest.raises(SceneError, match="gen3_two_finger_hand.xml: Pinocchio could not read"):
        RobotModel(load_scene(path))
