import mujoco
import numpy as np

from reflexviz.backends.base import ObjectPose
from reflexviz.backends.mujoco_sim import MujocoSim
from reflexviz.backends.objects import parse_object
from reflexviz.backends.sensor import TactileEmulator, contact_probability, in_sensing_cap
from reflexviz.config import SensorParams
from reflexviz.control.signals import TactileReading

RADIUS = 0.01


def test_reading_lies_on_the_sphere_with_the_right_probability():
    emu = TactileEmulator(SensorParams.ideal(), 1)
    R = np.eye(3)
    x = np.array([0.1, 0.2, 0.3])
    touch = x + RADIUS * np.array([np.cos(-0.7), np.sin(-0.7), 0.0])
    r = emu.reading(1.0, 2.0, touch, x, R, RADIUS)
    np.testing.assert_allclose(r.point_tip, touch - x, atol=1e-12)
    assert r.probability == contact_probability(2.0, 0.05) and r.probability > 0.99


def test_no_reading_below_minimum_force_or_outside_the_cap():
    emu = TactileEmulator(SensorParams(noise_m=0.0, min_force=1.0), 1)
    x, R = np.zeros(3), np.eye(3)
    pad = RADIUS * np.array([np.cos(-np.pi / 4), np.sin(-np.pi / 4), 0.0])
    weak = emu.reading(0.0, 0.5, pad, x, R, RADIUS)
    assert np.all(np.isnan(weak.point_tip)) and weak.probability < 0.5
    back = emu.reading(0.0, 3.0, -pad, x, R, RADIUS)  # behind the sensing area
    assert np.all(np.isnan(back.point_tip)) and back.probability == 0.0
    assert in_sensing_cap(pad) and not in_sensing_cap(-pad)


def test_noise_and_latency_behave_as_configured():
    params = SensorParams(noise_m=0.001, latency_ms=10.0, dropout=0.0, min_force=0.1, cap_enabled=False)
    emu = TactileEmulator(params, 1, seed=3)
    x, R = np.zeros(3), np.eye(3)
    pad = RADIUS * np.array([1.0, 0.0, 0.0])
    spread = np.array([emu.reading(0.0, 2.0, pad, x, R, RADIUS).point_tip for _ in range(400)])
    assert 0.0005 < np.std(spread[:, 1]) < 0.0015
    np.testing.assert_allclose(np.linalg.norm(spread, axis=1), RADIUS)
    delivered = [emu.sample(t, (TactileReading(t, 1.0, pad, 2.0),))[0].stamp for t in np.arange(0, 0.05, 0.005)]
    np.testing.assert_allclose(delivered[2:], np.arange(0, 0.05, 0.005)[:-2], atol=1e-9)  # 10 ms = 2 periods


def test_dropouts_repeat_the_last_reading():
    emu = TactileEmulator(SensorParams(dropout=0.5, latency_ms=0.0), 1, seed=1)
    stamps = [emu.sample(t, (TactileReading(t, 1.0, np.ones(3), 1.0),))[0].stamp for t in np.arange(0, 1, 0.005)]
    stale = np.mean(np.array(stamps) < np.arange(0, 1, 0.005) - 1e-9)
    assert 0.3 < stale < 0.7


def test_simulated_contact_gives_point_normal_and_force(scene, robot):
    sim = MujocoSim(scene, robot, parse_object("sphere:0.02"), SensorParams.ideal())
    # Put the ball against the left fingertip's pad and let it settle onto the tip.
    m, d = sim.model, sim.data
    tip = sim.tip_sites[0]
    R = d.site_xmat[tip].reshape(3, 3)
    pad = R @ np.array([np.cos(-np.pi / 4), np.sin(-np.pi / 4), 0.0])
    sim.model.opt.gravity[:] = 0
    sim.place_object(ObjectPose(d.site_xpos[tip] + (RADIUS + 0.02 - 0.0015) * pad))
    mujoco.mj_forward(m, d)
    obs = sim.observe()
    r = obs.tactile[0]
    assert r.force > 0.05 and r.probability > 0.5
    np.testing.assert_allclose(R @ r.point_tip / RADIUS, pad, atol=0.02)
    assert np.all(np.isnan(obs.tactile[1].point_tip))
