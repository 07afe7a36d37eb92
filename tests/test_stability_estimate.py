"""The stability decision through the sensor's noise (reflexviz.grasp.estimate): with a known
noise model, the average's noise estimate, its variance and the bound on f hold."""

from __future__ import annotations

import math

import numpy as np
import pytest

from reflexviz.grasp import stability_angles, stability_gradients
from reflexviz.grasp.estimate import ContactAverage, confidence_z, stability_bound

RADIUS = 0.01
CENTRES = np.array([[0.0, -0.03, 0.0], [0.0, 0.03, 0.0]])  # two tips 6 cm apart, frames aligned with the world
TRUE = np.array([[0.12, 1.0, 0.05], [0.05, -1.0, -0.08]])
TRUE /= np.linalg.norm(TRUE, axis=1, keepdims=True)  # contact directions, about 7° and 5° off the chord
PERIOD, TAU, SIGMA = 0.005, 0.05, 0.05  # 200 Hz; 50 ms; 0.5 mm of point noise on a 10 mm tip


def noisy(rng: np.random.Generator, d: np.ndarray) -> np.ndarray:
    """The sensor's model: Gaussian noise on the point, projected back onto the tip sphere."""
    p = d + SIGMA * rng.standard_normal(d.shape)
    return p / np.linalg.norm(p, axis=1, keepdims=True)


def contacts(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return CENTRES + RADIUS * d, d


def f_of(d: np.ndarray) -> float:
    return float(stability_angles(*contacts(d)).sum())


def averaged(rng: np.random.Generator, samples: int) -> ContactAverage:
    avg = ContactAverage.empty(2)
    for k in range(samples):
        avg = avg.update(noisy(rng, TRUE), k * PERIOD, TAU)
    return avg


def test_the_noise_estimate_and_the_averages_variance_follow_the_sensor_model():
    rng = np.random.default_rng(0)
    runs = [averaged(rng, 100) for _ in range(200)]
    noise = np.array([r.noise for r in runs])
    np.testing.assert_allclose(np.median(noise, axis=0), SIGMA ** 2, rtol=0.12)  # per axis, rad²
    alpha = 1 - math.exp(-PERIOD / TAU)
    np.testing.assert_allclose(runs[0].w2, alpha / (2 - alpha), rtol=1e-3)  # the steady state
    spread = np.array([r.direction for r in runs]) - TRUE  # (runs, m, 3)
    per_axis = np.mean(np.sum(spread ** 2, axis=2), axis=0) / 2  # two tangent axes
    np.testing.assert_allclose(per_axis, runs[0].w2 * SIGMA ** 2, rtol=0.2)


def test_the_bound_holds_at_its_confidence_where_one_sample_does_not():
    """f̂ + z σ_f stays above the true f in at least the confidence asked for, over independent
    runs; the paper's rule, one noisy sample's f, spreads over several σ_f: more than 5 % of the
    samples lie below f − z σ_f, where the bound lies in under 5 % of the runs."""
    rng = np.random.default_rng(1)
    f_true = f_of(TRUE)
    z = confidence_z(0.95)
    held, spreads, estimates = 0, [], []
    for _ in range(300):
        avg = averaged(rng, 40)
        c, n = contacts(avg.direction)
        f_hat = float(stability_angles(c, n).sum())
        sigma = stability_bound(stability_gradients(c, n), n, avg, np.full(2, RADIUS))
        held += f_true <= f_hat + z * sigma
        spreads.append(sigma)
        estimates.append(f_hat)
    assert held / 300 >= 0.95, held
    sigma = float(np.median(spreads))
    assert np.std(estimates) <= sigma <= 3 * np.std(estimates), (np.std(estimates), sigma)  # cautious, not wild
    raw = np.array([f_of(noisy(rng, TRUE)) for _ in range(300)])
    assert np.std(raw) > 2 * sigma and np.mean(raw < f_true - z * sigma) > 0.05


def test_a_loss_within_the_hold_keeps_the_average_and_a_longer_one_restarts_it():
    rng = np.random.default_rng(2)
    avg = averaged(rng, 20)
    lost = noisy(rng, TRUE)
    lost[1] = np.nan
    t = 20 * PERIOD
    kept = avg.update(lost, t, TAU, hold=0.05)
    assert kept.count[1] == avg.count[1] and np.array_equal(kept.direction[1], avg.direction[1])
    assert kept.warm(t, TAU) == avg.warm(t, TAU)
    later = kept.update(lost, t + 0.06, TAU, hold=0.05)  # 60 ms without that finger
    assert later.count[1] == 0 and np.isnan(later.direction[1]).all() and not later.warm(t + 0.06, TAU)
    assert later.count[0] == avg.count[0] + 2


def test_the_average_is_warm_after_one_window_of_contact():
    rng = np.random.default_rng(3)
    avg = ContactAverage.empty(2)
    for k in range(int(TAU / PERIOD) + 1):
        assert not avg.warm(k * PERIOD, TAU) or k * PERIOD >= TAU
        avg = avg.update(noisy(rng, TRUE), k * PERIOD, TAU)
    assert avg.warm(TAU, TAU)


@pytest.mark.parametrize("confidence, z", [(0.5, 0.0), (0.95, 1.6449), (0.99, 2.3263)])
def test_the_confidence_is_a_normal_quantile(confidence, z):
    assert confidence_z(confidence) == pytest.approx(z, abs=1e-4)
