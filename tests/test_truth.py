"""The simulator's truth beside the sensed: where the tips really touch the object, the true φ_i,
and the episode measures built on them (issue 14)."""

import math
from dataclasses import replace

import numpy as np
import pytest

from reflexviz.config import ControllerParams, SensorParams
from reflexviz.grasp import ANTIPODAL
from reflexviz.log import read_log
from reflexviz.recording import Recording
from reflexviz.studies.episode import EpisodeConfig, Simulation, run_episode

CYLINDER = dict(object="cylinder:0.03x0.12", method="cfgd", offset=(0.015, 0.0, 0.0), seed=1)
BOX = dict(object="box:0.05x0.07x0.10", method="vanilla", yaw_deg=20)


@pytest.fixture(scope="module")
def episodes(tmp_path_factory):
    """name → (result, Recording): CFGD on an offset cylinder with the default (noisy, 1 N floor)
    and the ideal sensor, vanilla on a yawed box."""
    out, sim = tmp_path_factory.mktemp("truth"), Simulation.for_scene(None)
    runs = {"noisy": EpisodeConfig(**CYLINDER), "ideal": EpisodeConfig(**CYLINDER, sensor=SensorParams.ideal()),
            "vanilla": EpisodeConfig(**BOX)}
    done = {}
    for name, cfg in runs.items():
        cfg = replace(cfg, log=out / f"{name}.jsonl")
        done[name] = (run_episode(cfg, sim), Recording.load(cfg.log))
    return done


def _object_frame(rec: Recording, i: int, points: np.ndarray) -> np.ndarray:
    w, x, y, z = rec.object_quat[i]
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                  [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                  [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    return (points - rec.object_position[i]) @ R


def _surface_distance(kind: str, size: tuple[float, ...], p: np.ndarray) -> np.ndarray:
    """|signed distance| of object-frame points to the primitive's surface."""
    if kind == "box":
        q = np.abs(p) - np.array(size) / 2
        return np.abs(np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(axis=-1), 0))
    radius, height = size
    q = np.stack([np.hypot(p[..., 0], p[..., 1]) - radius, np.abs(p[..., 2]) - height / 2], axis=-1)
    return np.abs(np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(axis=-1), 0))


@pytest.mark.parametrize("name, kind, size", [("noisy", "cylinder", (0.03, 0.12)), ("vanilla", "box", (0.05, 0.07, 0.10))])
def test_the_true_contact_lies_on_the_object_surface(episodes, name, kind, size):
    _, rec = episodes[name]
    touching = np.isfinite(rec.true_contacts).all(axis=2)
    assert touching.all(axis=1).sum() > 100  # a grasp's worth of ticks with both tips on the object
    ticks, tips = np.nonzero(touching)
    local = np.array([_object_frame(rec, i, rec.true_contacts[i, k]) for i, k in zip(ticks, tips)])
    assert _surface_distance(kind, size, local).max() <= 1e-3
    # The true normal is the tip's outward normal there: from the tip's centre toward the contact.
    np.testing.assert_allclose(np.linalg.norm(rec.true_normals[touching], axis=1), 1.0)
    assert np.isnan(rec.true_contacts[~touching]).all() and np.isnan(rec.true_angles[~touching.all(axis=1)]).all()


def _sensed_and_true(rec: Recording) -> tuple[np.ndarray, np.ndarray]:
    """(contact distance m, normal angle deg) where a tip is both sensed and truly in contact."""
    both = np.isfinite(rec.contacts).all(axis=2) & np.isfinite(rec.true_contacts).all(axis=2)
    gap = np.linalg.norm(rec.contacts[both] - rec.true_contacts[both], axis=1)
    cos = np.clip(np.sum(rec.normals[both] * rec.true_normals[both], axis=1), -1.0, 1.0)
    return gap, np.degrees(np.arccos(cos))


def test_truth_and_sensed_agree_with_an_ideal_sensor_and_differ_with_noise(episodes):
    gap, turn = _sensed_and_true(episodes["ideal"][1])
    # The ideal sensor reports the tip sphere's point on the same radius: they differ by the
    # penetration, well inside the tip's contact patch (about 3 mm across on a 10 mm tip).
    assert gap.size > 500 and gap.max() < 1.5e-3 and turn.max() < 0.5
    noisy_gap, noisy_turn = _sensed_and_true(episodes["noisy"][1])
    assert np.median(noisy_turn) > 1.0 and noisy_turn.max() > 5.0 and np.median(noisy_gap) > np.median(gap)
    ideal = episodes["ideal"][0]
    assert abs(ideal.true_angle_at_lift_deg - ideal.mean_angle_at_lift_deg) < 0.5


def test_the_true_angle_at_lift_is_recomputed_from_the_logged_truth(episodes, tmp_path):
    result, rec = episodes["noisy"]
    _, ticks, _ = read_log(rec.path)
    lift = next(k for k, t in enumerate(ticks) if t["phase"] == "lifting")
    # The last tick at most 20 ms before the lift with both tips on the object (they bounce).
    on = next(k for k in range(lift, lift - 5, -1) if None not in ticks[k]["truth"]["angles"])
    truth = ticks[on]["truth"]
    phi = ANTIPODAL.angles(np.array(truth["contacts"]), np.array(truth["normals"]))
    np.testing.assert_allclose(phi, truth["angles"], rtol=1e-12)
    assert math.degrees(float(np.mean(phi))) == pytest.approx(result.true_angle_at_lift_deg, rel=1e-12)
    hold = [math.degrees(float(np.mean(t["truth"]["angles"]))) for t in ticks if t["phase"] == "holding"]
    assert np.median(hold) == pytest.approx(result.true_angle_hold_deg, rel=1e-12)


PAPERS_RULE = ControllerParams(stability_window_ms=0.0)


def test_the_sensed_angle_at_lift_is_biased_low_on_a_noisy_sensor_under_the_papers_rule():
    """The paper's rule lifts on the first sample whose sensed f passes the threshold, so on a
    noisy sensor the sample that passes is, more often than not, one that reads low: the truth at
    lift is worse. A statistical claim, checked over seeds (one episode's truth moves with any
    change of rounding: the contact dynamics are chaotic)."""
    sim = Simulation.for_scene(None)
    runs = [run_episode(EpisodeConfig(**dict(CYLINDER, seed=seed), controller=PAPERS_RULE), sim) for seed in range(1, 7)]
    sensed = np.array([r.mean_angle_at_lift_deg for r in runs])
    true = np.array([r.true_angle_at_lift_deg for r in runs])
    assert (sensed < 10.0).all()  # the threshold, on the sensed angle
    assert np.sum(true > sensed) >= 5 and np.median(true - sensed) > 1.0
    assert all(r.estimated_angle_at_lift_deg is None for r in runs)


def test_the_averaged_decision_lifts_under_the_threshold_where_the_papers_rule_lifts_above_it():
    """The same episodes with the stability decision on averaged contacts (the default): the true
    angle at lift is under the threshold in each, where the paper's rule left it above in most;
    the decision's own angle lies its margin under the threshold."""
    sim = Simulation.for_scene(None)
    paper = [run_episode(EpisodeConfig(**dict(CYLINDER, seed=seed), controller=PAPERS_RULE), sim) for seed in range(1, 5)]
    averaged = [run_episode(EpisodeConfig(**dict(CYLINDER, seed=seed)), sim) for seed in range(1, 5)]
    assert sum(r.true_angle_at_lift_deg > 10.0 for r in paper) >= 2
    assert all(r.held and r.true_angle_at_lift_deg < 10.0 for r in averaged), \
        [r.true_angle_at_lift_deg for r in averaged]
    assert all(r.estimated_angle_at_lift_deg < 10.0 for r in averaged)


def test_a_vanilla_episode_s_true_angle_equals_its_sensed_one_only_by_chance(episodes):
    result, rec = episodes["vanilla"]
    assert result.lifted and result.adjust_time_s == 0.0 and result.mode_switches == 0
    assert abs(result.true_angle_at_lift_deg - result.mean_angle_at_lift_deg) > 0.2
    both = np.isfinite(rec.angles).all(axis=1) & np.isfinite(rec.true_angles).all(axis=1)
    assert not np.allclose(rec.mean_angle_deg()[both], rec.true_mean_angle_deg()[both], atol=0.2)


def test_the_measures_agree_with_the_log(episodes):
    result, rec = episodes["noisy"]
    period = 1.0 / SensorParams().rate_hz
    phases = rec.phase
    lift = phases.index("lifting")
    both = np.isfinite(rec.contacts).all(axis=2).all(axis=1)
    contact = next(k for k in range(lift + 1) if both[k] and phases[k] in ("closing", "adjusting", "lifting"))
    assert result.time_to_stable_s == lift * period and result.adjust_time_s == (lift - contact) * period
    switches = sum(a != b for a, b in zip(phases[:lift], phases[1:lift]) if {a, b} == {"closing", "adjusting"})
    assert result.mode_switches == switches > 0
    adjusting = np.array([p == "adjusting" for p in phases[:lift]])
    assert result.max_theta_deg == pytest.approx(np.degrees(np.nanmax(rec.theta[:lift][adjusting])))
    shift = np.linalg.norm(rec.object_position[lift, :2] - rec.object_position[0, :2])
    assert result.object_shift_m == pytest.approx(shift) and shift > 0.002  # the paper's pushing


def test_the_truth_s_float_angles_are_the_antipodal_stability_angles():
    from reflexviz.backends.truth import stability_angles

    rng = np.random.default_rng(0)
    for m in (2, 3, 2, 3) * 25:
        c = rng.normal(size=(m, 3)) * 0.03
        n = rng.normal(size=(m, 3))
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        np.testing.assert_allclose(stability_angles(c.tolist(), n.tolist()), ANTIPODAL.angles(c, n), atol=1e-12)
    same = [[0.1, 0.0, 0.0]] * 2
    assert stability_angles(same, [[1.0, 0.0, 0.0]] * 2) == [math.pi / 2] * 2  # coincident contacts


@pytest.mark.slow
def test_the_debiased_decision_lifts_under_the_threshold_at_a_noise_where_the_average_never_lifts():
    """2.5 mm of noise on a 10 mm tip (14° on each direction): the average of φ_j reads the grasp
    far above the threshold and never lifts within the grasp time; the de-biased estimate, over a
    250 ms window, lifts, and the true angle at lift is under the threshold (the study's first
    box of the smallest size, seed 0). Without the force term of the normal speed: at this noise it
    moves the tips along normals as noisy as the contacts (README, "Grasp adjustment on small
    ellipsoids"), and this box lifted at 11.1° true with it."""
    from reflexviz.studies.study import run_trial, trials

    noisy = SensorParams(noise_m=0.0025)
    window = ControllerParams(stability_window_ms=250.0, normal_force_gain=0.0)
    mean, = trials(1, 0, shapes=["box"], methods=["cfgd"], sizes=[0], controller=window, sensor=noisy)
    fair = replace(mean, controller=replace(window, stability_estimate="debiased"))
    plain, debiased = run_trial(mean), run_trial(fair)
    assert plain["outcome"] == "not_stable" and not plain["lifted"]
    assert debiased["held"] and debiased["true_angle_at_lift_deg"] < 10.0, debiased
