"""m fingers: the stability function of two sides of a hand (AntipodalStability with groups),
its reduction to eq. 10 for two fingers, its gradients, and its Table I-style convergence."""

import numpy as np
import pytest

from reflexviz.grasp import ANTIPODAL, AntipodalStability, cfgd_velocities, pgd_velocities, stability_angles
from reflexviz.grasp.stability import cross_finger_mask, opposition
from reflexviz.studies.table1 import convergence_table

RNG = np.random.default_rng(26)


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def test_two_sides_of_one_finger_each_are_eq_10_bit_for_bit():
    np.testing.assert_array_equal(opposition((0, 1)), [[-1.0, 1.0], [1.0, -1.0]])
    np.testing.assert_array_equal(cross_finger_mask((0, 1), 2), 1.0 - np.eye(2))
    two = AntipodalStability((0, 1))
    for _ in range(200):
        c, n = RNG.normal(size=(2, 3)) * 0.05, _unit(RNG.normal(size=(2, 3)))
        for a, b in zip(two.angles_and_gradients(c, n), ANTIPODAL.angles_and_gradients(c, n)):
            np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(cfgd_velocities(c, n, 0.01, two), cfgd_velocities(c, n, 0.01))


def test_two_tips_against_one_on_a_flat_face_score_zero():
    # A box 50 mm across y: the pair on the face y = 0 (their normals point into the box, +y),
    # 20 mm apart, the third tip on the face y = 0.05 facing the pair's midpoint.
    c = np.array([[-0.01, 0.0, 0.05], [0.01, 0.0, 0.05], [0.0, 0.05, 0.05]])
    n = np.array([[0.0, 1.0, 0.0], [0.0, 1.0, 0.0], [0.0, -1.0, 0.0]])
    sides = AntipodalStability((0, 0, 1))
    np.testing.assert_allclose(stability_angles(c, n, sides), 0.0, atol=1e-15)
    for method in (cfgd_velocities, pgd_velocities):  # at the minimum: nothing moves
        np.testing.assert_allclose(method(c, n, 0.01, sides), 0.0, atol=1e-15)
    # Each finger against the centroid of the other two: the pair can never score zero (the 23°).
    assert stability_angles(c, n, ANTIPODAL)[:2].min() > np.radians(10)
    # The third tip off the midpoint: the field brings it back, the pair moves the other way.
    c[2, 0] = 0.01
    assert stability_angles(c, n, sides).mean() > 0
    v = cfgd_velocities(c, n, 0.01, sides)
    assert v[2, 0] < 0 and v[0, 0] > 0 and v[1, 0] > 0 and np.allclose(v[0], v[1])


def test_a_pair_straddling_the_line_on_a_curved_face_scores_zero():
    # A cylinder of radius 30 mm: the pair at ±20° about the axis-facing point, the third opposite.
    a = np.radians(20.0)
    c = 0.03 * np.array([[-np.sin(a), -np.cos(a), 0.0], [np.sin(a), -np.cos(a), 0.0], [0.0, 1.0, 0.0]])
    n = -c / 0.03  # into the cylinder
    np.testing.assert_allclose(stability_angles(c, n, AntipodalStability((0, 0, 1))), 0.0, atol=1e-15)


@pytest.mark.parametrize("groups", [(0, 0, 1), (0, 1, 1), (0, 1, 0, 1), (1, 1, 0, 0, 0)])
def test_analytic_gradients_match_finite_differences(groups):
    function = AntipodalStability(groups)
    m, h = len(groups), 1e-7
    for _ in range(30):
        c, n = RNG.normal(size=(m, 3)) * 0.05, _unit(RNG.normal(size=(m, 3)))
        phi, G = function.angles_and_gradients(c, n)
        np.testing.assert_allclose(phi, function.angles(c, n), atol=1e-15)
        for i in range(m):
            for k in range(3):
                dc = np.zeros_like(c)
                dc[i, k] = h
                fd = (function.angles(c + dc, n) - function.angles(c - dc, n)) / (2 * h)
                np.testing.assert_allclose(G[:, i, k], fd, rtol=1e-5, atol=1e-5)


def test_bad_groups_are_refused():
    for bad in ((0, 0, 0), (0, 2, 1), (1,)):
        with pytest.raises(ValueError, match="finger groups must be 0 or 1"):
            AntipodalStability(bad)
    with pytest.raises(ValueError, match="3 finger groups, the contacts are 2"):
        AntipodalStability((0, 0, 1)).angles(np.zeros((2, 3)), np.eye(3)[:2])


@pytest.mark.slow
def test_three_fingers_converge_under_the_cross_finger_field_as_two_do():
    """Table I's descent for two against one (40 trials a shape; 100 in the README)."""
    result = convergence_table(40, seed=0, groups=(0, 0, 1))
    rates = result["convergence"]
    for shape in ("ellipsoid", "superquadric", "torus"):
        assert rates["cfgd"][shape] >= 0.9 and rates["cfgd"][shape] > rates["pgd"][shape] + 0.4, (shape, rates)


def test_three_tips_closing_on_the_sides_midpoint_arrive_together():
    from reflexviz.grasp import closing_field

    # Two against one, 120 mm apart along y, the pair 40 mm apart along x.
    x = np.array([[-0.02, -0.06, 0.1], [0.02, -0.06, 0.1], [0.0, 0.06, 0.1]])
    weights = 0.5 / np.array([2, 2, 1])
    centre = weights @ x  # the midpoint between the pair's centroid and the one: y = 0
    np.testing.assert_allclose(centre, [0.0, 0.0, 0.1], atol=1e-15)
    v = closing_field(x, 0.03, None, centre)
    assert np.linalg.norm(v, axis=1).max() == pytest.approx(0.03)
    # Every tip reaches the centre at the same time, so both sides close on y at one speed.
    times = np.linalg.norm(centre - x, axis=1) / np.linalg.norm(v, axis=1)
    np.testing.assert_allclose(times, times[0], rtol=1e-12)
    np.testing.assert_allclose(np.abs(v[:, 1]), abs(v[2, 1]), rtol=1e-12)
    # The tips' centroid, which a reach centred on the object: 20 mm toward the pair, which touched first.
    assert x.mean(axis=0)[1] == pytest.approx(-0.02)
