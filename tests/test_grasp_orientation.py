import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from reflexviz.grasp import orientation_velocities, sensing_angle_gradients, sensing_angles


def _random_case(rng, m=2):
    x = rng.normal(size=(m, 3))
    R = Rotation.random(m, random_state=rng.integers(1 << 30)).as_matrix()
    c = x + 0.01 * rng.normal(size=(m, 3))
    a = np.array([1.0, -1.0, 0.0]) / np.sqrt(2)
    return x, R, c, a


def test_gradient_matches_rotation_finite_differences():
    rng = np.random.default_rng(11)
    for _ in range(30):
        x, R, c, a = _random_case(rng)
        g = sensing_angle_gradients(x, R, c, a)
        h = 1e-6
        for k in range(3):
            w = np.zeros(3)
            w[k] = h
            Rp = Rotation.from_rotvec(w).as_matrix() @ R
            Rm = Rotation.from_rotvec(-w).as_matrix() @ R
            fd = (sensing_angles(x, Rp, c, a) - sensing_angles(x, Rm, c, a)) / (2 * h)
            np.testing.assert_allclose(g[:, k], fd, atol=1e-6)


def test_equals_the_papers_vec_of_dtheta_dR_RT():
    # eq. 5: [∂θ/∂R Rᵀ]_vec, with ∂θ/∂R the Euclidean gradient over the 9 entries of R.
    rng = np.random.default_rng(12)
    x, R, c, a = _random_case(rng, m=1)
    h = 1e-7
    G = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            d = np.zeros((1, 3, 3))
            d[0, i, j] = h
            G[i, j] = (sensing_angles(x, R + d, c, a) - sensing_angles(x, R - d, c, a))[0] / (2 * h)
    M = G @ R[0].T
    skew = 0.5 * (M - M.T)
    vec = np.array([skew[2, 1], skew[0, 2], skew[1, 0]])
    np.testing.assert_allclose(sensing_angle_gradients(x, R, c, a)[0], 2 * vec, atol=1e-6)


def test_velocity_is_zero_inside_cap_and_has_speed_w_outside():
    rng = np.random.default_rng(13)
    x, R, c, a = _random_case(rng)
    theta = sensing_angles(x, R, c, a)
    w = orientation_velocities(x, R, c, a, speed=1.5, delta=float(np.mean(theta)))
    inside = theta <= np.mean(theta)
    np.testing.assert_array_equal(w[inside], 0.0)
    np.testing.assert_allclose(np.linalg.norm(w[~inside], axis=-1), 1.5)
    # Rotating along ω reduces θ.
    step = Rotation.from_rotvec(1e-4 * w).as_matrix() @ R
    assert np.all(sensing_angles(x, step, c, a)[~inside] < theta[~inside])


def test_opposite_contact_still_has_a_direction():
    x = np.zeros((1, 3))
    R = np.eye(3)[None]
    c = np.array([[-0.01, 0.0, 0.0]])  # θ = π for a = +x
    w = orientation_velocities(x, R, c, [1.0, 0, 0], speed=1.0, delta=0.5)
    assert np.linalg.norm(w) == pytest.approx(1.0)
    assert abs(w[0] @ [1.0, 0, 0]) < 1e-12


def test_bad_rotations_raise():
    with pytest.raises(ValueError, match="rotations"):
        sensing_angles(np.zeros((2, 3)), np.eye(3), np.ones((2, 3)), [1.0, 0, 0])
    with pytest.raises(ValueError, match="reference direction"):
        sensing_angles(np.zeros((1, 3)), np.eye(3)[None], np.ones((1, 3)), [0.0, 0, 0])
