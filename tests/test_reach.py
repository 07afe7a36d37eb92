"""The reach: a reach that arrives grasp after grasp, in simulation and on a stand-in robot
across processes."""

import signal
import subprocess
import sys
from contextlib import closing

import numpy as np
import pinocchio as pin
import pytest

from reflexviz.backends.base import SafetyState
from reflexviz.control.controller import PRESHAPE_TOLERANCE, Phase
from reflexviz.runtime.session import Session

from conftest import wait

OBJECT_CENTRE = np.array([0.5, 0.0, 0.05])  # the default box's centre at the table scene's object place
RELEASE_S = 10.0  # long enough for a release to open the fingers to their joint limits


@pytest.fixture()
def session():
    s = Session.simulated(record_dir=None)
    yield s
    s.close()


def _palm_turn_deg(robot, q) -> float:
    kin = robot.kinematics(q, robot.create_data())
    home = robot.kinematics(robot.spec.home, robot.create_data()).palm_rotation()
    return float(np.degrees(np.linalg.norm(pin.log3(kin.palm_rotation() @ home.T))))


def test_reach_and_grasp_holds_again_after_a_release_has_opened_the_fingers_wide(session):
    """Three Reach + grasp / Release cycles, each release left to open the fingers to their limits
    (a reach that held them there put the fingertip centre at the palm and pressed the palm into the
    box); each reach arrives with the fingers at home and the palm turned back to home, the same
    arm configuration every time."""
    robot = session.robot
    fingers = robot.finger_joints
    arrivals = []
    for cycle in range(3):
        session.reach(target=OBJECT_CENTRE)
        assert session.run_until(lambda f: f.phase is Phase.CLOSING, 20), (cycle, session.frame.phase)
        q = session.frame.q
        assert np.abs(q[fingers] - robot.spec.home[fingers]).max() < PRESHAPE_TOLERANCE
        assert _palm_turn_deg(robot, q) < 1.0
        arrivals.append(q)
        assert session.run_until(lambda f: f.phase is Phase.HOLDING, 20), (cycle, session.frame.phase)
        session.release()
        session.run_until(lambda f: False, RELEASE_S)
        opened = session.frame.q[fingers]
        assert np.isclose(np.abs(opened[[0, 4]]), 1.0, atol=0.01).all()  # both MCR joints at their limits
    arm = np.setdiff1d(np.arange(robot.nv), fingers)
    # Joint 6 0.56 rad from cycle 0 to 2 when the reach kept the palm's tilt; now the first arrival
    # (the fingers exactly home) differs by 0.02 rad, and each next by 0.004 (the arm's null space).
    np.testing.assert_allclose(arrivals[1][arm], arrivals[0][arm], atol=0.03)
    np.testing.assert_allclose(arrivals[2][arm], arrivals[1][arm], atol=0.01)


@pytest.mark.slow
def test_reach_and_grasp_holds_three_times_on_a_stand_in_robot(tmp_path):
    """Through ``reflexviz sim-server``: the cycle that, before the reach pre-shaped the hand,
    crept for 50 s with the palm on the box and never arrived."""
    from test_lcm import arm, settings, stopped_at_exit

    s = settings()
    server = subprocess.Popen([sys.executable, "-m", "reflexviz.cli", "sim-server", "--bridge.url", s.url,
                               "--bridge.channel-prefix", s.channel_prefix],
                              stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    with stopped_at_exit(server, signal.SIGTERM), closing(Session.on_robot(record_dir=tmp_path, bridge=s)) as session:
        session.start()
        assert wait(lambda: session.safety.status().link_ok, timeout=30), "the sim-server never answered"
        arm(session)
        fingers = session.robot.finger_joints
        for cycle in range(3):
            session.reach(target=OBJECT_CENTRE)
            assert wait(lambda: session.frame.phase is Phase.HOLDING, timeout=40), \
                (cycle, session.frame.phase, session.frame.message, session.frame.safety)
            session.release()
            # The fingers opened to their limits, as seconds of a user's reading leave them.
            assert wait(lambda: np.isclose(np.abs(session.frame.q[fingers][[0, 4]]), 1.0, atol=0.01).all(), timeout=30)
        assert session.frame.safety.state is SafetyState.ARMED and session.frame.safety.malformed == 0
