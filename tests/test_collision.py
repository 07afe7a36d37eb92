import mujoco
import numpy as np


def test_distance_jacobian_matches_finite_differences(scene, robot, collision):
    rng = np.random.default_rng(1)
    h = 1e-5
    for _ in range(5):
        q = scene.home + rng.normal(scale=0.3, size=robot.nv)
        robot.update(q)
        d = collision.distances()
        fd = np.zeros_like(d.jacobian)
        for j in range(robot.nv):
            dq = np.zeros(robot.nv)
            dq[j] = h
            robot.update(q + dq)
            a = collision.distances().values
            robot.update(q - dq)
            b = collision.distances().values
            fd[:, j] = (a - b) / (2 * h)
        np.testing.assert_allclose(d.jacobian, fd, atol=2e-4)


def test_distances_agree_with_mujoco(scene, robot, collision):
    m = mujoco.MjModel.from_xml_path(str(scene.mjcf))
    data = mujoco.MjData(m)
    rng = np.random.default_rng(2)
    for _ in range(5):
        q = scene.home + rng.normal(scale=0.3, size=robot.nv)
        data.qpos[:] = q
        mujoco.mj_kinematics(m, data)
        robot.update(q)
        d = collision.distances()
        for (a, b), value in zip(collision.pair_names, d.values):
            ref = mujoco.mj_geomDistance(m, data, m.geom(a).id, m.geom(b).id, 1.0, None)
            assert abs(ref - value) < 1e-5, (a, b, ref, value)


def test_pairs_cover_self_and_environment(collision):
    names = set(collision.pair_names)
    assert ("left_tip", "right_tip") in names
    assert any("table" in pair for pair in names)


def test_distances_within_reads_only_near_pairs(scene, robot, collision):
    robot.update(scene.home)
    full = collision.distances()
    near = collision.distances(within=0.1)
    close = full.values < 0.1
    assert 0 < close.sum() < close.size
    np.testing.assert_allclose(near.values, full.values, atol=1e-9)
    np.testing.assert_allclose(near.jacobian[close], full.jacobian[close], atol=1e-6)
    np.testing.assert_allclose(near.witness[close], full.witness[close], atol=1e-6)
    assert np.all(near.jacobian[~close] == 0) and np.all(np.isnan(near.witness[~close]))
