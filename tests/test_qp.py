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
    v=st.lists(st.floats(-0.2, 0.2), min_size=6, max_size=6),  # up to the largest closing speed V_c
    scale=st.floats(0.05, 1.0),
)
def test_solutions_meet_every_constraint(datas, scene, robot, collision, offset, v, scale):
    # A fresh QP per example: warm-started from an unrelated random problem, OSQP can run out
    # of iterations on a feasible one (the controller's successive problems are close).
    tracking = TrackingQP(robot, collision)
    q = np.clip(scene.home + np.array(offset), robot.q_min, robot.q_max)
    kin = robot.kinematics(q, datas[0])
    d = collision.distances(kin, datas[1])
    res = tracking.solve(kin, fingertip_tasks(kin, np.reshape(v, (2, 3))), d, H, MARGIN, scale, 1e-4)
    if d.values.min() >= MARGIN:  # q̇ = 0 meets every row: the problem is feasible
        assert res.status == "solved" and res.solved, res.status
    if not res.solved:
        np.testing.assert_array_equal(res.qdot, 0.0)
        return
    # The solver's own q̇, before the clip, meets every row to OSQP's tolerance
    # (primal residual ≤ eps_abs + eps_rel·max(‖Ax‖∞, ‖z‖∞), in the rows' units).
    x, vmax = res.unclipped, scale * scene.velocity_limits
    near = d.values < tracking.collision_limit.activation
    Ax = np.concatenate([x, x, d.jacobian[near] @ x])
    lower = np.concatenate([-vmax, (robot.q_min - q) / H, (MARGIN - d.values[near]) / H])
    upper = np.concatenate([vmax, (robot.q_max - q) / H, np.full(near.sum(), np.inf)])
    z = np.clip(Ax, lower, upper)
    settings = tracking.qp.settings
    tol = settings["eps_abs"] + settings["eps_rel"] * max(np.abs(Ax).max(), np.abs(z).max())
    assert np.all(np.abs(x) <= vmax + tol)  # velocity bounds
    qn = q + x * H  # the horizon joint limits
    assert np.all(qn >= robot.q_min - tol * H) and np.all(qn <= robot.q_max + tol * H)
    assert np.all(d.values[near] + d.jacobian[near] @ x * H >= MARGIN - tol * H)  # the collision rows
    # The command is that solution, clipped only by what the tolerance allows.
    np.testing.assert_allclose(res.qdot, x, rtol=0, atol=tol)


def test_tracking_is_exact_when_nothing_binds(tracking, datas, scene, robot, collision):
    kin = robot.kinematics(scene.home, datas[0])
    v = np.array([[0.0, -0.01, 0.002], [0.0, 0.01, 0.002]])
    res = tracking.solve(kin, fingertip_tasks(kin, v), collision.distances(kin, datas[1]), H, MARGIN, 1.0, 1e-6)
    assert res.solved
    np.testing.assert_allclose(np.einsum("ijk,k->ij", kin.Jx, res.qdot), v, atol=2e-4)


def test_infeasible_problem_gives_zero_and_a_status():
    from reflexviz.control import VelocityTask

    qp = JointVelocityQP(2, np.eye(2, dtype=bool))
    task = VelocityTask(np.eye(2), np.array([1.0, 1.0]))
    rows = Rows(np.eye(2), np.array([0, 1]), np.array([2.0, 2.0]), np.array([1.0, 1.0]))  # lower > upper
    res = qp.solve([task], -np.ones(2), np.ones(2), rows, np.full(2, 1e-4))
    assert not res.solved and res.status != "solved"
    np.testing.assert_array_equal(res.qdot, 0.0)
    res = qp.solve([task], np.ones(2), -np.ones(2), None, np.full(2, 1e-4))  # an empty box
    assert not res.solved and "primal infeasible" in res.status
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
