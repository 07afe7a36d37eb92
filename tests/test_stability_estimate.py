"""The stability decision through the sensor's noise (reflexviz.grasp.estimate): with a known
noise model, the average's noise estimate, its variance and the bound on f hold, and so do the
de-biased estimate's."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from reflexviz.grasp import AntipodalStability, stability_angles
from reflexviz.grasp.estimate import AngleAverage, deviations, student_t
from reflexviz.grasp.stability import opposition

RADIUS = 0.01
CENTRES = np.array([[0.0, -0.03, 0.0], [0.0, 0.03, 0.0]])  # two tips 6 cm apart, frames aligned with the world
TRUE = np.array([[0.12, 1.0, 0.05], [0.05, -1.0, -0.08]])
TRUE /= np.linalg.norm(TRUE, axis=1, keepdims=True)  # contact directions, about 7° and 5° off the chord
PERIOD, TAU, SIGMA = 0.005, 0.05, 0.05  # 200 Hz; 50 ms; 0.5 mm of point noise on a 10 mm tip
HIGH = 0.25  # 2.5 mm on a 10 mm tip: 14° on each contact direction
TWO = opposition((0, 1))


def noisy(rng: np.random.Generator, d: np.ndarray, sigma: float = SIGMA) -> np.ndarray:
    """The sensor's model: Gaussian noise on the point, projected back onto the tip sphere."""
    p = d + sigma * rng.standard_normal(d.shape)
    return p / np.linalg.norm(p, axis=1, keepdims=True)


def angles(d: np.ndarray) -> np.ndarray:
    """φ_j (eq. 10) of contacts in directions ``d`` from the tip centres."""
    return stability_angles(CENTRES + RADIUS * d, d)


def averaged(rng: np.random.Generator, samples: int, truth: np.ndarray = TRUE) -> AngleAverage:
    avg = AngleAverage.empty(2)
    for k in range(samples):
        avg = avg.update(angles(noisy(rng, truth)), k * PERIOD, TAU)
    return avg


def test_the_noise_estimate_and_the_averages_variance_follow_the_sensor_model():
    """The noise estimate is one sample's variance of f; the average's spread over independent
    runs is w2 times it, w2 at its steady state α / (2 − α)."""
    rng = np.random.default_rng(0)
    f_samples = np.array([angles(noisy(rng, TRUE)).sum() for _ in range(2000)])
    runs = [averaged(rng, 60) for _ in range(200)]
    np.testing.assert_allclose(np.median([r.noise for r in runs]), np.var(f_samples), rtol=0.15)
    alpha = 1 - math.exp(-PERIOD / TAU)
    assert runs[0].w2 == pytest.approx(alpha / (2 - alpha), rel=1e-3)
    assert np.var([r.f for r in runs]) == pytest.approx(runs[0].w2 * np.var(f_samples), rel=0.25)


def test_the_bound_holds_at_its_confidence_where_one_sample_does_not():
    """f̄ + t σ_f̄ stays above the true f in at least the confidence asked for over independent
    runs, and above the samples' own mean — the noise reads each φ_j high, E|v + e| > |v| — in
    all but a little more than 1 − confidence (t assumes normal samples; f's are skewed, +0.2);
    one noisy sample's f, the paper's rule, lies below the true f in more than 5 % of the draws."""
    rng = np.random.default_rng(1)
    f_true = float(angles(TRUE).sum())
    f_mean = float(np.mean([angles(noisy(rng, TRUE)).sum() for _ in range(2000)]))
    runs = [averaged(rng, 40) for _ in range(400)]
    upper = np.array([r.f + r.bound(0.95) for r in runs])
    assert np.mean(f_true <= upper) >= 0.95 and np.mean(f_mean <= upper) >= 0.92, \
        (np.mean(f_true <= upper), np.mean(f_mean <= upper))
    raw = np.array([angles(noisy(rng, TRUE)).sum() for _ in range(400)])
    assert np.mean(raw < f_true) > 0.05


def test_a_falling_f_is_read_late_never_early():
    """While the adjustment descends f, the average lags above it: the bound passes the threshold
    after the true f does, not before (the contacts' average in the tip frame read low here)."""
    rng = np.random.default_rng(4)
    avg, early = AngleAverage.empty(2), 0
    for k in range(200):  # the contacts turn toward the chord: f falls from about 24° to 5°
        s = 1.0 - k / 250
        truth = np.array([[0.45 * s, 1.0, 0.05], [0.05, -1.0, -0.08 * s]])
        truth /= np.linalg.norm(truth, axis=1, keepdims=True)
        avg = avg.update(angles(noisy(rng, truth)), k * PERIOD, TAU)
        if avg.warm(k * PERIOD, TAU):
            early += avg.f + avg.bound(0.95) < angles(truth).sum()
    assert early <= 4, early


def test_a_loss_within_the_hold_keeps_the_average_and_a_longer_one_restarts_it():
    rng = np.random.default_rng(2)
    avg = averaged(rng, 20)
    lost = angles(noisy(rng, TRUE))
    lost[1] = np.nan
    t = 20 * PERIOD
    kept = avg.update(lost, t, TAU, hold=0.05)
    assert kept.count == avg.count and np.array_equal(kept.angles, avg.angles)
    assert kept.warm(t, TAU) == avg.warm(t, TAU)
    later = kept.update(lost, t + 0.06, TAU, hold=0.05)  # 60 ms without that finger
    assert later.count == 0 and np.isnan(later.angles).all() and not later.warm(t + 0.06, TAU)
    again = later.update(angles(TRUE), t + 0.065, TAU, hold=0.05)
    assert again.count == 1 and again.since == t + 0.065 and np.array_equal(again.angles, angles(TRUE))


def test_the_average_is_warm_after_one_window_of_contact():
    rng = np.random.default_rng(3)
    avg = AngleAverage.empty(2)
    for k in range(int(TAU / PERIOD) + 1):
        assert not avg.warm(k * PERIOD, TAU) or k * PERIOD >= TAU
        avg = avg.update(angles(noisy(rng, TRUE)), k * PERIOD, TAU)
    assert avg.warm(TAU, TAU)


@pytest.mark.parametrize("confidence", [0.9, 0.95, 0.99])
@pytest.mark.parametrize("dof", [5, 9, 19, 100])
def test_the_margins_quantile_is_students(confidence, dof):
    assert student_t(confidence, dof) == pytest.approx(stats.t.ppf(confidence, dof), rel=0.02)


def debiased(rng: np.random.Generator, samples: int, sigma: float, tau: float = TAU) -> AngleAverage:
    """An average fed with the deviation vectors, as the controller feeds it under ``debiased``."""
    avg = AngleAverage.empty(2)
    for k in range(samples):
        d = noisy(rng, TRUE, sigma)
        c = CENTRES + RADIUS * d
        avg = avg.update(stability_angles(c, d), k * PERIOD, tau, deviations=deviations(c, d, TWO))
    return avg


def test_the_deviation_vectors_norm_is_the_angle():
    """|u_j| = φ_j (eq. 10), for two fingers and for three on two sides (the mean normal of a side)."""
    rng = np.random.default_rng(5)
    for groups in ((0, 1), (0, 0, 1)):
        for _ in range(20):
            c = rng.normal(size=(len(groups), 3)) * 0.03
            n = rng.normal(size=(len(groups), 3))
            n /= np.linalg.norm(n, axis=1, keepdims=True)
            phi = AntipodalStability(groups).angles(c, n)
            np.testing.assert_allclose(np.linalg.norm(deviations(c, n, opposition(groups)), axis=1), phi, atol=1e-12)


@pytest.mark.parametrize("sigma, tau, samples, runs, tolerance", [(SIGMA, TAU, 40, 150, 0.5), (HIGH, 0.25, 200, 40, 1.0)])
def test_the_debiased_estimate_reads_the_true_f_where_the_mean_reads_high(sigma, tau, samples, runs, tolerance):
    """The average of φ_j reads f high (about 2° at 0.5 mm, three times over at 2.5 mm: 48° for
    16°); mean φ_j² − B_j is unbiased for φ_j², so over independent runs its mean gives each true
    φ_j, and at 0.5 mm the de-biased f̂ itself is within 0.5° of the truth (at 2.5 mm its square
    root reads low, E√q < √E q, which the bound, taken on q, does not). The bound f̂ + margin lies
    above the true f in at least 95 % of the runs, and under the plain average's bound in every
    one (a bound that lets a grasp lift)."""
    rng = np.random.default_rng(6)
    phi_true = angles(TRUE)
    f_true = float(phi_true.sum())
    done = [debiased(rng, samples, sigma, tau) for _ in range(runs)]
    estimates = [r.debiased(0.95) for r in done]
    plain = np.mean([r.f for r in done])
    squares = np.mean([r.squares.squares - r.squares.spread for r in done], axis=0)
    assert plain - f_true > math.radians(1.5)
    np.testing.assert_allclose(np.degrees(np.sqrt(squares)), np.degrees(phi_true), atol=tolerance)
    if sigma == SIGMA:
        assert abs(np.mean([phi.sum() for phi, _ in estimates]) - f_true) < math.radians(tolerance)
    upper = np.array([phi.sum() + margin for phi, margin in estimates])
    assert np.mean(f_true <= upper) >= 0.95 and (upper < np.array([r.f + r.bound(0.95) for r in done])).all()


def test_a_loss_restarts_the_debiased_averages_with_the_plain_ones():
    rng = np.random.default_rng(8)
    avg = debiased(rng, 20, SIGMA)
    assert avg.squares is not None and (avg.squares.spread > 0).all()
    lost = np.array([angles(TRUE)[0], np.nan])
    later = avg.update(lost, 20 * PERIOD + 0.06, TAU, hold=0.05)
    assert later.count == 0 and later.squares is None
    again = later.update(angles(TRUE), 20 * PERIOD + 0.065, TAU, deviations=deviations(CENTRES + RADIUS * TRUE, TRUE, TWO))
    assert again.squares is not None and (again.squares.spread == 0).all()
    with pytest.raises(ValueError, match="deviation vectors"):
        averaged(rng, 5).debiased(0.95)


def test_a_sample_held_for_a_second_tick_is_not_averaged_again():
    """A robot's tick that ran on the sample held (at 5 % loss, four ticks in ten on a loaded
    machine) reads it again at its old stamp: it leaves the average as it was, so the noise
    estimate is the sensor's, not lowered by the zero difference of a sample with itself."""
    rng = np.random.default_rng(3)
    held = plain = AngleAverage.empty(2)
    for k in range(80):
        sample = angles(noisy(rng, TRUE))
        plain = plain.update(sample, k * PERIOD, TAU)
        held = held.update(sample, k * PERIOD, TAU)
        if k % 2:  # the next tick finds no new sample: the same one, its stamp unchanged
            assert held.update(sample, k * PERIOD, TAU) is held
    assert held.count == plain.count == 80 and held.noise == plain.noise
    # Taken as new samples (the tick's own stamp), one difference in three would be zero: the
    # noise estimate about a third low (0.75× here), the margin √ of that.
    rng = np.random.default_rng(3)
    naive = AngleAverage.empty(2)
    t = 0.0
    for k in range(80):
        sample = angles(noisy(rng, TRUE))
        for _ in range(1 + k % 2):
            naive, t = naive.update(sample, t, TAU), t + PERIOD
    assert naive.noise < 0.85 * plain.noise
