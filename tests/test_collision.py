import mujoco
import numpy as np
import pytest

from reflexviz.robot import CollisionModel


def test_distance_jacobian_matches_finite_differences(scene, robot, collision):
    rng = np.random.default_rng(1)
    h = 1e-5
    data, geometry = robot.create_data(), collision.create_data()

    def distances(q):
        return collision.distances(robot.kinematics(q, data), geometry)

    for _ in range(5):
        q = scene.home + rng.normal(scale=0.3, size=robot.nv)
        d = distances(q)
        fd = np.zeros_like(d.jacobian)
        for j in range(robot.nv):
            dq = np.zeros(robot.nv)
            dq[j] = h
            a = distances(q + dq).values
            b = distances(q - dq).values
            fd[:, j] = (a - b) / (2 * h)
        np.testing.assert_allclose(d.jacobian, fd, atol=2e-4)


def test_distances_agree_with_mujoco(scene, robot, collision):
    m = mujoco.MjModel.from_xml_path(str(scene.mjcf))
    data = mujoco.MjData(m)
    rng = np.random.default_rng(2)
    kin_data, geometry = robot.create_data(), collision.create_data()
    for _ in range(5):
        q = scene.home + rng.normal(scale=0.3, size=robot.nv)
        data.qpos[:] = q
        mujoco.mj_kinematics(m, data)
        d = collision.distances(robot.kinematics(q, kin_data), geometry)
        for (a, b), value in zip(collision.pair_names, d.values):
            ref = mujoco.mj_geomDistance(m, data, m.geom(a).id, m.geom(b).id, 1.0, None)
            assert abs(ref - value) < 1e-5, (a, b, ref, value)


def test_pairs_cover_self_and_environment(collision):
    names = set(collision.pair_names)
    assert ("left_tip", "right_tip") in names
    assert any("table" in pair for pair in names)


def test_distances_within_reads_only_near_pairs(scene, robot, collision):
    kin, geometry = robot.kinematics(scene.home, robot.create_data()), collision.create_data()
    full = collision.distances(kin, geometry)
    near = collision.distances(kin, geometry, within=0.1)
    close = full.values < 0.1
    assert 0 < close.sum() < close.size
    np.testing.assert_allclose(near.values, full.values, atol=1e-9)
    np.testing.assert_allclose(near.jacobian[close], full.jacobian[close], atol=1e-6)
    np.testing.assert_allclose(near.witness[close], full.witness[close], atol=1e-6)
    assert np.all(near.jacobian[~close] == 0) and np.all(np.isnan(near.witness[~close]))


def test_two_datas_on_one_model_are_independent(scene, robot, collision):
    """Each user's geometry data answers for the kinematics it is given, whatever another did since."""
    rng = np.random.default_rng(3)
    qa, qb = scene.home, scene.home + rng.normal(scale=0.3, size=robot.nv)
    a = collision.distances(robot.kinematics(qa, robot.create_data()), collision.create_data())
    data, geometry = robot.create_data(), collision.create_data()
    kin = robot.kinematics(qa, data)
    other, other_geometry = robot.kinematics(qb, robot.create_data()), collision.create_data()
    b = collision.distances(other, other_geometry)
    again = collision.distances(kin, geometry)
    assert not np.allclose(a.values, b.values)
    np.testing.assert_array_equal(again.values, a.values)
    np.testing.assert_array_equal(again.jacobian, a.jacobian)


def test_distances_refuse_stale_or_foreign_data(scene, robot, collision):
    data, geometry = robot.create_data(), collision.create_data()
    kin = robot.kinematics(scene.home, data)
    robot.kinematics(scene.home + 0.1, data)  # the same data, evaluated again elsewhere
    with pytest.raises(RuntimeError, match="stale"):
        collision.distances(kin, geometry)
    other = CollisionModel(robot)
    with pytest.raises(ValueError, match="another model"):
        other.distances(robot.kinematics(scene.home, data), geometry)
