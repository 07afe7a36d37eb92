"""The simulated servos' target update (compiled) against the numpy sequence it replaced."""

import numpy as np

from reflexviz.backends._servo import follow


def _numpy_follow(target, step, q, windup, q_min, q_max):
    target = target + step
    target = np.minimum(target, q + windup)
    target = np.maximum(target, q - windup)
    target = np.minimum(target, q_max)
    return np.maximum(target, q_min)


def test_follow_is_the_numpy_clamp_sequence_bit_for_bit_nan_and_disjoint_bounds_included():
    rng = np.random.default_rng(0)
    for _ in range(200):
        n = 15
        target, step, q = rng.normal(0, 1, n), rng.normal(0, 0.01, n), rng.normal(0, 1, n)
        windup = rng.uniform(0.0, 0.3, n)
        q_min = rng.uniform(-2.0, 0.5, n)
        q_max = q_min + rng.uniform(-0.2, 2.0, n)  # some empty ranges: the order of the clamps decides
        for a in (target, step, q):
            a[rng.random(n) < 0.05] = np.nan
        expected = _numpy_follow(target, step, q, windup, q_min, q_max)
        got = target.copy()
        follow(got, step, q, windup, q_min, q_max)
        np.testing.assert_array_equal(got, expected)


def test_follow_keeps_a_target_within_its_windup_of_the_joint_and_inside_the_limits():
    target, q = np.array([0.0, 0.0]), np.array([0.0, 1.0])
    follow(target, np.array([1.0, -0.01]), q, np.array([0.05, 0.25]), np.array([-1.0, -1.0]), np.array([1.0, 0.6]))
    np.testing.assert_allclose(target, [0.05, 0.6])  # ahead by its windup; pulled under q_max
