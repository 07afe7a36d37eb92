from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from reflexviz.control import VelocityTask, fingertip_tasks
from reflexviz.control.limits import Rows
from reflexviz.control.qp import JointVelocityQP
from reflexviz.control.tracking import TrackingQP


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


def test_after_a_binding_row_osqp_goes_first_until_its_duals_say_the_row_is_free():
    """While a row binds, OSQP solves without the closed form being tried first; once OSQP's
    solution holds no row at its bound the closed form (exact, 0 iterations) is back. The
    answers are the problem's either way."""
    from reflexviz.control import VelocityTask

    qp = JointVelocityQP(2, np.ones((1, 2), dtype=bool))
    box = (-np.full(2, 10.0), np.full(2, 10.0))

    def row(upper: float) -> Rows:  # x₁ + x₂ ≤ upper
        return Rows(np.array([[1.0, 1.0]]), np.array([0]), np.array([-np.inf]), np.array([upper]))

    task = VelocityTask(np.eye(2), np.array([1.0, 2.0]))
    damping = np.full(2, 1e-6)
    bound = qp.solve([task], *box, row(1.0), damping)  # x₁ + x₂ ≤ 1 binds: (0, 1)
    assert bound.iterations > 0 and np.allclose(bound.qdot, [0.0, 1.0], atol=1e-3)
    again = qp.solve([task], *box, row(2.0), damping)  # still binds: OSQP first, (0.5, 1.5)
    assert again.iterations > 0 and np.allclose(again.qdot, [0.5, 1.5], atol=1e-3)
    free = qp.solve([task], *box, row(5.0), damping)  # free now: OSQP finds it, its duals go to zero
    assert free.iterations > 0 and np.allclose(free.qdot, [1.0, 2.0], atol=1e-3)
    exact = qp.solve([task], *box, row(5.0), damping)  # and the closed form is back
    assert exact.iterations == 0 and np.allclose(exact.qdot, [1.0, 2.0], atol=1e-5)


def test_deep_penetration_beyond_speed_limits_is_infeasible(tracking, datas, scene, robot, collision):
    kin = robot.kinematics(scene.home, datas[0])
    d = collision.distances(kin, datas[1])
    deep = replace(d, values=np.full_like(d.values, -1.0))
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
    broken = replace(d, values=np.zeros_like(d.values), rows=np.full_like(d.rows, np.nan))  # every row active
    with pytest.raises(ValueError, match="NaN"):
        tracking.solve(kin, [], broken, H, MARGIN, 1.0, 1e-4)


def _full_problem_reference(robot, collision, q, tasks, d, scale, damping=1e-4, activation=0.05):
    """The eq. 12 QP as set up before the rows were reduced — velocity rows, horizon joint-limit
    rows clipped into the velocity box, one row per collision pair (open when farther than the
    activation distance) — solved tightly by OSQP: (status, q̇)."""
    import osqp
    import scipy.sparse as sp

    n = robot.nv
    v = scale * robot.spec.velocity_limits
    J = np.concatenate([t.jacobian * np.sqrt(t.weight) for t in tasks])
    s = np.concatenate([t.target * np.sqrt(t.weight) for t in tasks])
    P = J.T @ J + np.diag(damping * np.asarray(robot.spec.damping_weights, dtype=float))
    near = d.values < activation
    A = np.vstack([np.eye(n), np.eye(n), np.where(near[:, None], d.jacobian, 0.0)])
    lower = np.concatenate([-v, np.minimum((robot.q_min - q) / H, v), np.where(near, (MARGIN - d.values) / H, -np.inf)])
    upper = np.concatenate([v, np.maximum((robot.q_max - q) / H, -v), np.full(d.values.size, np.inf)])
    solver = osqp.OSQP()
    solver.setup(sp.csc_matrix(np.triu(P)), -J.T @ s, sp.csc_matrix(A), lower, upper, verbose=False,
                 eps_abs=1e-10, eps_rel=1e-10, max_iter=200000, polishing=True)
    res = solver.solve(raise_error=False)
    return res.info.status, res.x


def _near_table_and_limits(robot, collision, scene, rng, count):
    """Random configurations around home, half of them with some joints at, inside or past a
    limit, and fingertip velocities biased toward the table."""
    data, geometry = robot.create_data(), collision.create_data()
    span = np.where(np.isfinite(robot.q_max - robot.q_min), robot.q_max - robot.q_min, np.inf)
    for i in range(count):
        q = np.clip(scene.home + rng.uniform(-0.6, 0.6, robot.nv), robot.q_min, robot.q_max)
        if i % 2:
            at = (rng.random(robot.nv) < 0.3) & np.isfinite(span)
            q = np.where(at, np.where(rng.random(robot.nv) < 0.5, robot.q_min, robot.q_max), q)
            q = q + at * np.where(q == robot.q_max, 1, -1) * rng.uniform(-0.02, 0.05, robot.nv) * np.minimum(span, 1)
        kin = robot.kinematics(q, data)
        v = rng.uniform(-0.2, 0.2, (2, 3)) + [0.0, 0.0, -0.1]
        yield q, kin, fingertip_tasks(kin, v), collision.distances(kin, geometry, within=0.05), rng.uniform(0.1, 1.0)


def test_reduced_problem_solves_the_full_one(robot, collision, scene):
    # One box row per joint and only the collision rows in force is the same QP as the full one:
    # the same q̇, both solved tightly (at the controller's eps 1e-4, q̇ is only determined to
    # ~1 rad/s along the joint motions the tasks do not see, where the curvature is λ = 1e-4),
    # over a sequence of unrelated problems on one QP (its set-ups warm-started from each
    # other), near the table and near or past joint limits.
    tracking = TrackingQP(robot, collision)
    tracking.qp = JointVelocityQP(robot.nv, tracking.collision_limit.pattern, eps=1e-9, max_iter=100000)
    rng = np.random.default_rng(7)
    compared = binding = 0
    for q, kin, tasks, d, scale in _near_table_and_limits(robot, collision, scene, rng, 120):
        res = tracking.solve(kin, tasks, d, H, MARGIN, scale, 1e-4)
        status, ref = _full_problem_reference(robot, collision, q, tasks, d, scale)
        if status != "solved":
            assert not res.solved
            continue
        assert res.solved, res.status
        np.testing.assert_allclose(res.qdot, ref, rtol=0, atol=1e-4)
        compared += 1
        binding += res.iterations > 0
    assert compared >= 80 and binding >= 20, (compared, binding)


def _tight(P, q, A, lower, upper):
    import osqp
    import scipy.sparse as sp

    solver = osqp.OSQP()
    solver.setup(sp.csc_matrix(np.triu(P)), q, sp.csc_matrix(A), lower, upper, verbose=False,
                 eps_abs=1e-10, eps_rel=1e-10, max_iter=200000, polishing=True)
    return solver.solve(raise_error=False).x


@pytest.mark.parametrize("cache_size", [1, 8])
def test_a_cached_setup_reused_after_the_rows_change_back(cache_size):
    from reflexviz.control import VelocityTask

    pattern = np.array([[1, 1, 0], [0, 1, 1], [1, 0, 1]], dtype=bool)
    A = pattern.astype(float)
    qp = JointVelocityQP(3, pattern, cache_size=cache_size)
    box = np.full(3, 2.0)
    setups = []
    for k, active in enumerate([[0], [1, 2], [0], [1, 2], [], [0]]):
        v = np.array([1.0, 1.2, 0.9]) + 0.05 * k  # every row in force binds, the box alone too
        rows = Rows(A[active], np.array(active, dtype=int), np.full(len(active), -np.inf), np.full(len(active), 0.5))
        res = qp.solve([VelocityTask(np.eye(3), v)], -box, box if active else np.full(3, 0.6), rows, np.full(3, 1e-4))
        assert res.solved and res.iterations > 0, res.status
        upper = box if active else np.full(3, 0.6)
        ref = _tight(np.eye(3) * (1 + 1e-4), -v, np.vstack([np.eye(3), A[active]]),
                     np.concatenate([-box, np.full(len(active), -np.inf)]), np.concatenate([upper, np.full(len(active), 0.5)]))
        np.testing.assert_allclose(res.qdot, ref, atol=1e-3)
        setups.append(qp._last)
    assert len(qp._cache) <= cache_size
    if cache_size > 2:
        assert setups[0] is setups[2] is setups[5] and setups[1] is setups[3]  # reused, not set up again


def test_a_configuration_past_a_joint_limit_returns_at_the_allowed_speed(robot, collision, scene, datas):
    tracking = TrackingQP(robot, collision)
    scale = 0.5

    def past_limit(j, past):
        q = scene.home.copy()
        q[j] = robot.q_max[j] + past
        kin = robot.kinematics(q, datas[0])
        return kin, collision.distances(kin, datas[1], within=0.05)

    # A joint limited in range whose excursion keeps every collision pair clear (feasible).
    j = next(j for j in np.flatnonzero(np.isfinite(robot.q_max))
             if min(past_limit(j, p)[1].values.min() for p in (1.0, 0.01)) > 2 * MARGIN)
    v = scale * scene.velocity_limits[j]
    for past, expected in [(1.0, -v), (0.01, -0.01 / H)]:  # far past: full speed; just past: back in H
        kin, d = past_limit(j, past)
        tasks = fingertip_tasks(kin, np.zeros((2, 3)))
        tasks.append(VelocityTask(np.eye(robot.nv)[[j]], np.array([1.0])))  # pulling further out
        for _ in range(2):  # set up, then updated
            res = tracking.solve(kin, tasks, d, H, MARGIN, scale, 1e-4)
            assert res.solved, res.status
            assert res.qdot[j] == pytest.approx(expected, abs=1e-9)
            assert np.all(np.abs(res.qdot) <= scale * scene.velocity_limits)


def test_bad_configurations_and_limits_are_rejected(tracking, datas, scene, robot, collision):
    kin = robot.kinematics(scene.home, datas[0])
    d = collision.distances(kin, datas[1], within=0.05)
    tasks = fingertip_tasks(kin, np.zeros((2, 3)))
    bad = type("K", (), {"q": np.full(robot.nv, np.nan)})()
    with pytest.raises(ValueError, match="NaN"):
        tracking.solve(bad, tasks, d, H, MARGIN, 1.0, 1e-4)
    with pytest.raises(ValueError, match="scale"):
        tracking.solve(kin, tasks, d, H, MARGIN, -1.0, 1e-4)
    with pytest.raises(ValueError, match="horizon"):
        tracking.solve(kin, tasks, d, 0.0, MARGIN, 1.0, 1e-4)
    short = replace(d, values=d.values[:-1], near=d.near[:-1], rows=d.rows[:-1])
    with pytest.raises(ValueError, match="shape"):
        tracking.solve(kin, tasks, short, H, MARGIN, 1.0, 1e-4)
    with pytest.raises(ValueError, match="columns"):
        tracking.solve(kin, [VelocityTask(np.ones((1, 3)), np.ones(1))], d, H, MARGIN, 1.0, 1e-4)
    with pytest.raises(ValueError, match="damping"):
        JointVelocityQP(2, np.zeros((0, 2), bool)).solve([], -np.ones(2), np.ones(2), None, np.ones(3))
