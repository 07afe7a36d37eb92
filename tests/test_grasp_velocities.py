import numpy as np
import pytest

from reflexviz.grasp import (
    cfgd_velocities,
    closing_velocities,
    force_regulated_normal_speeds,
    pgd_velocities,
    stability_angles,
    stability_gradients,
    stability_value,
    with_normal_bias,
)


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@pytest.fixture
def random_grasps():
    rng = np.random.default_rng(7)
    return rng.normal(size=(200, 2, 3)), _unit(rng.normal(size=(200, 2, 3)))


@pytest.mark.parametrize("field", [pgd_velocities, cfgd_velocities])
def test_adjustment_lies_in_tangent_planes(field, random_grasps):
    c, n = random_grasps
    v = field(c, n, 0.3)
    np.testing.assert_allclose(np.sum(v * n, axis=-1), 0.0, atol=1e-12)
    biased = with_normal_bias(v, n, 0.002)
    np.testing.assert_allclose(np.sum(biased * n, axis=-1), -0.002, atol=1e-12)


def test_cfgd_descends_the_other_fingers_angle(random_grasps):
    c, n = random_grasps
    g = stability_gradients(c, n)  # g[..., j, i] = ∇_{c_i} φ_j
    v = cfgd_velocities(c, n, 2.0)
    for i, j in ((0, 1), (1, 0)):
        grad = g[:, j, i]
        expected = -2.0 * (grad - np.sum(grad * n[:, i], axis=-1, keepdims=True) * n[:, i])
        np.testing.assert_allclose(v[:, i], expected, atol=1e-12)


def test_a_small_step_along_the_fields_lowers_the_angles(random_grasps):
    # Finite differences, apart from the gradients' code: PGD lowers f, and CFGD's step of
    # finger i alone lowers the other finger's angle φ_j.
    c, n = random_grasps
    eps = 1e-6
    v = pgd_velocities(c, n, 1.0)
    moving = np.linalg.norm(v, axis=(-1, -2)) > 1e-3
    lower = stability_value(c + eps * v, n) - stability_value(c, n)
    assert moving.sum() > 150 and np.all(lower[moving] < 0)
    v = cfgd_velocities(c, n, 1.0)
    for i, j in ((0, 1), (1, 0)):
        step = np.zeros_like(c)
        step[:, i] = eps * v[:, i]
        moving = np.linalg.norm(v[:, i], axis=-1) > 1e-3
        lower = stability_angles(c + step, n)[:, j] - stability_angles(c, n)[:, j]
        assert moving.sum() > 150 and np.all(lower[moving] < 0)


def test_pgd_descends_f(random_grasps):
    c, n = random_grasps
    g = stability_gradients(c, n).sum(axis=-3)
    v = pgd_velocities(c, n, 1.0)
    # A descent direction: the projected step never increases f to first order.
    assert np.all(np.sum(v * g, axis=(-1, -2)) <= 1e-12)


def test_pgd_cancels_where_the_paper_says_it_is_trapped():
    # A horizontal chord of a circle below its centre: both inward normals tilt upward,
    # ∇_{c_i}φ₁ = −∇_{c_i}φ₂ ≠ 0, so PGD stands still while CFGD lifts both fingers.
    a = np.deg2rad(30)
    c = np.array([[-np.cos(a), -np.sin(a), 0.0], [np.cos(a), -np.sin(a), 0.0]])
    n = -c
    np.testing.assert_allclose(pgd_velocities(c, n, 1.0), 0.0, atol=1e-12)
    v = cfgd_velocities(c, n, 1.0)
    assert v[0, 1] > 0.1 and v[1, 1] > 0.1


@pytest.mark.parametrize("field", [pgd_velocities, cfgd_velocities])
def test_zero_at_an_antipodal_grasp(field):
    c = np.array([[0.0, 0.03, 0.0], [0.0, -0.03, 0.0]])
    n = np.array([[0.0, -1.0, 0.0], [0.0, 1.0, 0.0]])
    np.testing.assert_array_equal(field(c, n, 1.0), 0.0)


def test_symmetric_right_angle_case_makes_no_progress():
    # φ₁ = φ₂ = π/2 (f = π): CFGD's failure case of Fig. 6.
    # Each ∇_{c_i}φ_j lies along the normals, so both fields are zero (not NaN): no progress.
    c = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    n = np.array([[0.0, 1.0, 0.0], [0.0, 1.0, 0.0]])
    np.testing.assert_allclose(stability_angles(c, n), [np.pi / 2, np.pi / 2])
    for field in (pgd_velocities, cfgd_velocities):
        np.testing.assert_allclose(field(c, n, 1.0), 0.0, atol=1e-12)


def test_closing_toward_centroid_then_along_retained_normals():
    x = np.array([[0.0, 0.05, 0.0], [0.0, -0.05, 0.0]])
    v = closing_velocities(x, 0.02)
    np.testing.assert_allclose(v, [[0, -0.02, 0], [0, 0.02, 0]])
    retained = np.array([[np.nan] * 3, _unit([1.0, -1.0, 0.0])])
    v = closing_velocities(x, 0.02, retained)
    np.testing.assert_allclose(v[0], [0, -0.02, 0])
    np.testing.assert_allclose(v[1], 0.02 * _unit([1.0, -1.0, 0.0]))
    np.testing.assert_array_equal(closing_velocities(np.zeros((2, 3)), 0.02), 0.0)


def test_bad_speed_and_shapes():
    c = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    n = np.array([[1.0, 0, 0], [0.0, 1, 0]])
    with pytest.raises(ValueError, match="speed"):
        cfgd_velocities(c, n, float("nan"))
    with pytest.raises(ValueError, match="retained_normals"):
        closing_velocities(c, 0.01, np.zeros((3, 3)))
    with pytest.raises(ValueError, match="same shape"):
        with_normal_bias(np.zeros((2, 3)), np.zeros((3, 3)), 0.1)


def test_the_force_regulated_normal_term_eases_off_in_proportion_to_the_squeeze_above_its_force():
    force = np.array([0.5, 2.0, 6.0, np.nan])  # below, at and above F_a = 2 N; a reading with no force
    vn = force_regulated_normal_speeds(force, 0.002, 0.005, 2.0)
    np.testing.assert_allclose(vn, [0.002, 0.002, 0.002 + 0.005 * 4.0, 0.002])
    np.testing.assert_array_equal(force_regulated_normal_speeds(force, 0.002, 0.0, 2.0), 0.002)  # eq. 14 alone
    n = _unit(np.random.default_rng(3).normal(size=(4, 3)))
    biased = with_normal_bias(np.zeros((4, 3)), n, vn)  # a V_n per finger, along its own normal
    np.testing.assert_allclose(np.sum(biased * n, axis=-1), -vn, atol=1e-15)
    with pytest.raises(ValueError, match="one per finger"):
        with_normal_bias(np.zeros((4, 3)), n, vn[:3])
    with pytest.raises(ValueError, match="gain must be finite"):
        force_regulated_normal_speeds(force, 0.002, np.nan, 2.0)


def _cfgd_on_ellipsoid(axes, heights, steps=300, speed=1e-5):
    """Two contacts on an ellipsoid's y–z cross-section (one at +y, one at −y, at the given
    heights as fractions of the z semi-axis) moved by the CFGD field (eq. 11) and put back on
    the surface after every step, as the Table I runs do (radially here: the shape is known)."""
    ax = np.asarray(axes, dtype=float)

    def on_surface(p):
        return p / np.sqrt(np.sum((p / ax) ** 2))

    def inward(p):
        g = p / ax**2
        return -g / np.linalg.norm(g)

    c = [on_surface(np.array([0.0, s * ax[1], h * ax[2]])) for s, h in zip((1, -1), heights)]
    for _ in range(steps):
        C = np.array(c)
        v = cfgd_velocities(C, np.array([inward(p) for p in c]), speed)
        c = [on_surface(p + dv) for p, dv in zip(c, v)]
    return np.array(c)[:, 2] / ax[2]


def test_cfgd_leaves_the_grasp_across_an_ellipses_long_axis_for_the_short_one():
    """The study's ellipsoids are closed on along their longest semi-axis (y, 35 mm on the
    smallest; z 25 mm). There the antipodal pair at the equator is a saddle of eq. 11's flow:
    linearised, each contact heads for where the other's normal line meets the far side,
    z* = (1 − 2b²/c²) z_other, so the symmetric error (both high) decays at (2b²/c²)·k and the
    antisymmetric one (one high, one low) grows at (2b²/c² − 2)·k. From one tip 5 % of c high
    and the other 2 % low, the contacts go to the top and the bottom (the short axis, z = ±c),
    where a table stands; across the short axis (b < c) the same start comes back to the
    equator. Both tips high (the study's raised reach target) come down to the equator."""
    long_axis = _cfgd_on_ellipsoid((0.030, 0.035, 0.025), (0.05, -0.02))
    np.testing.assert_allclose(np.abs(long_axis), 1.0, atol=0.02)  # top and bottom
    assert long_axis[0] > 0 > long_axis[1]
    short_axis = _cfgd_on_ellipsoid((0.030, 0.025, 0.035), (0.05, -0.02))
    np.testing.assert_allclose(short_axis, 0.0, atol=0.01)
    both_high = _cfgd_on_ellipsoid((0.030, 0.035, 0.025), (0.45, 0.45))
    np.testing.assert_allclose(both_high, 0.0, atol=0.01)
