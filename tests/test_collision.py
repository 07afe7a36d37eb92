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


def test_the_distance_rate_bound_holds_between_random_configurations(robot, collision):
    """Γ_k(q₁) ≥ Γ_k(q₀) − Σ_j L[k, j] |q₁ − q₀|_j for every pair, near and far steps alike: what
    lets a tick skip coal when every pair stays beyond the activation distance."""
    rng = np.random.default_rng(7)
    lo, hi = np.maximum(robot.q_min, -np.pi), np.minimum(robot.q_max, np.pi)
    data, geometry = robot.create_data(), collision.create_data()
    slack = []
    for _ in range(400):
        q0 = rng.uniform(lo, hi)
        q1 = np.clip(q0 + rng.normal(size=q0.size) * rng.choice([0.001, 0.01, 0.1, 0.5]), lo, hi)
        d0 = collision.distances(robot.kinematics(q0, data), geometry).values
        d1 = collision.distances(robot.kinematics(q1, data), geometry).values
        slack.append(d1 - (d0 - collision._lipschitz @ np.abs(q1 - q0)))
    slack = np.array(slack)
    assert slack.min() >= -1e-9  # never above the true distance
    assert np.median(slack) < 0.5  # and not vacuous


def test_coal_is_asked_only_for_the_pairs_the_bound_cannot_keep_beyond_within(scene, robot, collision):
    data, geometry = robot.create_data(), collision.create_data()

    def truth(q):
        return collision.distances(robot.kinematics(q, robot.create_data()), collision.create_data(), within=0.05)

    q = scene.home.astype(float)
    first = collision.distances(robot.kinematics(q, data), geometry, within=0.05, bound_far=True)
    assert first.exact and first.values.min() > 0.05  # home: nothing near, every pair evaluated
    nudged = q + 1e-3
    bound = collision.distances(robot.kinematics(nudged, data), geometry, within=0.05, bound_far=True)
    plain = collision.distances(robot.kinematics(nudged, data), geometry, within=0.05)  # without: exact
    assert plain.exact and not bound.exact and bound.near.size == 0 and not bound.jacobian.any()
    assert np.all(bound.values <= truth(nudged).values + 1e-12) and bound.values.min() >= 0.05
    # Down to the table (the bench's pressing run, every 5th tick): the pairs the bound no longer
    # clears are evaluated, and the rows are the exact ones.
    from reflexviz.bench import _pressing_trajectory
    from reflexviz.studies.episode import Simulation

    for o in _pressing_trajectory(Simulation.for_scene(None))[0][::5]:
        got, want = collision.distances(robot.kinematics(o.q, data), geometry, within=0.05, bound_far=True), truth(o.q)
        assert np.all(got.values <= want.values + 1e-9)
        np.testing.assert_array_equal(got.near, want.near)
        np.testing.assert_allclose(got.jacobian, want.jacobian, atol=1e-12)
        np.testing.assert_allclose(got.values[got.near], want.values[want.near], atol=1e-12)
    assert want.near.size > 0  # the arm did come within the activation distance


def test_the_collision_rows_are_the_near_pairs_and_never_beyond_the_distance_they_were_read_within(robot, collision):
    """The rows in force are read from the near pairs' rows of dΓ/dq: a smaller activation distance
    takes a subset of them, a larger one than the distances were read within is refused (those
    pairs have no rows, and under the bound no exact values)."""
    from reflexviz.bench import _pressing_trajectory
    from reflexviz.control.limits import CollisionLimit
    from reflexviz.studies.episode import Simulation

    data, geometry = robot.create_data(), collision.create_data()
    q = _pressing_trajectory(Simulation.for_scene(None))[0][-1].q  # the hand down on the table
    d = collision.distances(robot.kinematics(q, data), geometry, within=0.05)
    limit = CollisionLimit(collision.pattern)
    rows = limit.rows(d, 0.1, 0.005, 0.05)
    assert rows.active.size > 0
    np.testing.assert_array_equal(rows.active, np.flatnonzero(d.values < 0.05))
    np.testing.assert_array_equal(rows.A, d.jacobian[rows.active])
    np.testing.assert_allclose(rows.lower, (0.005 - d.values[rows.active]) / 0.1)
    closer = limit.rows(d, 0.1, 0.005, 0.01)
    assert 0 < closer.active.size < rows.active.size  # the tips on the table, the wrist above it
    np.testing.assert_array_equal(closer.active, np.flatnonzero(d.values < 0.01))
    np.testing.assert_array_equal(closer.A, d.jacobian[closer.active])
    with pytest.raises(ValueError, match="within"):
        limit.rows(d, 0.1, 0.005, 0.08)
