"""The hardware backend's parts: the watchdog on an injected clock, the safety gate's state
machine, and E-stop at once — the zero command on LCM before ``estop`` returns, then every
period while the control loop is paused or held up, heard by a subscriber of the test's own."""

import itertools
import math
import os
import threading
from contextlib import closing

import lcm
import numpy as np
import pytest

from reflexviz.backends.base import SafetyState
from reflexviz.backends.lcm_bridge import COMMAND, STATE, Received, SafetyGate, Watchdog, wall_utime
from reflexviz.backends.reflexviz_lcm import joint_command_t
from reflexviz.config import BridgeSettings
from reflexviz.grasp import Phase
from reflexviz.runtime.session import Session

from conftest import wait
from test_lcm import RobotSide, state_msg

PERIOD = 0.005
_ports = itertools.count()


def own_url() -> str:
    """An LCM group port of the test's own, so that no other test's traffic is heard."""
    return f"udpm://239.255.76.67:{7800 + (os.getpid() % 100) * 10 + next(_ports) % 10}?ttl=0"


def heard(msg, arrival: float, absent: float = 0.0) -> Received:
    return Received(msg, arrival, absent)


# The watchdog: a pure function of the streams' arrivals and the clock it is given ------------------
def test_the_watchdog_tells_a_stale_stream_from_a_lost_one_by_the_silence_it_watched():
    now = [0.0]
    dog = Watchdog(PERIOD, 2 * PERIOD, 0.1, clock=lambda: now[0])
    msg = state_msg(np.zeros(3))
    assert dog.lost((("joint state", None), ("tactile", None)), 0.0) == "joint state never received"
    streams = (("joint state", heard(msg, 0.0)), ("tactile", heard(msg, 0.0)))
    for _ in range(19):  # ticks on time, one period apart: 95 ms watched
        now[0] += PERIOD
        dog.look()
    assert dog.absent_s == 0.0 and dog.lost(streams, now[0]) is None  # below the fault age
    for _ in range(2):
        now[0] += PERIOD
        dog.look()
    assert dog.lost(streams, now[0]) == "joint state 105 ms old (limit 100 ms)"
    assert dog.lost(streams, now[0], behind=lambda: True) is None  # messages wait for the receive thread
    assert dog.age(None, now[0]) == math.inf


def test_a_late_tick_is_time_this_side_was_not_running_and_not_silence_watched():
    now = [0.0]
    dog = Watchdog(PERIOD, 2 * PERIOD, 0.1, clock=lambda: now[0])
    dog.look()
    msg = state_msg(np.zeros(3))
    streams = (("joint state", heard(msg, 0.0)), ("tactile", heard(msg, 0.0)))
    now[0] = 0.3  # a stall of 300 ms: no tick ran
    dog.look()
    assert dog.absent_s == pytest.approx(0.3 - PERIOD)
    assert dog.lost(streams, now[0]) is None  # 5 ms watched
    later = (("joint state", heard(msg, 0.3, dog.absent_s)), ("tactile", heard(msg, 0.3, dog.absent_s)))
    now[0] = 0.3 + 0.101
    dog.look()  # 101 ms after the last tick: late again, by 96 ms
    assert dog.lost(later, now[0]) is None


def test_the_sender_stamps_count_only_when_asked():
    dog = Watchdog(PERIOD, 2 * PERIOD, 0.1, check_latency=True, clock=lambda: 0.0, wall=lambda: 1_000_000)
    msg = state_msg(np.zeros(3), utime=1_000_000 - 150_000)  # sent 150 ms ago, arrived now
    assert dog.age(heard(msg, 0.0), 0.0) == pytest.approx(0.15)
    assert Watchdog(PERIOD, 2 * PERIOD, 0.1, clock=lambda: 0.0).age(heard(msg, 0.0), 0.0) == 0.0


def test_the_hold_age_must_be_below_the_fault_age():
    with pytest.raises(ValueError, match="hold age"):
        Watchdog(PERIOD, 0.1, 0.05)


# The safety gate: its state machine, and its stop published at once --------------------------
def test_the_gate_arms_only_with_the_link_up_and_a_fault_or_estop_waits_for_a_re_arm():
    holds = []
    gate = SafetyGate(PERIOD, lambda: holds.append(1))  # not started: only what the calls publish themselves
    assert gate.state(None) == (SafetyState.DISARMED, "")
    assert gate.state("tactile never received") == (SafetyState.NO_ROBOT, "tactile never received")
    with pytest.raises(ValueError, match="cannot arm: tactile never received"):
        gate.arm("tactile never received")
    gate.fault("watchdog")  # disarmed: nothing moves, nothing to stop
    assert holds == [] and gate.state(None) == (SafetyState.FAULT, "watchdog") and not gate.stopped
    gate.arm(None)
    assert gate.moving_allowed and gate.state(None) == (SafetyState.ARMED, "")
    gate.fault("tactile 120 ms old")
    gate.fault("a second reason")  # the first is kept
    assert len(holds) == 1 and gate.stopped and not gate.moving_allowed
    assert gate.state(None) == (SafetyState.FAULT, "tactile 120 ms old")
    gate.arm(None)
    gate.disarm()  # a moving robot gets one zero command
    assert len(holds) == 2 and not gate.armed and not gate.stopped
    gate.disarm()
    assert len(holds) == 2
    gate.estop()
    assert len(holds) == 3 and gate.stopped and gate.state(None) == (SafetyState.ESTOPPED, "")
    gate.arm(None)
    assert gate.moving_allowed and gate.holds_published == 3


def test_a_stopped_gate_publishes_every_period_until_a_re_arm():
    published = threading.Semaphore(0)
    gate = SafetyGate(PERIOD, published.release)
    gate.start()
    try:
        gate.estop()
        for _ in range(10):  # the one at once, then the thread's
            assert published.acquire(timeout=5.0)
        gate.arm(None)
        before = gate.holds_published
        gate.fault("lost")  # armed: stopped again
        assert wait(lambda: gate.holds_published >= before + 5)
    finally:
        gate.close()


# E-stop at once, end to end over LCM -----------------------------------------------------------------
class Subscriber:
    """The robot side's view of the command channel: an LCM instance of the test's own."""

    def __init__(self, s: BridgeSettings):
        self.lc = lcm.LCM(s.url)
        self.commands: list[joint_command_t] = []
        self.lc.subscribe(s.channel(COMMAND), lambda _c, data: self.commands.append(joint_command_t.decode(data)))

    def until(self, predicate, timeout: float = 5.0) -> bool:
        return wait(lambda: (self.lc.handle_timeout(5) or True) and predicate(self.commands), timeout=timeout, every=0)


@pytest.fixture()
def armed_robot(robot):
    """A session on a robot (a thread publishing its state at 200 Hz), armed, its loop running."""
    s = BridgeSettings(url=own_url(), channel_prefix=f"E{os.getpid()}_")
    side = RobotSide(s, robot.spec.home)
    side.live.set()
    sub = Subscriber(s)
    with closing(Session.on_robot(record_dir=None, bridge=s)) as session:
        session.start()
        assert wait(lambda: session.frame.safety.link_ok, timeout=10)
        assert wait(lambda: _armed(session), timeout=10)
        session.move_palm(session.frame.palm)  # hold the pose: commands at every tick
        assert sub.until(lambda c: len(c) > 5)
        yield session, sub
    side.close()


def _armed(session) -> bool:
    try:
        session.arm()
        return True
    except ValueError:
        return False


def _estop_is_heard_at_once_and_held(session, sub: Subscriber) -> None:
    hw = session.backend
    session.estop()
    seq = hw.last_command.seq  # what went out before estop returned
    assert np.all(np.asarray(hw.last_command.qdot_des) == 0)
    assert sub.until(lambda c: any(m.seq == seq for m in c))
    stop = next(i for i, m in enumerate(sub.commands) if m.seq == seq)
    assert sub.until(lambda c: len(c) >= stop + 20)  # and every period after, the loop not running
    assert all(np.all(np.asarray(m.qdot_des) == 0) for m in sub.commands[stop:])
    assert session.frame.safety.state is SafetyState.ESTOPPED or session.safety.status().state is SafetyState.ESTOPPED


def test_estop_with_the_loop_paused_publishes_the_zero_command_at_once_and_every_period(armed_robot):
    session, sub = armed_robot
    session.set_paused(True)
    assert wait(lambda: session.runner.holding)  # the loop holds: no tick runs
    paused_at = session.loop.ticks
    _estop_is_heard_at_once_and_held(session, sub)
    assert session.loop.ticks == paused_at  # the loop did not run meanwhile
    session.set_paused(False)
    assert wait(lambda: session.frame.phase is Phase.IDLE and session.frame.safety.state is SafetyState.ESTOPPED)


def test_estop_with_the_control_thread_held_up_publishes_the_zero_command_at_once_and_every_period(armed_robot):
    session, sub = armed_robot
    held, release = threading.Event(), threading.Event()

    def hold_up(_frame) -> None:  # the control thread, stuck in a listener (a slow observer, a GC pass)
        held.set()
        release.wait(10)
    session.on_frame(hold_up)
    assert held.wait(5)
    ticks = session.loop.ticks
    try:
        _estop_is_heard_at_once_and_held(session, sub)
        assert session.loop.ticks == ticks  # the loop was held up all along
    finally:
        session._listeners.remove(hold_up)
        release.set()
    assert wait(lambda: session.frame.phase is Phase.IDLE)


def test_a_new_state_is_never_needed_to_stop(robot):
    """The zero command is at the newest measured pose; before the robot has spoken there is none to send."""
    s = BridgeSettings(url=own_url(), channel_prefix=f"N{os.getpid()}_")
    sub = Subscriber(s)
    with closing(Session.on_robot(record_dir=None, bridge=s)) as session:
        session.estop()
        assert session.backend.published == 0
        sub.lc.publish(s.channel(STATE), state_msg(robot.spec.home, utime=wall_utime()).encode())
        assert sub.until(lambda c: len(c) >= 3)  # heard now, held every period
        np.testing.assert_allclose(sub.commands[-1].q_des, robot.spec.home)


def test_a_tick_that_raises_stops_the_robot_and_says_so_in_the_frame(armed_robot):
    """The loop's tick failing (here an observer of its own raising) must not leave the frame of
    the tick before — IDLE, armed, no word — nor the robot to its own command timeout: the frame
    says FAULT and why, the gate faults and publishes the zero command every period, the runner
    holds (no tick runs until resumed)."""
    session, sub = armed_robot

    def fails(_tick) -> None:
        raise RuntimeError("a broken observer")
    session.loop.observers.append(fails)
    assert wait(lambda: session.runner.holding)
    frame = session.frame
    assert frame.phase is Phase.FAULT and frame.paused
    assert frame.message == frame.info.reason == "internal error: RuntimeError('a broken observer')"
    assert session.safety.status().state is SafetyState.FAULT
    session.loop.observers.remove(fails)
    seq = session.backend.last_command.seq  # the gate's zero command, the loop holding
    assert np.all(np.asarray(session.backend.last_command.qdot_des) == 0)
    assert sub.until(lambda c: any(m.seq == seq for m in c))
    stop = next(i for i, m in enumerate(sub.commands) if m.seq == seq)
    assert sub.until(lambda c: len(c) >= stop + 20)  # and every period after
    assert all(np.all(np.asarray(m.qdot_des) == 0) for m in sub.commands[stop:])
