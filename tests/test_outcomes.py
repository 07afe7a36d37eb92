"""Every grasp outcome told as it happens, decided on what the controller senses (the
simulator's truth only confirms it here): a close on nothing, a drop, a blocked reach, a
Home and a Release that bring the hand back, and a HOLDING that always holds."""

from __future__ import annotations

import math
from contextlib import closing

import numpy as np
import pytest

from reflexviz.app.replay import outcome
from reflexviz.backends.mujoco_sim import MujocoSim, default_pose
from reflexviz.backends.objects import parse_object
from reflexviz.config import ControllerParams
from reflexviz.control.controller import CLOSED_ON_NOTHING, DROPPED, REACH_BLOCKED, ReflexController
from reflexviz.control.requests import Reach
from reflexviz.grasp import Phase
from reflexviz.log import read_log
from reflexviz.recording import Recording
from reflexviz.runtime.loop import Loop
from reflexviz.runtime.session import Session
from reflexviz.runtime.truth import TruthObserver


def phase_is(*phases: Phase):
    return lambda f: f.phase in phases


def finger_gap(session: Session) -> float:
    """How far the fingers are from the home finger posture (rad, the worst joint)."""
    r = session.robot
    return float(np.max(np.abs(session.frame.q[r.finger_joints] - r.spec.home[r.finger_joints])))


def palm_gap(session: Session) -> float:
    """How far the palm is from where it stands at home (m)."""
    r = session.robot
    home = r.kinematics(r.spec.home, r.create_data()).palm_position()
    return float(np.linalg.norm(session.frame.palm.translation - home))


def test_a_close_on_nothing_is_told_opens_the_fingers_and_ends_idle(tmp_path):
    with closing(Session.simulated(record_dir=tmp_path)) as s:  # from home, the object is far below the fingers
        s.grasp()
        assert s.run_until(phase_is(Phase.RELEASING), 10)
        f = s.frame
        assert f.info.outcome == CLOSED_ON_NOTHING and not f.info.in_contact.any()
        assert f.info.reason.startswith("closed on nothing at t = ") and "the fingertips stopped" in f.info.reason
        assert "left_tip–right_tip" in f.info.reason  # what binds: the tips at the safety margin
        assert s.run_until(phase_is(Phase.IDLE), 5)
        assert finger_gap(s) < 0.02 and s.frame.info.outcome == CLOSED_ON_NOTHING  # told until the next motion
        s.tick()
        assert s.flush_logs()  # the log is written on a thread of its own
        head, _, events = read_log(s.logs[-1])
        assert any(e.get("outcome") == CLOSED_ON_NOTHING and e["message"].startswith("closed on nothing") for e in events)
        assert events[-1]["closed"] == "closed on nothing"
        assert outcome(Recording.load(s.logs[-1])) == CLOSED_ON_NOTHING
        s.home()
        s.tick()
        assert s.frame.info.outcome == "" and s.frame.info.reason == ""  # a new motion: the last one's outcome is over


def test_the_closing_budget_ends_a_close_whose_fingers_still_move():
    params = ControllerParams(closing_budget_s=0.5)
    with closing(Session.simulated(record_dir=None, params=params)) as s:
        s.grasp()
        assert s.run_until(phase_is(Phase.RELEASING), 3)
        assert 0.5 <= s.frame.time <= 0.52 and "within the closing budget" in s.frame.info.reason


def test_an_object_pulled_out_of_the_hand_is_a_drop_and_the_fingers_stop():
    with closing(Session.simulated(record_dir=None)) as s:
        s.reach()
        assert s.run_until(phase_is(Phase.HOLDING), 20)
        s.run_until(lambda f: False, 0.5)
        s.set_object(s.simulation.object_position() + np.array([0.0, 0.0, -0.5]))  # a 20 N spring pulls it down
        assert s.run_until(phase_is(Phase.DROPPED), 5), s.frame.phase
        f = s.frame
        assert f.info.outcome == DROPPED and f.info.reason.startswith("lost the object at t = ")
        lost = float(f.info.reason.split("t = ")[1].split(" s")[0])
        debounce = s.params.contact_debounce_ms / 1000
        assert lost <= f.time - debounce + 1e-6  # told once the loss outlasted the debounce
        assert not np.isfinite(f.truth.angles).all()  # the simulator agrees: a tip no longer touches it
        for _ in range(20):  # the fingers stop: zero command, the banner says so until a new motion
            f = s.tick()
            assert f.phase is Phase.DROPPED and not np.any(s.simulation.qdot_des)


def test_a_finger_pressing_outside_its_sensing_area_still_holds(tmp_path):
    """The study's smallest box (seed 0, trial 0: yawed 34°) is grasped with a contact at θ = 45°,
    the edge of the valid sensing area: lifting, it leaves the area and the sensor places no
    contact, though the finger presses with the grip force. That is a hold, not a drop (it was
    told as one 10 cm up)."""
    from reflexviz.studies.episode import EpisodeConfig, run_episode

    log = tmp_path / "small-box.jsonl"
    r = run_episode(EpisodeConfig(object="box:0.05x0.04x0.10", yaw_deg=34.06265709589461, seed=423028141, log=log))
    assert r.outcome == "lifted" and r.held, r.outcome
    _, ticks, _ = read_log(log)
    unplaced = [t for t in ticks if t["phase"] in ("lifting", "holding")
                and any(a["probability"] < 0.5 and a["force"] >= 2.0 for a in t["tactile"])]
    assert len(unplaced) > 100  # the case this is about: pressing, not placed


def test_a_lift_pressed_on_nothing_never_holds_and_says_no_grip():
    with closing(Session.simulated(record_dir=None, params=ControllerParams(closing_budget_s=1.0))) as s:
        s.lift()
        assert s.run_until(phase_is(Phase.DROPPED), 3)
        assert s.frame.info.reason.startswith("no grip at t = ")


def blocked_reach(robot, collision, target) -> str:
    """The controller alone (no session to refuse the target): reach, and say how it ended."""
    obj = parse_object("box:0.05x0.07x0.10")
    sim = MujocoSim(robot.spec, robot, obj, start_pose=default_pose(robot.spec, obj))
    loop = Loop(sim, ReflexController(robot, collision), [])
    tick = loop.tick([Reach(np.array(target))])
    while tick.info.phase is Phase.REACHING and sim.time < 15:
        tick = loop.tick()
    info = tick.info
    assert info.phase is Phase.IDLE and info.outcome == REACH_BLOCKED, (info.phase, sim.time)
    assert info.reason.startswith("reach blocked at t = ") and "mm short" in info.reason
    return info.reason


def test_a_reach_into_the_table_is_blocked_and_names_the_pairs_that_bind(robot, collision):
    reason = blocked_reach(robot, collision, [0.5, 0.0, -0.1])
    assert "table" in reason and "mm apart" in reason, reason


def test_a_reach_out_of_the_arms_reach_is_blocked_and_says_nothing_binds(robot, collision):
    reason = blocked_reach(robot, collision, [1.6, 0.0, 0.4])
    assert reason.endswith("out of the arm's reach"), reason


def cycle(s: Session, k: int) -> None:
    """Reach + grasp → holding, Release → idle, Home → idle, the object put back where it stood."""
    s.reach()
    assert s.run_until(phase_is(Phase.HOLDING, Phase.DROPPED, Phase.FAULT), 25), (k, s.frame.phase)
    assert s.frame.phase is Phase.HOLDING, (k, s.frame.phase, s.frame.info.reason)
    s.release()
    assert s.run_until(phase_is(Phase.IDLE), 5), (k, s.frame.phase)
    assert finger_gap(s) < 0.02, k
    s.home()
    assert s.run_until(phase_is(Phase.IDLE), 10), (k, s.frame.phase, s.frame.info.reason)
    assert s.frame.info.outcome == "", (k, s.frame.info.reason)
    assert palm_gap(s) < 0.01 and finger_gap(s) < 0.05, (k, palm_gap(s), finger_gap(s))
    s.set_object(default_pose(s.robot.spec, s.object).position)  # teleported back while idle, as a user's drag does
    s.tick()


def test_three_grasp_cycles_each_hold_and_home_brings_the_hand_back():
    with closing(Session.simulated(record_dir=None)) as s:
        for k in range(3):
            cycle(s, k)


@pytest.mark.slow
def test_twenty_grasp_cycles_each_hold_and_home_brings_the_hand_back():
    with closing(Session.simulated(record_dir=None)) as s:
        for k in range(20):
            cycle(s, k)


def truthful(s: Session, seconds: float) -> tuple[int, int]:
    """Tick ``seconds`` of simulated time: no HOLDING tick whose sensed contact on a finger has
    been lost for the contact debounce or longer, and none once the simulator's truth has had a
    tip off the object for 0.2 s. Returns the (holding, dropped) tick counts."""
    holding = dropped = 0
    lost_since = off_since = math.nan
    debounce = s.params.contact_debounce_ms / 1000
    end = s.backend.time + seconds
    while s.backend.time < end:
        f = s.tick()
        sensed = bool(f.info.in_contact.all())
        lost_since = math.nan if sensed else (lost_since if math.isfinite(lost_since) else f.time)
        touching = bool(np.isfinite(f.truth.angles).all())
        off_since = math.nan if touching else (off_since if math.isfinite(off_since) else f.time)
        if f.phase is Phase.HOLDING:
            holding += 1
            assert not (f.time - lost_since >= debounce - 1e-9), \
                f"HOLDING at t = {f.time:.3f} s, the sensed contact lost since {lost_since:.3f} s"
            assert not (f.time - off_since >= 0.2), f"HOLDING at t = {f.time:.3f} s, a tip off the object since {off_since:.3f} s"
        dropped += f.phase is Phase.DROPPED
    return holding, dropped


def test_the_phase_is_truthful_at_every_tick_of_a_hold():
    with closing(Session.simulated(record_dir=None)) as s:
        s.reach()
        assert s.run_until(phase_is(Phase.HOLDING), 20)
        holding, _ = truthful(s, 20.0)
        assert holding > 0


@pytest.mark.slow
def test_the_phase_is_truthful_at_every_tick_of_a_minute_held():
    """Long enough that a hold that creeps (0.4 mm/s before the fingertip contacts were tuned: the
    box fell within 14–53 s) drops the box: then the phase must say DROPPED, never HOLDING over an
    empty hand. (tests/test_hold.py holds ten minutes, on the truth alone.)"""
    with closing(Session.simulated(record_dir=None)) as s:
        s.reach()
        assert s.run_until(phase_is(Phase.HOLDING), 20)
        holding, dropped = truthful(s, 60.0)
        assert holding > 0
