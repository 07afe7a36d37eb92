"""The control step's compiled kernels against the grasp maths they compute (reflexviz.grasp)."""

import numpy as np
import pytest

from reflexviz.control import kernels
from reflexviz.grasp import ANTIPODAL, AntipodalStability, cfgd_field, pgd_field, with_normal_bias
from reflexviz.grasp.stability import cross_finger_mask
from reflexviz.grasp.geometry import angle

RNG = np.random.default_rng(16)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _rotations(m: int) -> np.ndarray:
    q, _ = np.linalg.qr(RNG.normal(size=(m, 3, 3)))
    return q


@pytest.mark.parametrize("m", [2, 3])
def test_tip_contacts_are_the_sphere_points_of_the_sensed_directions(m):
    for _ in range(200):
        T = np.zeros((m, 4, 4))
        T[:, :3, :3], T[:, :3, 3] = _rotations(m), RNG.normal(size=(m, 3))
        R, x = T[:, :3, :3], T[:, :3, 3].copy()  # R strided, as the kinematics hold it
        radii = RNG.uniform(0.005, 0.02, m)
        points = RNG.normal(size=(m, 3)) * 0.01
        contact = RNG.random(m) < 0.7
        touch, local, n, c = kernels.tip_contacts(points, contact, R, x, radii)
        np.testing.assert_array_equal(touch, contact)
        d = points / np.linalg.norm(points, axis=1, keepdims=True)
        expected_n = np.einsum("ikj,ij->ik", R, d)
        for i in range(m):
            if contact[i]:
                np.testing.assert_allclose(local[i], d[i], rtol=0, atol=1e-15)
                np.testing.assert_allclose(n[i], expected_n[i], rtol=0, atol=1e-15)
                np.testing.assert_allclose(c[i], x[i] + radii[i] * expected_n[i], rtol=0, atol=1e-15)
            else:
                assert np.isnan(local[i]).all() and np.isnan(n[i]).all() and np.isnan(c[i]).all()


def test_a_point_of_any_size_reads_as_its_direction_and_an_infinite_one_as_none():
    R, x, radii = np.broadcast_to(np.eye(3), (2, 3, 3)), np.zeros((2, 3)), np.full(2, 0.01)
    d = np.array([0.6, 0.0, 0.8])
    for scale in (1e-8, 1.0, 1e150, 1e300):  # 1e300: the squares overflow
        touch, local, n, c = kernels.tip_contacts(np.stack([scale * d, -scale * d]), np.ones(2, dtype=bool), R, x, radii)
        assert touch.all()
        np.testing.assert_allclose(local, [d, -d], rtol=0, atol=1e-15)
    touch, local, n, c = kernels.tip_contacts(np.array([[np.inf, 0.0, 0.0], [0.0, 0.0, 1e-10]]), np.ones(2, dtype=bool),
                                              R, x, radii)
    assert touch.tolist() == [True, False] and np.isnan(n).all()  # touching with no direction; too close to the centre


def test_a_point_at_the_tip_centre_or_not_a_number_is_no_contact():
    R, x, radii = np.broadcast_to(np.eye(3), (3, 3, 3)), np.zeros((3, 3)), np.full(3, 0.01)
    points = np.array([[0.0, 0.0, 0.0], [np.nan, 0.0, 0.01], [0.0, 0.0, 0.01]])
    touch, local, n, c = kernels.tip_contacts(points, np.ones(3, dtype=bool), R, x, radii)
    assert touch.tolist() == [False, False, True]
    assert np.isnan(c[:2]).all() and np.isnan(n[:2]).all()
    np.testing.assert_array_equal(c[2], [0.0, 0.0, 0.01])


def test_angles_are_the_grasp_maths_angle():
    a, b = RNG.normal(size=(500, 3)), RNG.normal(size=(500, 3))
    b[:5] = 3.0 * a[:5]  # parallel: 0
    b[5:10] = -a[5:10]  # opposite: π
    np.testing.assert_allclose(kernels.angles(a, b), angle(a, b), rtol=0, atol=1e-15)
    assert np.all(kernels.angles(a[:5], b[:5]) < 1e-7)
    np.testing.assert_allclose(kernels.angles(a[5:10], b[5:10]), np.pi, atol=1e-7)


def _contacts(m: int) -> tuple[np.ndarray, np.ndarray]:
    return RNG.normal(size=(m, 3)) * 0.05, _unit(RNG.normal(size=(m, 3)))


# The stability functions the controller runs: two fingers; three against the others' centroid;
# two against one and two against two by side (AntipodalStability's groups).
FUNCTIONS = [(2, ANTIPODAL), (3, ANTIPODAL), (3, AntipodalStability((0, 0, 1))), (4, AntipodalStability((0, 1, 0, 1)))]


@pytest.mark.parametrize("m, function", FUNCTIONS)
def test_antipodal_angles_and_gradients_are_eq_10s(m, function):
    W = function.chain(m)
    for _ in range(300):
        c, n = _contacts(m)
        phi, G = kernels.antipodal_angles(c, n, W, True)
        phi_ref, G_ref = function.angles_and_gradients(c, n)
        np.testing.assert_allclose(phi, phi_ref, rtol=0, atol=1e-14)
        np.testing.assert_allclose(G, G_ref, rtol=1e-12, atol=1e-12)
        angles_only, none = kernels.antipodal_angles(c, n, W, False)
        np.testing.assert_array_equal(angles_only, phi)
        assert none.size == 0
        np.testing.assert_allclose(angles_only, function.angles(c, n), rtol=0, atol=1e-14)


def test_antipodal_edge_cases_are_the_grasp_maths_ones():
    # Antipodal (φ = 0, no gradient), opposite (φ = π, no gradient), coincident (π/2, no gradient).
    c = np.array([[0.0, -0.02, 0.0], [0.0, 0.02, 0.0]])
    cases = [np.array([[0.0, 1.0, 0.0], [0.0, -1.0, 0.0]]), np.array([[0.0, -1.0, 0.0], [0.0, 1.0, 0.0]])]
    for n in cases:
        phi, G = kernels.antipodal_angles(c, n, ANTIPODAL.chain(2), True)
        phi_ref, G_ref = ANTIPODAL.angles_and_gradients(c, n)
        np.testing.assert_allclose(phi, phi_ref, atol=1e-15)
        np.testing.assert_array_equal(G, G_ref)
        assert not G.any()
    same = np.zeros((2, 3))
    phi, G = kernels.antipodal_angles(same, cases[0], ANTIPODAL.chain(2), True)
    np.testing.assert_array_equal(phi, [np.pi / 2, np.pi / 2])
    np.testing.assert_array_equal(phi, ANTIPODAL.angles_and_gradients(same, cases[0])[0])
    assert not G.any()


def test_a_nan_contact_reads_as_the_grasp_maths_read_it():
    c, n = _contacts(2)
    c[0, 1] = np.nan  # d is NaN: no direction, as for coincident contacts (π/2)
    phi, G = kernels.antipodal_angles(c, n, ANTIPODAL.chain(2), True)
    np.testing.assert_array_equal(phi, ANTIPODAL.angles(c, n))
    np.testing.assert_array_equal(phi, [np.pi / 2, np.pi / 2])
    assert not G.any()


@pytest.mark.parametrize("m, function", FUNCTIONS)
@pytest.mark.parametrize("cross_finger", [True, False])
def test_adjustment_velocities_are_eq_11_or_4_with_eq_14(m, function, cross_finger):
    mask = cross_finger_mask(function.groups, m)
    for _ in range(200):
        c, n = _contacts(m)
        G = function.angles_and_gradients(c, n)[1]
        speed, normal_speed = RNG.uniform(0, 0.01), RNG.uniform(-0.01, 0.01)
        normal_speed = normal_speed + RNG.uniform(0, 0.01, m)  # one V_n per finger (force-regulated)
        v = kernels.adjustment_velocities(G, n, speed, normal_speed, mask if cross_finger else np.ones((m, m)))
        expected = with_normal_bias(cfgd_field(G, n, speed, mask) if cross_finger else pgd_field(G, n, speed), n,
                                    normal_speed)
        np.testing.assert_allclose(v, expected, rtol=1e-12, atol=1e-15)
        # In the tangent planes but for the normal term: ẋ_i · n_i = −V_n,i.
        np.testing.assert_allclose(np.vecdot(v, n), -normal_speed, atol=1e-15)


def test_joint_box_is_the_clipped_horizon_bound():
    n = 15
    q_min, q_max = -RNG.uniform(0.5, 3, n), RNG.uniform(0.5, 3, n)
    q_max[0] = np.inf  # an unlimited joint keeps its velocity box
    limits, v = np.stack([q_min, q_max]), RNG.uniform(0.5, 2, n)
    out = np.empty((2, n))
    for _ in range(100):
        q = RNG.uniform(-3.5, 3.5, n)  # some joints past a limit: the fastest allowed return
        horizon = RNG.uniform(0.05, 1.0)
        kernels.joint_box(limits, q, horizon, v, out)
        np.testing.assert_allclose(out, np.clip((limits - q) / horizon, -v, v), rtol=1e-15, atol=0)
    assert out[1, 0] == v[0]
    q[3] = np.nan
    kernels.joint_box(limits, q, 0.1, v, out)
    assert np.isnan(out[:, 3]).all() and np.isfinite(np.delete(out, 3, axis=1)).all()


def test_the_step_reads_a_huge_contact_point_as_its_direction_and_faults_on_an_infinite_one(robot, collision):
    """On a robot the tactile message's finite points pass its checks, whatever their size: a point
    1e200 m out must read as the same contact as one on the tip, never as a zero normal."""
    from reflexviz.control.controller import ReflexController
    from reflexviz.control.requests import Grasp
    from reflexviz.control.signals import Observation, TactileReading

    def step(point):
        controller = ReflexController(robot, collision)
        tactile = tuple(TactileReading(0.0, 1.0, np.asarray(p, dtype=float), 1.0) for p in (point, [0.0, 0.0, 0.01]))
        return controller.step(Observation(0.0, robot.spec.home.copy(), np.zeros(robot.nv), tactile), [Grasp()])[1]

    d = np.array([0.0, 0.6, 0.8]) * 0.01
    near, far = step(d), step(1e202 * d)
    np.testing.assert_allclose(far.contacts, near.contacts, atol=1e-15)
    np.testing.assert_allclose(far.angles, near.angles, atol=1e-12)
    assert np.all(far.angles > 0.1)  # this pose's grasp is far from antipodal: no false stable
    with pytest.raises(ValueError, match="non-finite normal"):
        step([np.inf, 0.0, 0.0])  # the loop faults on it, with this reason
