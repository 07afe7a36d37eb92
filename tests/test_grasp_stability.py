import numpy as np
import pytest

from reflexviz.grasp import stability_angles, stability_gradients, stability_value


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def test_antipodal_grasp_has_zero_f():
    c = np.array([[0.0, 0.03, 0.0], [0.0, -0.03, 0.0]])
    n = np.array([[0.0, -1.0, 0.0], [0.0, 1.0, 0.0]])  # tips' outward normals face each other
    assert stability_value(c, n) == pytest.approx(0.0, abs=1e-15)


def test_known_angles_and_sign_convention():
    c = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    n = _unit([[1.0, 1.0, 0.0], [0.0, 1.0, 0.0]])
    phi = stability_angles(c, n)
    np.testing.assert_allclose(phi, [np.pi / 4, np.pi / 2])
    # A normal pointing away from the other contact is the worst case, φ = π.
    assert stability_angles(c, [[-1.0, 0, 0], [-1.0, 0, 0]])[0] == pytest.approx(np.pi)


def test_gradients_match_finite_differences():
    rng = np.random.default_rng(3)
    for _ in range(50):
        _assert_gradients_match_finite_differences(rng.normal(size=(2, 3)), _unit(rng.normal(size=(2, 3))))


def test_gradients_for_three_fingers_match_finite_differences():
    rng = np.random.default_rng(4)
    _assert_gradients_match_finite_differences(rng.normal(size=(3, 3)), _unit(rng.normal(size=(3, 3))))


def _assert_gradients_match_finite_differences(c: np.ndarray, n: np.ndarray, h: float = 1e-6) -> None:
    m = c.shape[0]
    g = stability_gradients(c, n)  # g[j, i] = ∇_{c_i} φ_j
    assert g.shape == (m, m, 3)
    for i in range(m):
        for k in range(3):
            dc = np.zeros((m, 3))
            dc[i, k] = h
            fd = (stability_angles(c + dc, n) - stability_angles(c - dc, n)) / (2 * h)
            np.testing.assert_allclose(g[:, i, k], fd, atol=1e-6)


def test_ends_of_arccos_and_coincident_contacts_give_no_nan():
    c = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    for n, phi in (([[1.0, 0, 0], [-1.0, 0, 0]], 0.0), ([[-1.0, 0, 0], [1.0, 0, 0]], np.pi)):
        np.testing.assert_allclose(stability_angles(c, n), [phi, phi], atol=1e-12)
        np.testing.assert_array_equal(stability_gradients(c, n), 0.0)
    same = np.zeros((2, 3))
    n = [[1.0, 0, 0], [-1.0, 0, 0]]
    np.testing.assert_allclose(stability_angles(same, n), [np.pi / 2, np.pi / 2])
    np.testing.assert_array_equal(stability_gradients(same, n), 0.0)


def test_batched_inputs():
    rng = np.random.default_rng(0)
    c = rng.normal(size=(5, 4, 2, 3))
    n = _unit(rng.normal(size=(5, 4, 2, 3)))
    phi = stability_angles(c, n)
    assert phi.shape == (5, 4, 2)
    np.testing.assert_allclose(phi[2, 1], stability_angles(c[2, 1], n[2, 1]))


@pytest.mark.parametrize(
    "c, n, match",
    [
        (np.zeros((2, 2)), np.zeros((2, 2)), "shape"),
        (np.zeros((1, 3)), [[1.0, 0, 0]], "at least two"),
        ([[np.nan, 0, 0], [1, 0, 0]], [[1.0, 0, 0], [1, 0, 0]], "NaN"),
        ([[0.0, 0, 0], [1, 0, 0]], [[2.0, 0, 0], [1, 0, 0]], "unit"),
        ([[0.0, 0, 0], [1, 0, 0]], [[0.0, 0, 0], [1, 0, 0]], "unit"),
        (np.zeros((2, 3)), np.ones((3, 3)) / np.sqrt(3), "same shape"),
    ],
)
def test_bad_input_raises_value_error(c, n, match):
    with pytest.raises(ValueError, match=match):
        stability_angles(c, n)
