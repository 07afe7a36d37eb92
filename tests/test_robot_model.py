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
    data = robot.create_data()
    for _ in range(20):
        q = rng.uniform(lo, hi)
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        kin = robot.kinematics(q, data)
        for i, tip in enumerate(scene.fingertips):
            sid = m.site(tip.centre_site).id
            jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
            mujoco.mj_jacSite(m, d, jacp, jacr, sid)
            np.testing.assert_allclose(kin.x[i], d.site_xpos[sid], atol=1e-9)
            np.testing.assert_allclose(kin.R[i], d.site_xmat[sid].reshape(3, 3), atol=1e-9)
            np.testing.assert_allclose(kin.Jx[i], jacp, atol=1e-9)
            np.testing.assert_allclose(kin.JR[i], jacr, atol=1e-9)
        palm = m.site(scene.palm_site).id
        jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jacp, jacr, palm)
        np.testing.assert_allclose(kin.palm_pose().translation, d.site_xpos[palm], atol=1e-9)
        np.testing.assert_allclose(kin.palm_jacobian(), np.vstack([jacp, jacr]), atol=1e-9)


def test_fingertip_geometry_comes_from_the_model(robot):
    np.testing.assert_allclose(robot.tip_radii, [0.010, 0.010])
    np.testing.assert_allclose(np.linalg.norm(robot.reference_directions, axis=1), 1.0)
    assert robot.nv == 15 and robot.num_fingers == 2


def test_rejects_bad_configurations_and_foreign_data(scene, robot):
    data = robot.create_data()
    with pytest.raises(ValueError, match="shape"):
        robot.kinematics(np.zeros(3), data)
    with pytest.raises(ValueError, match="NaN"):
        robot.kinematics(np.full(15, np.nan), data)
    with pytest.raises(ValueError, match="another RobotModel"):
        RobotModel(scene).kinematics(scene.home, data)


def test_two_datas_on_one_model_are_independent(scene, robot):
    """Each user's data keeps the configuration it was evaluated at, whatever another user does."""
    qa = scene.home
    qb = scene.home + np.random.default_rng(4).normal(scale=0.3, size=robot.nv)
    ref = robot.kinematics(qa, robot.create_data())
    ref_palm, ref_J = ref.palm_pose(), ref.palm_jacobian()
    a = robot.kinematics(qa, robot.create_data())
    b = robot.kinematics(qb, robot.create_data())
    assert a.q is qa and b.q is qb
    assert not np.allclose(a.x, b.x) and not np.allclose(a.palm_pose().translation, b.palm_pose().translation)
    for got, want in ((a.x, ref.x), (a.R, ref.R), (a.Jx, ref.Jx), (a.JR, ref.JR), (a.palm_jacobian(), ref_J),
                      (a.palm_pose().homogeneous, ref_palm.homogeneous)):
        np.testing.assert_array_equal(got, want)


def test_kinematics_of_a_data_evaluated_since_are_refused(scene, robot):
    data = robot.create_data()
    old = robot.kinematics(scene.home, data)
    palm = old.palm_pose()
    at_home = palm.translation.copy()
    robot.kinematics(scene.home + 0.1, data)
    np.testing.assert_array_equal(palm.translation, at_home)  # palm_pose is a copy: it stays
    with pytest.raises(RuntimeError, match="stale"):
        old.palm_pose()
    with pytest.raises(RuntimeError, match="stale"):
        old.palm_jacobian()


def test_the_model_is_read_only(robot):
    with pytest.raises(ValueError, match="read-only"):
        robot.q_min[0] = 0.0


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


def test_the_object_place_and_table_height_are_read_defaulted_and_checked(tmp_path, scene):
    np.testing.assert_array_equal(scene.object_place, [0.5, 0.0])
    assert scene.table_height == 0.0
    place = "object_place = [0.5, 0.0]\ntable_height = 0.0\n"
    moved = load_scene(_write_scene(tmp_path, scene, **{place: "object_place = [0.45, -0.1]\ntable_height = 0.02\n"}))
    np.testing.assert_array_equal(moved.object_place, [0.45, -0.1])
    assert moved.table_height == 0.02
    unnamed = load_scene(_write_scene(tmp_path, scene, **{place: ""}))  # a scene that names neither
    np.testing.assert_array_equal(unnamed.object_place, [0.5, 0.0])
    assert unnamed.table_height == 0.0
    for bad, message in (("object_place = [0.5]", r"object_place must be \[x, y\], two finite numbers"),
                         ("object_place = [0.5, nan]", "object_place must be"),
                         ('object_place = ["a", 0.0]', "object_place must be"),
                         ("object_place = [true, 0.0]", "object_place must be"),
                         ("table_height = inf", "table_height must be a finite number"),
                         ('table_height = "low"', "table_height must be a finite number")):
        path = _write_scene(tmp_path, scene, **{place: bad + "\n"})
        with pytest.raises(SceneError, match=rf"scene.toml: {message}"):
            load_scene(path)


def test_the_simulation_stands_its_object_at_the_scenes_place(tmp_path, scene):
    from reflexviz.backends.mujoco_sim import MujocoSim
    from reflexviz.backends.objects import parse_object

    path = _write_scene(tmp_path, scene, **{"object_place = [0.5, 0.0]": "object_place = [0.45, -0.05]"})
    spec = load_scene(path)
    sim = MujocoSim(spec, RobotModel(spec), parse_object("box:0.05x0.07x0.10"))
    np.testing.assert_allclose(sim.object_position(), [0.45, -0.05, 0.05])
