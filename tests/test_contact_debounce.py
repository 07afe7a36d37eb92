"""The contact-loss debounce through the controller: a short loss while adjusting keeps adjusting on
the lost finger's last contact point on its tip; a longer one, or a debounce of 0, is the paper's
rule (back to closing)."""

import numpy as np
import pytest

from reflexviz.config import ControllerParams
from reflexviz.control.controller import ReflexController
from reflexviz.control.requests import Grasp
from reflexviz.control.signals import Observation, TactileReading
from reflexviz.grasp import Phase
from reflexviz.studies.episode import EpisodeConfig, Simulation, run_episode

PERIOD = 0.005


def _phases(robot, collision, debounce_ms: float, lost_ticks: int):
    """Touch, lose tip 2 for ``lost_ticks`` ticks, touch again; (phase, in_contact, contact 2) per tick."""
    controller = ReflexController(robot, collision, ControllerParams(contact_debounce_ms=debounce_ms))
    q = robot.spec.home.copy()
    pads = [np.array([0.7071, -0.7071, 0.0]) * r for r in robot.tip_radii]
    out = []
    for k in range(3 + lost_ticks + 2):
        lost = 3 <= k < 3 + lost_ticks
        tactile = (TactileReading(k * PERIOD, 1.0, pads[0], 3.0),
                   TactileReading.none(k * PERIOD) if lost else TactileReading(k * PERIOD, 1.0, pads[1], 3.0))
        _, info = controller.step(Observation(k * PERIOD, q, np.zeros(robot.nv), tactile), [Grasp()] if k == 0 else [])
        out.append((info.phase, info.in_contact.copy(), info.contacts[1].copy()))
    return out


def test_a_short_loss_is_held_on_the_last_contact_and_a_long_one_closes(robot, collision):
    held = _phases(robot, collision, debounce_ms=20.0, lost_ticks=3)
    assert [p for p, _, _ in held] == [Phase.ADJUSTING] * len(held)
    touching = held[2][2]
    for _, contact, c in held[3:6]:  # held: the finger still counts, at its last point (the tip did not move)
        assert contact.all()
        np.testing.assert_allclose(c, touching, atol=1e-12)
    longer = _phases(robot, collision, debounce_ms=20.0, lost_ticks=6)
    assert [p for p, _, _ in longer][3:9] == [Phase.ADJUSTING] * 4 + [Phase.CLOSING] * 2
    assert not longer[7][1][1] and np.isnan(longer[7][2]).all()
    literal = _phases(robot, collision, debounce_ms=0.0, lost_ticks=1)
    assert [p for p, _, _ in literal] == [Phase.ADJUSTING] * 3 + [Phase.CLOSING] + [Phase.ADJUSTING] * 2


@pytest.fixture(scope="module")
def sim():
    return Simulation.for_scene(None)


def test_the_debounce_removes_most_of_the_chatter_on_a_cylinder(sim):
    base = dict(object="cylinder:0.03x0.12", method="cfgd", offset=(0.015, 0.0, 0.0), seed=1)
    literal = run_episode(EpisodeConfig(**base, controller=ControllerParams(contact_debounce_ms=0.0)), sim)
    debounced = run_episode(EpisodeConfig(**base, controller=ControllerParams(contact_debounce_ms=50.0)), sim)
    assert literal.outcome == debounced.outcome == "lifted"
    assert literal.mode_switches >= 15 and debounced.mode_switches <= literal.mode_switches // 3


def test_a_log_that_predates_the_debounce_re_runs_with_the_papers_rule():
    from dataclasses import asdict

    from reflexviz.config import logged_params

    old = {k: v for k, v in asdict(ControllerParams(contact_debounce_ms=80.0)).items() if k != "contact_debounce_ms"}
    assert logged_params(old).contact_debounce_ms == 0.0
    assert logged_params({**old, "contact_debounce_ms": 80.0}).contact_debounce_ms == 80.0
