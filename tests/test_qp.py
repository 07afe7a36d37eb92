import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from reflexviz.control import fingertip_tasks
from reflexviz.control.limits import Rows
from reflexviz.control.qp import JointVelocityQP
from reflexviz.control.tracking import TrackingQP
from reflexviz.robot.collision import Distances

H, MARGIN = 0.1, 0.005


@pytest.fixture(scope="module")
def tracking(robot, collision):
    return TrackingQP(robot, collision)


@pytest.fixture(scope="module")
def datas(robot, collision):
    return robot.create_data(), collision.create_data()


@settings(max_examples=60, deadline=None, derandomize=True)
@given(
    offset=st.lists(st.floats(-0.6, 0.6), min_size=15, max_size=15),
    v=st.lists(st.floats(-0.5, 0.5), min_size=6, max_size=6),
    scale=st.floats(0.05, 1.0),
)
def test_solutions_meet_every_constraint(tracking, datas, scene, robot, collision, offset, v, scale):
    q = np.clip(scene.home + np.array(offset), robot.q_min, robot.q_max)
    kin = robot.kinematics(q, datas[0])
    d = collision.distances(kin, datas[1])
    res = tracking.solve(kin, fingertip_tasks(kin, np.reshape(v, (2, 3))), d, H, MARGIN, scale, 1e-4)
    vmax = scale * scene.velocity_limits
    assert np.all(np.abs(res.qdot) <= vmax)  # clipped: never outside the bounds
    if res.solved:
        tol = 2e-3
        qn = q + res.qdot * H
        assert np.all(qn >= robot.q_min - tol) and np.all(qn <= robot.q_max + tol)
        near = d.values < tracking.collision_limit.activation
        lhs = d.values + d.jacobian @ res.qdot * H
        assert np.all(lhs[near] >= np.minimum(MARGIN, d.values[near]) - tol)
    else:
        np.testing.assert_array_equal(res.qdot, 0.0)


def test_tracking_is_exact_when_nothing_binds(tracking, datas, scene, robot, collision):
    kin = robot.kinematics(scene.home, datas[0])
    v = np.array([[0.0, -0.01, 0.002], [0.0, 0.01, 0.002]])
    res = tracking.solve(kin, fingertip_tasks(kin, v), collision.distances(kin, datas[1]), H, MARGIN, 1.0, 1e-6)
    assert res.solved
    np.testing.assert_allclose(np.einsum("ijk,k->ij", kin.Jx, res.qdot), v, atol=2e-4)


def test_infeasible_problem_gives_zero_and_a_status():
    qp = JointVelocityQP(2, [np.eye(2, dtype=bool)])
    from reflexviz.control import VelocityTask

    task = VelocityTask(np.eye(2), np.array([1.0, 1.0]))
    res = qp.solve([task], [Rows(np.eye(2), np.array([2.0, 2.0]), np.array([1.0, 1.0]))], np.full(2, 1e-4), np.ones(2))
    assert not res.solved and res.status != "solved"
    np.testing.assert_array_equal(res.qdot, 0.0)


def test_deep_penetration_beyond_speed_limits_is_infeasible(tracking, datas, scene, robot, collision):
    kin = robot.kinematics(scene.home, datas[0])
    d = collision.distances(kin, datas[1])
    deep = Distances(np.full_like(d.values, -1.0), d.jacobian, d.witness)
    res = tracking.solve(kin, fingertip_tasks(kin, np.zeros((2, 3))), deep, H, MARGIN, 1.0, 1e-4)
    assert not res.solved
    np.testing.assert_array_equal(res.qdot, 0.0)


def test_bad_inputs_are_rejected(tracking, datas, scene, robot, collision):
    kin = robot.kinematics(scene.home, datas[0])
    with pytest.raises(ValueError, match="NaN"):
        fingertip_tasks(kin, np.full((2, 3), np.nan))
    with pytest.raises(ValueError, match="do not match"):
        fingertip_tasks(kin, np.zeros((2, 2)))
    d = collision.distances(kin, datas[1])
    broken = Distances(np.zeros_like(d.values), np.full_like(d.jacobian, np.nan), d.witness)  # every row active
    with pytest.raises(ValueError, match="NaN"):
        tracking.solve(kin, [], broken, H, MARGIN, 1.0, 1e-4)
