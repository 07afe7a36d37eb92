"""The reach: where it may be sent (the runtime refuses a target below the table top, out of
the arm's reach or not finite, and the hardware page's marker with it), and a reach that
arrives grasp after grasp, in simulation and on a stand-in robot across processes."""

import os
import signal
import subprocess
import sys
from contextlib import closing

import numpy as np
import pinocchio as pin
import pytest

from reflexviz.app.script import drag
from reflexviz.backends.base import SafetyState
from reflexviz.config import BridgeSettings
from reflexviz.control.controller import CLOSED_ON_NOTHING, PRESHAPE_TOLERANCE, Phase
from reflexviz.robot.workspace import ReachBound
from reflexviz.runtime.session import Session

from conftest import wait

OBJECT_CENTRE = np.array([0.5, 0.0, 0.05])  # the default box's centre at the table scene's object place
RELEASE_S = 10.0  # long enough for a release to open the fingers to the home posture


@pytest.fixture()
def session():
    s = Session.simulated(record_dir=None)
    yield s
    s.close()


def test_the_reach_bound_holds_for_every_arm_configuration(robot):
    """‖x_c − (x_c − w)|home − s‖ ≤ the arm's links whenever the palm and fingers are as at home;
    for any other palm orientation, the hand's offset turns with the palm."""
    bound = ReachBound.of(robot)
    data, rng = robot.create_data(), np.random.default_rng(0)
    home = robot.kinematics(robot.spec.home, robot.create_data()).palm_rotation()
    arm = np.setdiff1d(np.arange(robot.nv), robot.finger_joints)
    lo, hi = np.maximum(robot.q_min, -np.pi), np.minimum(robot.q_max, np.pi)
    farthest = 0.0
    for _ in range(2000):
        q = robot.spec.home.copy()
        q[arm] = rng.uniform(lo[arm], hi[arm])
        kin = robot.kinematics(q, data)
        hand = kin.palm_rotation() @ home.T @ bound.hand
        farthest = max(farthest, float(np.linalg.norm(kin.centre() - hand - bound.shoulder)))
    assert farthest <= bound.links
    assert farthest > 0.95 * bound.links  # and the bound is near what the arm stretches to
    assert bound.radius == pytest.approx(bound.links - 0.10)


def test_a_target_out_of_reach_below_the_table_or_not_finite_is_refused_and_nothing_moves(session):
    q = session.frame.q.copy()
    for target, message in (((1.0, 0.0, 0.05), r"the reach target \(1.000, 0.000, 0.050\) m is out of the arm's reach: "
                                                r"with the palm and fingers as at home its wrist would be 1.02\d m from the "
                                                r"shoulder, past 0.747 m \(the arm's links, 0.847 m, less 10 cm\)"),
                            ((0.0, 0.0, 1.4), "out of the arm's reach"),
                            ((0.5, 0.0, -0.01), r"below the table top \(z = 0.000 m\)"),
                            ((np.nan, 0.0, 0.05), "3 finite numbers"),
                            ((0.5, np.inf, 0.05), "3 finite numbers")):
        with pytest.raises(ValueError, match=message):
            session.reach(target=np.array(target))
    with pytest.raises(ValueError, match="below the table top"):  # a target and an offset together
        session.reach(offset=np.array([0.0, 0.0, -0.06]), target=OBJECT_CENTRE)
    for _ in range(5):
        frame = session.tick()
    assert frame.phase is Phase.IDLE and not session.journal and session.recording is None
    np.testing.assert_allclose(frame.q, q, atol=1e-4)  # nothing moved (the arm settles under gravity within 0.1 mm)
    # The object's place plus a perception error, judged when the tick reads the object.
    session.reach(offset=np.array([0.0, 0.0, -0.1]))
    frame = session.tick()
    assert "below the table top" in frame.message and session.journal[-1].error
    assert frame.phase is Phase.IDLE and session.recording is None
    session.reach(target=OBJECT_CENTRE)  # inside: taken
    assert session.tick().phase is Phase.REACHING


def test_the_hardware_marker_starts_at_the_object_place_is_labelled_and_refuses_what_the_session_refuses(tmp_path):
    from reflexviz.app.app import App

    bridge = BridgeSettings(channel_prefix=f"RT{os.getpid()}_")  # nobody answers: no robot, nothing moves
    with closing(Session.on_robot(record_dir=None, bridge=bridge)) as session:
        app = App(session, port=8720, presets_dir=tmp_path / "presets")
        try:
            marker = app.reach_target
            np.testing.assert_allclose(marker.value, OBJECT_CENTRE)
            np.testing.assert_allclose(marker.marker.position, OBJECT_CENTRE)
            np.testing.assert_allclose(marker.field.value, OBJECT_CENTRE)
            assert marker.label.text == "reach target"
            assert marker.label.name.startswith(marker.marker.name + "/")  # it moves with the marker
            inside = OBJECT_CENTRE + np.array([0.02, -0.03, 0.04])
            drag(marker.marker, inside)
            np.testing.assert_allclose(marker.field.value, inside)
            np.testing.assert_allclose(marker.value, inside)
            drag(marker.marker, (1.2, 0.0, 0.3))  # dragged out of reach: refused where the drag ends
            assert "Refused" in app.message.content and "out of the arm's reach" in app.message.content
            np.testing.assert_allclose(marker.marker.position, inside)
            np.testing.assert_allclose(marker.field.value, inside)
            drag(marker.marker, (1.2, 0.0, 0.3), phases=("start", "update"))  # mid-drag: not taken, not yet told
            np.testing.assert_allclose(marker.value, inside)
            drag(marker.marker, (1.2, 0.0, 0.3), phases=("end",))
            app.feedback.clear()
            marker.field.value = (0.5, 0.0, -0.02)  # typed below the table
            assert "below the table top (z = 0.000 m)" in app.message.content
            np.testing.assert_allclose(marker.field.value, inside)
            np.testing.assert_allclose(marker.marker.position, inside)
            marker.field.value = (0.5, float("nan"), 0.05)
            assert "3 finite numbers" in app.message.content
            np.testing.assert_allclose(marker.value, inside)
        finally:
            app.close()


def _palm_turn_deg(robot, q) -> float:
    kin = robot.kinematics(q, robot.create_data())
    home = robot.kinematics(robot.spec.home, robot.create_data()).palm_rotation()
    return float(np.degrees(np.linalg.norm(pin.log3(kin.palm_rotation() @ home.T))))


def test_reach_and_grasp_holds_again_after_a_release(session):
    """Three Reach + grasp / Release cycles (a release used to open the fingers to their limits, and
    a reach that held them there put the fingertip centre at the palm and pressed the palm into the
    box; it now opens them to the home finger posture); each reach arrives with the fingers at home
    and the palm turned back to home, the same arm configuration every time."""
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
        assert session.run_until(lambda f: f.phase is Phase.IDLE, RELEASE_S)
        assert np.abs(session.frame.q[fingers] - robot.spec.home[fingers]).max() < 0.02
    arm = np.setdiff1d(np.arange(robot.nv), fingers)
    # Joint 6 0.56 rad from cycle 0 to 2 when the reach kept the palm's tilt; now the first arrival
    # (the fingers exactly home) differs by 0.02 rad, and each next by 0.004 (the arm's null space).
    np.testing.assert_allclose(arrivals[1][arm], arrivals[0][arm], atol=0.03)
    np.testing.assert_allclose(arrivals[2][arm], arrivals[1][arm], atol=0.01)


def test_a_reach_whose_closing_line_meets_the_boxs_edge_closes_on_nothing_and_says_which_finger_pressed(session):
    """The path of the stand-in test's failures (simulated time): a box that earlier drops had
    walked 2.7 cm along x and turned 8.3°, grasped at the fixed target. The reach is taken (the
    journal), arrives and closes; finger 2 touches the box's face, finger 1 presses its side on the
    box's edge outside its sensing area for the whole closing budget. The reach never ends IDLE
    silently: the outcome is told, naming the finger that pressed."""
    session.set_object(np.array([0.527, -0.005, 0.05]), np.radians(-8.3))
    session.tick()
    session.reach(target=OBJECT_CENTRE)
    phases = set()
    assert session.run_until(lambda f: phases.add(f.phase) or (f.phase is Phase.IDLE and f.info.outcome != ""), 15)
    assert {Phase.REACHING, Phase.CLOSING, Phase.RELEASING} <= phases and Phase.HOLDING not in phases
    assert [a.what for a in session.journal][-2:] == ["move object", "reach"] and not session.journal[-1].error
    info = session.frame.info
    assert info.outcome == CLOSED_ON_NOTHING, info.reason
    assert "no contact on finger 1 within the closing budget, finger 1 pressing" in info.reason, info.reason
    assert info.reason.endswith("N with no contact placed (outside its sensing area)"), info.reason


def _told(session, cycle: int, what: str) -> str:
    """What a failed wait on a live session has to say: the requests applied lately (the
    journal: refused, or never taken?), the frame's phase, message and step info (its outcome and
    reason), the safety status and the episode log's outcome events."""
    f = session.frame
    info = f.info
    said = "no step yet" if info is None else f"step phase {info.phase.value}, outcome {info.outcome!r}, reason {info.reason!r}"
    journal = "; ".join(f"#{a.seq} {a.what} at tick {a.tick}" + (f" refused: {a.error}" if a.error else "")
                        for a in list(session.journal)[-8:])
    return (f"cycle {cycle}, after {what}: phase {f.phase.value}, message {f.message!r}, {said}; "
            f"tick {f.tick}; journal: {journal}; safety: {f.safety}")


@pytest.mark.slow
def test_reach_and_grasp_holds_five_times_on_a_stand_in_robot_and_home_brings_the_hand_back(tmp_path):
    """Through ``reflexviz sim-server``: the cycle that, before the reach pre-shaped the hand,
    crept for 50 s with the palm on the box and never arrived; each Release opens the fingers to
    the home posture and each Home brings the palm within 1 cm and the fingers within 0.05 rad of
    home (the hand used to drift further from home with every cycle). Between cycles Reset puts
    the stand-in's box back: the reach target is fixed, and a box each Release drops walks away
    from it (the test below)."""
    from test_lcm import arm, settings, stopped_at_exit

    s = settings()
    server = subprocess.Popen([sys.executable, "-m", "reflexviz.cli", "sim-server", "--bridge.url", s.url,
                               "--bridge.channel-prefix", s.channel_prefix],
                              stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    with stopped_at_exit(server, signal.SIGTERM), closing(Session.on_robot(record_dir=tmp_path, bridge=s)) as session:
        session.start()
        assert wait(lambda: session.safety.status().link_ok, timeout=30), "the sim-server never answered"
        arm(session)
        robot = session.robot
        fingers, home = robot.finger_joints, robot.spec.home
        home_palm = robot.kinematics(home, robot.create_data()).palm_position()
        for cycle in range(5):
            if cycle:
                # The box back where it stood: each Release drops it from the lift height, and it lands
                # about 2 cm on and turned a few degrees more each time (a 14-cycle run: 2.2 cm, then
                # -1° to -8°); grasped again at the same fixed target, one cycle in 10–20 closed on it
                # off-centre and turned, one finger pushing it away (told: closed_on_nothing).
                session.reset()
                assert wait(lambda: session.frame.safety.state is SafetyState.DISARMED
                                and np.allclose(session.frame.q, home, atol=1e-3), timeout=10), _told(session, cycle, "reset")
                arm(session)
            session.reach(target=OBJECT_CENTRE)
            assert wait(lambda: session.frame.phase is Phase.HOLDING, timeout=40), _told(session, cycle, "reach")
            session.release()
            assert wait(lambda: session.frame.phase is Phase.IDLE, timeout=30), _told(session, cycle, "release")
            assert np.abs(session.frame.q[fingers] - home[fingers]).max() < 0.02
            session.home()
            assert wait(lambda: session.frame.phase is Phase.HOMING, timeout=10), _told(session, cycle, "home")
            assert wait(lambda: session.frame.phase is Phase.IDLE, timeout=30), _told(session, cycle, "home")
            f = session.frame
            assert f.info.outcome == "", (cycle, f.info.reason)
            assert np.linalg.norm(f.palm.translation - home_palm) < 0.01 and np.abs(f.q[fingers] - home[fingers]).max() < 0.05
        assert session.frame.safety.state is SafetyState.ARMED and session.frame.safety.malformed == 0
