"""The sensing-cap rotation (eq. 5) end to end: α_i gates ω_{i,des} into the QP (eq. 12) only while
θ_i > δ, and the rotation brings a contact that strayed beyond δ back inside it."""

import numpy as np
import pytest

from reflexviz.config import ControllerParams
from reflexviz.control.controller import ReflexController
from reflexviz.control.requests import Grasp
from reflexviz.control.signals import Observation, TactileReading
from reflexviz.grasp import Phase
from reflexviz.studies.episode import EpisodeConfig, Simulation, run_episode

PERIOD = 0.005


def _direction_at(a: np.ndarray, theta: float) -> np.ndarray:
    """A unit tip-frame direction at θ from the reference direction ``a`` (turned about the tip's z)."""
    a = a / np.linalg.norm(a)
    c, s = np.cos(theta), np.sin(theta)
    return np.array([c * a[0] - s * a[1], s * a[0] + c * a[1], a[2]])


def _reading(kin, robot, contacts: np.ndarray, stamp: float) -> tuple[TactileReading, ...]:
    """What an ideal sensor reports for world contacts fixed on a still object."""
    out = []
    for i in range(robot.num_fingers):
        local = kin.R[i].T @ (contacts[i] - kin.x[i])
        out.append(TactileReading(stamp, 1.0, robot.tip_radii[i] * local / np.linalg.norm(local), 3.0))
    return tuple(out)


def _rotate_towards_the_cap(robot, collision, rotation_speed: float, ticks: int = 120):
    """Adjusting with V_a = 0 on two contacts fixed in the world, tip 1 at θ = 60°, tip 2 at 20°
    (δ = 45°): the tip centres are held, so only eq. 5 can move a contact over its tip.
    Returns θ per tick (deg) and the ω_des per tick."""
    params = ControllerParams(adjust_speed=0.0, normal_speed=0.0, stable_threshold_deg=0.5, rotation_speed=rotation_speed)
    controller = ReflexController(robot, collision, params)
    data = robot.create_data()
    q = robot.spec.home.copy()
    kin = robot.kinematics(q, data)
    dirs = [_direction_at(robot.reference_directions[i], np.deg2rad(t)) for i, t in enumerate((60.0, 20.0))]
    contacts = np.array([kin.x[i] + robot.tip_radii[i] * kin.R[i] @ d for i, d in enumerate(dirs)])
    thetas, omegas = [], []
    for k in range(ticks):
        kin = robot.kinematics(q, data)
        obs = Observation(k * PERIOD, q.copy(), np.zeros(robot.nv), _reading(kin, robot, contacts, k * PERIOD))
        command, info = controller.step(obs, [Grasp()] if k == 0 else [])
        assert info.phase is Phase.ADJUSTING and info.qp_status == "solved"
        thetas.append(np.degrees(info.sensing_angles))
        omegas.append(info.angular)
        q = q + PERIOD * command.qdot
    return np.array(thetas), np.array(omegas)


def test_alpha_gates_the_rotation_through_the_qp(robot, collision):
    theta, omega = _rotate_towards_the_cap(robot, collision, rotation_speed=1.0)
    beyond = theta[:, 0] > 45.0
    # ω_des is asked (|ω| = W) exactly where θ_i > δ, and only for that tip.
    np.testing.assert_allclose(np.linalg.norm(omega[:, 0], axis=1), np.where(beyond, 1.0, 0.0), atol=1e-12)
    assert not omega[:, 1].any()
    # The QP turns tip 1 until its contact is back inside δ, then stops turning it (α = 0).
    assert theta[0, 0] == pytest.approx(60.0, abs=0.1) and beyond[0] and not beyond[-1]
    first_inside = int(np.argmin(beyond))
    assert not beyond[first_inside:].any() and theta[-1, 0] > 44.0
    assert np.all(theta[:, 1] < 45.0)  # tip 2 has no rotation task (α = 0): it turns only with the hand
    # Without the term (W = 0), α = 1 holds tip 1's orientation: the contact stays where it was.
    still, _ = _rotate_towards_the_cap(robot, collision, rotation_speed=0.0, ticks=40)
    assert np.all(np.abs(still[:, 0] - 60.0) < 0.5)


@pytest.fixture(scope="module")
def sim():
    return Simulation.for_scene(None)


def test_a_contact_that_drifts_beyond_delta_is_brought_back_while_adjusting(sim, tmp_path):
    """A yawed box with δ = 20°: θ starts near 30° and the adjustment keeps pushing it out; eq. 5
    brings it back under δ, and without it θ grows to about 50°."""
    from reflexviz.recording import Recording

    runs = {}
    for w in (1.0, 0.0):
        cfg = EpisodeConfig(object="box:0.05x0.07x0.10", yaw_deg=20, log=tmp_path / f"w{w}.jsonl",
                            controller=ControllerParams(delta_deg=20.0, rotation_speed=w))
        result = run_episode(cfg, sim)
        rec = Recording.load(cfg.log)
        adjusting = np.array([p == "adjusting" for p in rec.phase]) & np.isfinite(rec.theta).all(axis=1)
        runs[w] = result, np.degrees(rec.theta[adjusting])
    (with_term, theta), (without, theta_still) = runs[1.0], runs[0.0]
    assert with_term.outcome == "lifted" and theta[0].max() > 25.0  # beyond δ on the first adjusting tick
    inside = np.flatnonzero(theta.max(axis=1) < 20.0)
    assert inside.size > 50 and inside[0] < 100  # both contacts inside δ within half a second of adjusting
    assert with_term.max_theta_deg < 40.0 < 45.0 < without.max_theta_deg
    assert np.median(theta_still) > np.median(theta) + 10.0
