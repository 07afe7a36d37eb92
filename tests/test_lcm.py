"""The hardware bridge: message validation, arming, clamping and the watchdog in-process, and the
whole path across processes against ``reflexviz sim-server``. All traffic stays on this host (ttl=0)."""

import filecmp
import itertools
import math
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from contextlib import closing, contextmanager
from pathlib import Path

import lcm
import numpy as np
import pytest

from dataclasses import replace

from reflexviz._pacing import Deadline
from reflexviz.app.safety_panel import counts_text, link_html
from reflexviz.backends.base import SafetyState
from reflexviz.runtime.loop import Loop
from reflexviz.runtime.session import Session
from reflexviz.backends.lcm_bridge import COMMAND, STATE, STATUS, TACTILE, HardwareBackend, LcmLink, on_new_samples, \
    wall_utime
from reflexviz.backends.reflexviz_lcm import controller_status_t, joint_command_t, joint_state_t, tactile_t
from reflexviz.config import BridgeSettings
from reflexviz.control.controller import Phase, ReflexController
from reflexviz.control.signals import Command
from reflexviz.log import read_log

from conftest import ctrl_c_reaches_it, wait

URL = "udpm://239.255.76.67:7667?ttl=0"
TYPES = Path(__file__).parents[1] / "reflexviz" / "backends" / "lcm_types"
_ids = itertools.count()


def settings() -> BridgeSettings:
    """Channels of their own for each test, so that tests never hear each other."""
    return BridgeSettings(url=URL, channel_prefix=f"T{os.getpid()}_{next(_ids)}_")


def state_msg(q, utime=None) -> joint_state_t:
    m = joint_state_t()
    m.utime = wall_utime() if utime is None else utime
    m.num_joints = len(q)
    m.q, m.qdot, m.tau = list(map(float, q)), [0.0] * len(q), [0.0] * len(q)
    return m


def tactile_msg(m_tips=2, utime=None) -> tactile_t:
    t = tactile_t()
    t.utime = wall_utime() if utime is None else utime
    t.num_tips = m_tips
    t.tip_utime = [t.utime] * m_tips
    t.probability = [0.0] * m_tips
    t.point = [[math.nan] * 3 for _ in range(m_tips)]
    t.force = [[0.0] * 3 for _ in range(m_tips)]
    return t


def touching_msg(points, utime=None) -> tactile_t:
    """Every tip touching, at ``points`` in its own frame."""
    t = tactile_msg(len(points), utime)
    t.probability = [1.0] * len(points)
    t.point = [list(p) for p in points]
    return t


def arm(session, timeout: float = 10.0) -> None:
    """Press Arm until it is taken, as a user does: a robot (a sim-server) just started, or under
    a loaded machine, can fall silent past the fault age once more, and Arm is then refused."""
    refusals = []

    def pressed() -> bool:
        try:
            session.arm()
            return True
        except ValueError as e:
            refusals.append(str(e))
            return False
    assert wait(pressed, timeout=timeout, every=0.05), refusals[-3:]
    assert all(r.startswith("cannot arm") for r in refusals), refusals[-3:]


def test_generated_python_matches_the_lcm_files(tmp_path):
    gen = shutil.which("lcm-gen", path=str(Path(sys.executable).parent)) or shutil.which("lcm-gen")
    assert gen, "lcm-gen (from the lcm package) is needed"
    subprocess.run([gen, "-p", "--ppath", str(tmp_path), *sorted(map(str, TYPES.glob("*.lcm")))], check=True)
    committed = TYPES.parent / "reflexviz_lcm"
    names = sorted(p.name for p in (tmp_path / "reflexviz_lcm").glob("*.py"))
    assert names == sorted(p.name for p in committed.glob("*.py"))
    for name in names:
        assert filecmp.cmp(tmp_path / "reflexviz_lcm" / name, committed / name, shallow=False), \
            f"{name} differs from lcm-gen's output: regenerate with lcm-gen -p --ppath reflexviz/backends"


class RobotSide:
    """A minimal robot adapter in a thread: fresh state and tactile at 200 Hz while ``live``."""

    def __init__(self, s: BridgeSettings, q):
        self.s, self.q = s, np.asarray(q, dtype=float)
        self.lc = lcm.LCM(s.url)
        self.live = threading.Event()
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        clock = Deadline(max_lag=0.1)  # 200 Hz on average, as a robot's sensor
        while not self._stop.is_set():
            if self.live.is_set():
                self.lc.publish(self.s.channel(STATE), state_msg(self.q).encode())
                self.lc.publish(self.s.channel(TACTILE), tactile_msg().encode())
            clock.wait(0.005)

    def close(self):
        self._stop.set()
        self.thread.join()


@pytest.fixture()
def bridge(robot):
    s = settings()
    hw = HardwareBackend(robot.spec, robot, s)
    lc = lcm.LCM(URL)
    commands = []
    lc.subscribe(s.channel(COMMAND), lambda _c, data: commands.append(joint_command_t.decode(data)))
    side = RobotSide(s, robot.spec.home)
    yield hw, lc, s, commands, side
    side.close()
    hw.close()


def test_bad_messages_are_dropped_counted_and_never_used_and_late_ones_superseded(bridge, robot):
    hw, lc, s, _, _ = bridge
    home = robot.spec.home
    good = state_msg(home)
    lc.publish(s.channel(STATE), good.encode())
    assert wait(lambda: hw.received == 1)
    bad = [
        b"\x00garbage",                                   # undecodable
        good.encode()[:-7],                               # truncated
        state_msg(np.full(15, np.nan)).encode(),          # NaN
        state_msg(home[:7]).encode(),                     # wrong size
        state_msg(home + np.r_[np.zeros(8), 2.0, np.zeros(6)]).encode(),  # a finger far past its limit
    ]
    late = state_msg(home + 0.1, utime=good.utime - 1000)  # reordered by the network: older than the newest
    t = tactile_msg()
    t.probability = [1.5, 0.0]
    bad_tactile = [t.encode(), tactile_msg(3).encode(), b"\x01\x02"]
    for data in bad:
        lc.publish(s.channel(STATE), data)
    for data in bad_tactile:
        lc.publish(s.channel(TACTILE), data)
    lc.publish(s.channel(STATE), late.encode())
    assert wait(lambda: hw.malformed_total == len(bad) + len(bad_tactile) and hw.superseded == 1), dict(hw.malformed)
    assert hw.received == 1
    np.testing.assert_array_equal(hw.display().q, home)  # still the one good state: the late one is not used
    reasons = " ".join(hw.malformed)
    for word in ("undecodable", "NaN", "joints, the robot has", "outside its limits", "probability"):
        assert word in reasons
    status = hw.status()
    assert (status.superseded, status.malformed) == (1, len(bad) + len(bad_tactile))


def test_nothing_moves_until_armed_then_commands_are_clamped_and_estop_holds(bridge, robot):
    hw, lc, s, commands, side = bridge
    home = robot.spec.home
    side.live.set()
    assert wait(lambda: hw.status().link_ok)
    assert hw.status().state is SafetyState.DISARMED
    hw.apply(Command(0.0, np.full(15, 0.5)))
    assert hw.published == 0  # disarmed: silent
    hw.arm()
    wild = np.r_[np.full(7, 50.0), np.full(8, -50.0)]
    hw.apply(Command(0.0, wild))
    assert wait(lambda: (lc.handle_timeout(10) or True) and len(commands) == 1)
    assert commands[0].seq == 0  # the first command this side published: nothing went out disarmed
    cmd = commands[0]
    vmax = robot.spec.velocity_limits
    assert np.all(np.abs(cmd.qdot_des) <= vmax + 1e-12) and hw.clamped == 1
    assert np.all(np.asarray(cmd.q_des) >= robot.q_min) and np.all(np.asarray(cmd.q_des) <= robot.q_max)
    hw.apply(Command(0.0, np.full(15, np.nan)))  # a NaN command leaves as zero velocity
    assert wait(lambda: (lc.handle_timeout(10) or True) and len(commands) == 2)
    assert np.all(np.asarray(commands[1].qdot_des) == 0)
    hw.estop()
    assert hw.published == 3 and hw.status().state is SafetyState.ESTOPPED  # the zero command is out already
    published = hw.published
    hw.apply(Command(0.0, np.full(15, 0.5)))  # stopped: the control loop's commands are not sent
    assert wait(lambda: (lc.handle_timeout(10) or True) and len(commands) >= 6)  # the gate's, every period
    assert all(np.all(np.asarray(c.qdot_des) == 0) and np.allclose(c.q_des, home) for c in commands[2:])
    seqs = [c.seq for c in commands]
    assert seqs == list(range(len(seqs))) and hw.published >= published


class ManualClock:
    """A monotonic clock that moves only when the test says (the backend's arrivals, ages and watchdog read it)."""

    def __init__(self):
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now

    def advance(self, dt: float) -> None:
        self.now += dt


def speaks(hw: HardwareBackend, lc: lcm.LCM, s: BridgeSettings, q: np.ndarray) -> None:
    """The robot's side publishes one state (at ``q``) and one tactile sample; until ``hw`` has both."""
    n = hw.received
    lc.publish(s.channel(STATE), state_msg(q).encode())
    lc.publish(s.channel(TACTILE), tactile_msg().encode())
    assert wait(lambda: hw.received == n + 2)


def test_stale_input_holds_still_and_lost_input_faults(robot, collision):
    """On an injected clock: input older than the hold age holds a tick (counted, not a fault);
    older than the fault age by the silence watched, the link is lost and the armed robot faults;
    a tick that came late (this side was not running) does not count that time as watched."""
    s, clock = settings(), ManualClock()
    hw = HardwareBackend(robot.spec, robot, s, clock=clock)
    lc = lcm.LCM(URL)
    commands = []
    lc.subscribe(s.channel(COMMAND), lambda _c, data: commands.append(joint_command_t.decode(data)))

    def robot_speaks() -> None:
        speaks(hw, lc, s, robot.spec.home)

    try:
        robot_speaks()
        hw.arm()
        loop = Loop(hw, ReflexController(robot, collision))
        assert hw.check_watchdog() is None and loop.tick().observation is not None
        clock.advance(4 * hw.control_period)  # older than the hold age (2 periods), not the fault age
        holds = hw.holds
        assert hw.check_watchdog() is None
        tick = loop.tick()
        assert tick.observation is None and hw.holds == holds + 1  # held, counted, not a fault
        assert hw.status().state is SafetyState.ARMED
        held = hw.seq - 1
        assert wait(lambda: (lc.handle_timeout(10) or True) and any(c.seq == held for c in commands))
        assert np.all(np.asarray(commands[-1].qdot_des) == 0)  # the held tick commanded zero velocity
        clock.advance(hw.fault_age_s)
        assert hw.check_watchdog() is None  # a tick that came late: this side was not running, not watching
        watched = 0.0
        while hw.check_watchdog() is None:  # ticks on time, watching
            clock.advance(hw.control_period)
            watched += hw.control_period
            assert watched <= hw.fault_age_s + hw.control_period
        reason = hw.fault_reason
        assert "ms old (limit 100 ms)" in reason
        status = hw.status()
        assert status.state is SafetyState.FAULT and not status.link_ok and status.reason == reason
        assert "re-arm" in status.refusal()
        with pytest.raises(ValueError, match="cannot arm"):
            hw.arm()
        robot_speaks()  # the link recovers by itself; the fault waits for a re-arm
        assert hw.status().link_ok and hw.status().state is SafetyState.FAULT
        hw.arm()
        assert hw.status().state is SafetyState.ARMED
    finally:
        hw.close()


@contextmanager
def receive_thread_held_up(hw: HardwareBackend):
    """The backend's receive thread held up inside its first decode from here (it reads the robot
    model there) until the block ends: the robot's messages wait in LCM's queue meanwhile."""
    gate = threading.Event()
    real = hw.transport.robot

    class HeldUp:
        def __getattr__(self, name):
            if threading.current_thread().name == "reflexviz-lcm":
                gate.wait()
            return getattr(real, name)

    hw.transport.robot = HeldUp()
    try:
        yield
    finally:
        gate.set()
        hw.transport.robot = real


def test_a_tick_on_the_sample_held_reads_it_at_the_stamp_it_arrived(robot):
    """On an injected clock: the readings carry their message's arrival, the observation the
    tick's time; a tick with no new sample reads the held one at its old stamp (so the stability
    estimate does not average it twice), the next sample a newer one."""
    s, clock = settings(), ManualClock()
    hw = HardwareBackend(robot.spec, robot, s, clock=clock)
    lc = lcm.LCM(URL)

    def robot_speaks() -> None:
        speaks(hw, lc, s, robot.spec.home)

    try:
        robot_speaks()
        first = hw.observe()
        clock.advance(hw.control_period)  # a period on, no new sample: the held one
        held = hw.observe()
        assert held.stamp == pytest.approx(first.stamp + hw.control_period)
        assert [r.stamp for r in held.tactile] == [r.stamp for r in first.tactile]
        assert all(r.stamp <= first.stamp for r in first.tactile)
        robot_speaks()
        assert all(r.stamp > f.stamp for r, f in zip(hw.observe().tactile, first.tactile))
    finally:
        hw.close()


def test_messages_waiting_for_a_late_receive_thread_are_not_a_lost_link(robot):
    """On a busy machine the receive thread can be kept from running (the CPU, the GIL) while the
    robot goes on publishing: the input is then stale and the ticks hold, but the link is not lost
    and nothing faults; once the thread runs again the input is fresh. A robot that stops is lost.
    (On an injected clock: the ticks' time passes as the test says.)"""
    s, clock = settings(), ManualClock()
    hw = HardwareBackend(robot.spec, robot, s, clock=clock)
    side = RobotSide(s, robot.spec.home)

    def tick_watching() -> str | None:  # one period later, on time
        clock.advance(hw.control_period)
        return hw.check_watchdog()

    try:
        side.live.set()
        assert wait(lambda: hw.status().link_ok)
        hw.arm()
        with receive_thread_held_up(hw):
            assert wait(hw.link.behind)  # the robot's messages wait in LCM's queue
            for _ in range(round(2 * hw.fault_age_s / hw.control_period)):  # ticks on time, watching
                assert tick_watching() is None
            holds = hw.holds
            assert hw.observe() is None and hw.check_watchdog() is None  # stale: held (counted), not a fault
            status = hw.status()
            assert hw.holds == holds + 1 and status.tactile_age_s > hw.fault_age_s
            assert status.state is SafetyState.ARMED and status.link_ok
        assert wait(lambda: hw.observe() is not None)  # taken: fresh again
        assert hw.check_watchdog() is None and hw.status().state is SafetyState.ARMED
        side.live.clear()
        assert wait(lambda: tick_watching() is not None, timeout=5.0)  # a robot that stopped is lost
        assert not hw.link.behind() and hw.status().state is SafetyState.FAULT
    finally:
        side.close()
        hw.close()


def test_a_stream_never_heard_is_no_link_while_messages_wait(bridge, robot):
    """A robot starting up: its messages wait for a receive thread held up before it took any.
    The link is not up until both streams have been heard (a CI run once saw link_ok, and a moment
    later 'tactile never received': the joint state had been taken, the tactile still waited)."""
    hw, lc, s, _, side = bridge
    with receive_thread_held_up(hw):
        side.live.set()
        assert wait(hw.link.behind)  # the robot's messages wait in LCM's queue
        status = hw.status()
        assert not status.link_ok and status.state is SafetyState.NO_ROBOT
        assert status.reason == "joint state never received"
    assert wait(lambda: hw.status().link_ok)
    assert hw.status().state is SafetyState.DISARMED and math.isfinite(hw.status().tactile_age_s)


def test_after_a_loss_a_sender_with_an_earlier_clock_is_heard_again(robot):
    s, clock = settings(), ManualClock()
    hw = HardwareBackend(robot.spec, robot, s, clock=clock)
    lc = lcm.LCM(URL)
    try:
        lc.publish(s.channel(STATE), state_msg(robot.spec.home).encode())
        assert wait(lambda: hw.received == 1)
        early = wall_utime() - 10_000_000  # a restarted robot whose clock runs 10 s behind
        lc.publish(s.channel(STATE), state_msg(robot.spec.home, utime=early).encode())
        assert wait(lambda: hw.superseded == 1)  # within the fault age: a late message, not used
        clock.advance(hw.fault_age_s + 0.001)
        lc.publish(s.channel(STATE), state_msg(robot.spec.home, utime=early + 1).encode())
        assert wait(lambda: hw.received == 2)
    finally:
        hw.close()


def test_each_tick_waits_for_a_new_tactile_sample_and_samples_never_read_are_counted(bridge, robot):
    """And the ticks that begin with the link up but no new sample since the last: late."""
    hw, lc, s, _, _ = bridge
    assert None is hw.wait_for_sample(0.02)  # the robot has not spoken
    t = wall_utime()
    lc.publish(s.channel(STATE), state_msg(robot.spec.home, utime=t).encode())
    lc.publish(s.channel(TACTILE), tactile_msg(utime=t).encode())
    assert None is not hw.wait_for_sample(2.0)
    assert hw.observe() is not None and hw.read_utimes == (t, t)
    assert None is hw.wait_for_sample(0.02)  # read: the next tick waits for the next sample
    lc.publish(s.channel(STATE), state_msg(robot.spec.home, utime=t + 1).encode())
    for k in range(1, 4):  # three samples arrive before the next tick
        lc.publish(s.channel(TACTILE), tactile_msg(utime=t + k).encode())
    assert wait(lambda: hw.received == 6)
    assert None is not hw.wait_for_sample(0.0)
    assert hw.observe() is not None and hw.read_utimes == (t + 1, t + 3)  # the newest; two never read
    assert hw.skipped == 2 and hw.status().skipped == 2
    assert None is hw.wait_for_sample(0.02)
    lc.publish(s.channel(STATE), state_msg(robot.spec.home, utime=t + 5).encode())
    assert wait(lambda: hw.received == 7)
    assert None is hw.wait_for_sample(0.02)  # a joint state alone is no new sample: touch paces the reflex
    assert hw.late == 0  # every tick above read a new sample
    hw.observe()  # a tick whose wait ran out: the newest sample it has is one it had read (held, if past the hold age)
    assert hw.late == 1 and hw.status().late == 1
    assert "late ticks 1 · " in counts_text(hw.status(), "normal scheduling")  # as the Safety panel shows it


def test_ticking_without_the_thread_on_a_robot_runs_on_its_samples(robot):
    """``run_until`` on a robot paces as the control thread does: a tick per sample as it comes."""
    s = settings()
    side = RobotSide(s, robot.spec.home)
    side.live.set()
    try:
        with closing(Session.on_robot(record_dir=None, bridge=s)) as session:
            read = []
            session.on_frame(lambda _frame: read.append(session.backend.read_utimes[1]))
            assert session.run_until(lambda _frame: len(read) >= 100, 5.0)
    finally:
        side.close()
    fresh = on_new_samples(read).sum()
    assert fresh >= 0.8 * len(read), (fresh, len(read))  # a new sample at (nearly) every tick


def test_the_sender_time_stamp_check_is_optional(robot):
    s = replace(settings(), check_latency=True)
    hw = HardwareBackend(robot.spec, robot, s)
    lc = lcm.LCM(URL)
    try:
        for k in range(3):  # fresh arrivals, stamped 150 ms ago
            lc.publish(s.channel(STATE), state_msg(robot.spec.home, utime=wall_utime() - 150_000 + k).encode())
            lc.publish(s.channel(TACTILE), tactile_msg(utime=wall_utime() - 150_000 + k).encode())
        assert wait(lambda: hw.received == 6)
        assert not hw.status().link_ok and hw.observe() is None
        with pytest.raises(ValueError, match="cannot arm: joint state 1[5-9][0-9] ms old"):
            hw.arm()
    finally:
        hw.close()


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="counts the process's threads in /proc")
def test_closing_a_backend_ends_its_threads_even_frozen_out_of_the_collector(robot):
    """LCM's socket thread wakes for every message on the group (any channel): one left behind by a
    closed backend, frozen out of the collector at real-time priority, takes the CPU from the next."""
    threads = lambda: len(os.listdir("/proc/self/task"))
    before = threads()
    for priority in (0, 20):  # 20: prioritise freezes the backend out of the collector
        hw = HardwareBackend(robot.spec, robot, replace(settings(), priority=priority))
        assert threads() >= before + 2  # the receive thread and LCM's socket thread
        hw.close()
        assert wait(lambda: threads() == before), (priority, threads(), before)


def test_hold_age_must_be_below_the_fault_age(robot):
    with pytest.raises(ValueError, match="hold age"):
        HardwareBackend(robot.spec, robot, replace(settings(), hold_age_periods=20.0, fault_age_ms=50.0))


@contextmanager
def stopped_at_exit(process: subprocess.Popen, sig: int = signal.SIGTERM):
    """``process``, signalled and waited for when the block ends, however it ends (a CPU hog or a
    sim-server left running by a test that failed early would load every test after it)."""
    try:
        yield process
    finally:
        if process.poll() is None:
            process.send_signal(sig)
            process.wait(timeout=10)


def _sim_server(s: BridgeSettings, *extra: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "reflexviz.cli", "sim-server", "--bridge.url", s.url, "--bridge.channel-prefix",
           s.channel_prefix, *extra]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


@pytest.fixture()
def hardware_session(tmp_path):
    s = settings()
    with stopped_at_exit(_sim_server(s, "--yaw", "20")) as server, \
            closing(Session.on_robot(record_dir=tmp_path, bridge=s)) as session:
        session.start()
        assert wait(lambda: session.safety.status().link_ok, timeout=30), "the sim-server never answered"
        yield session, server


@pytest.mark.slow
def test_cfgd_grasp_across_processes(hardware_session):
    session, server = hardware_session
    with pytest.raises(ValueError, match="disarmed: press Arm"):
        session.reach(target=np.array([0.5, 0.0, 0.05]))
    arm(session)
    with pytest.raises(ValueError, match="object's position is unknown"):
        session.reach()
    with pytest.raises(ValueError, match="robot"):
        session.set_object(np.array([0.5, 0.0, 0.05]))
    session.reach(target=np.array([0.5, 0.0, 0.05]))
    assert wait(lambda: session.frame.phase is Phase.HOLDING, timeout=30), (session.frame.phase, session.frame.message,
                                                                          session.frame.safety)
    assert session.frame.safety.malformed == 0
    assert session.flush_logs()  # the log is written on a thread of its own
    log = session.logs[-1]
    _, ticks, _ = read_log(log)
    lift = next(t for t in ticks if t["phase"] == "lifting")
    assert np.degrees(np.mean(lift["angles"])) < 10.0


@pytest.mark.slow
def test_a_close_on_nothing_on_a_robot_ends_idle_and_its_status_says_so(hardware_session):
    """From home the fingers close on air: the controller says so, opens the fingers and stops,
    and an independent subscriber of the status channel hears the outcome (it used to stay in
    CLOSING, saying nothing)."""
    session, _ = hardware_session
    s = session.backend.settings
    heard: list[controller_status_t] = []
    lc = lcm.LCM(URL)
    lc.subscribe(s.channel(STATUS), lambda _c, data: heard.append(controller_status_t.decode(data)))
    arm(session)
    session.grasp()
    end = time.monotonic() + 30
    while time.monotonic() < end and not any(m.mode == "idle" and m.outcome for m in heard):
        lc.handle_timeout(50)
    told = [m for m in heard if m.outcome]
    assert told and told[-1].mode == "idle" and told[-1].outcome == "closed_on_nothing", [m.mode for m in heard[-5:]]
    assert told[0].mode == "releasing" and told[0].reason.startswith("closed on nothing at t = ")
    assert wait(lambda: session.frame.phase is Phase.IDLE and session.frame.info.outcome == "closed_on_nothing")


def test_killing_the_sim_server_faults_within_the_fault_age_and_the_link_recovers_by_itself(hardware_session):
    session, server = hardware_session
    hw = session.safety
    faults: list[tuple[float, float]] = []  # (time, how long the app had not been running by then)
    session.on_frame(lambda f: f.phase is Phase.FAULT and faults.append((f.time, hw.absent_s)))  # control thread
    arm(session)
    session.reach(target=np.array([0.5, 0.0, 0.05]))
    assert wait(lambda: session.frame.phase in (Phase.CLOSING, Phase.ADJUSTING), timeout=30)
    server.send_signal(signal.SIGKILL)
    killed, absent = hw.time, hw.absent_s
    server.wait(timeout=5)
    assert wait(lambda: session.frame.phase is Phase.FAULT, timeout=2.0), session.frame.phase
    (faulted, absent_then), watched = faults[0], hw.fault_age_s + 4 * hw.control_period
    assert faulted - killed <= watched + (absent_then - absent)  # the last message came before the kill
    assert session.controller.state.reason.startswith("watchdog: ") and "ms old" in session.frame.safety.reason
    last = hw.last_command
    assert last is not None and np.all(np.asarray(last.qdot_des) == 0)
    status = session.frame.safety
    assert status.state is SafetyState.FAULT and not status.link_ok
    assert "data-link='lost'" in link_html(status)  # the indicator is red
    with pytest.raises(ValueError, match="cannot arm"):
        session.arm()
    with pytest.raises(ValueError, match="re-arm"):
        session.grasp()
    restarted = _sim_server(session.backend.settings, "--yaw", "20")
    try:
        assert wait(lambda: session.frame.safety.link_ok, timeout=30), "the link did not come back"
        assert "data-link='up'" in link_html(session.frame.safety)
        assert session.frame.safety.state is SafetyState.FAULT  # the fault waits for a re-arm
        arm(session)
        assert wait(lambda: session.frame.safety.state is SafetyState.ARMED and session.frame.phase is Phase.IDLE)
    finally:
        restarted.terminate()
        restarted.wait(timeout=10)


@pytest.mark.slow
def test_thirty_seconds_of_grasps_through_jitter_on_a_busy_machine_never_fault(tmp_path):
    """10 ms of jitter reorders the robot's messages and a CPU hog takes a core: stale input
    holds a tick now and then, but nothing faults and every grasp reaches holding."""
    from reflexviz.bench import repeated_grasps

    s = settings()
    states = []
    with stopped_at_exit(_sim_server(s, "--jitter-ms", "10", "--yaw", "20")), \
            stopped_at_exit(subprocess.Popen([sys.executable, "-c", "while True: pass"]), signal.SIGKILL), \
            closing(Session.on_robot(record_dir=None, bridge=s)) as session:
        session.on_frame(lambda f: states.append(f.safety.state))
        session.start()
        assert wait(lambda: session.frame.safety.link_ok, timeout=30), "the sim-server never answered"
        grasps = repeated_grasps(session, 30.0)
        status = session.frame.safety
    assert SafetyState.FAULT not in states, status
    assert len(grasps) >= 3 and all(grasps), grasps
    assert status.superseded > 100  # the jitter reordered messages: superseded, not malformed
    assert status.malformed == 0


@pytest.mark.slow
def test_soak_thirty_seconds_loses_no_log_entries_and_stays_inside_the_limits(hardware_session, robot):
    session, server = hardware_session
    s = session.backend.settings
    commands = []
    listener = LcmLink(URL)  # its own receive thread, at real-time priority as the robot's would be
    listener.subscribe(s.channel(COMMAND), lambda data: commands.append(joint_command_t.decode(data)))
    listener.start(priority=s.priority)
    stepped, read = [], []  # every observation the controller stepped on; each tick's tactile sample
    session.loop.observers.append(lambda tick: tick.observation is not None and stepped.append(tick.observation.stamp))
    session.on_frame(lambda _frame: read.append(session.backend.read_utimes[1]))
    arm(session)
    session.reach(target=np.array([0.5, 0.0, 0.05]))
    assert wait(lambda: len(session.logs) == 1)
    start = time.monotonic()
    tuned = False
    while time.monotonic() - start < 30.0:
        time.sleep(0.02)
        if not tuned and time.monotonic() - start > 1.0:  # during the episode's recording
            session.set_param("adjust_speed", 0.0018)
            tuned = True
    session.close()
    last = session.backend.last_command.seq  # the listener hears through the session's last command
    wait(lambda: commands[-1].seq >= last, timeout=2)  # (bounded: multicast on loopback may lose that one)
    listener.close()
    vmax = robot.spec.velocity_limits
    assert len(commands) > 0.9 * 30 * 200  # 200 Hz for 30 s, give or take scheduling
    q_des = np.array([c.q_des for c in commands])
    qdot = np.array([c.qdot_des for c in commands])
    assert np.all(np.abs(qdot) <= vmax + 1e-12)
    assert np.all(q_des >= robot.q_min - 1e-12) and np.all(q_des <= robot.q_max + 1e-12)
    seqs = [c.seq for c in commands]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    assert seqs[-1] - seqs[0] + 1 - len(seqs) <= 0.001 * len(seqs)  # (multicast on loopback may lose a rare one)
    assert session.flush_logs()
    header, ticks, events = read_log(session.logs[-1])
    assert header["backend"] == "lcm"
    stamps = [t["t"] for t in ticks]
    assert np.all(np.diff(stamps) > 0)
    episode = [t for t in stepped if stamps[0] <= t <= stamps[-1]]
    assert stamps == episode  # every step of the episode is in the log, in order (a held tick steps nothing)
    fresh = on_new_samples(read).sum()  # ticks on a sample no tick had read
    assert fresh >= 0.9 * len(read)  # the robot's sensor paces the loop: a tick per sample
    assert events[-1].get("closed") == "held"  # the recording ends with its episode, into the hold
    assert sum("params" in e for e in events) >= 1  # tuning is recorded with its time
    for t in ticks:
        assert np.all(np.abs(np.asarray(t["qdot_cmd"], dtype=float)) <= vmax + 1e-12)


def test_the_app_on_hardware_tells_the_safety_state_and_reaches_a_target_it_sets(robot):
    from reflexviz.app.app import App

    s = settings()
    session = Session.on_robot(record_dir=None, bridge=s)
    app = App(session, port=8700)
    try:
        assert app.hardware and not app.object_gizmo.visible and app.reach_target is not None
        frame = session.tick()
        assert frame.safety.state is SafetyState.NO_ROBOT and "joint state never received" in frame.safety.reason
        app.render()
        assert "data-safety='no robot'" in app.banner.content and "no robot" in app.readout.content
        app.safety_panel.btn_arm.value = True
        assert "cannot arm" in app.message.content
        app.btn_grasp.value = True
        assert "Refused" in app.message.content and "no robot" in app.message.content
        side = RobotSide(s, robot.spec.home)
        side.live.set()
        assert wait(lambda: session.tick().safety.link_ok)
        app.render()
        app.safety_panel.update(session.frame)  # (the render thread does, every third frame)
        assert "data-safety" not in app.banner.content and "data-state='disarmed'" in app.safety_panel.state.content
        app.btn_reach.value = True
        assert "disarmed: press Arm" in app.message.content
        app.safety_panel.btn_arm.value = True
        assert session.tick().safety.state is SafetyState.ARMED
        np.testing.assert_allclose(app.reach_target.marker.position, [0.5, 0.0, 0.05])  # the scene's box centre
        target = session.frame.tip_x.mean(axis=0) + np.array([0.0, 0.0, 0.05])
        app.reach_target.field.value = tuple(target)  # typed: the marker follows
        np.testing.assert_allclose(app.reach_target.marker.position, target)
        app.btn_reach.value = True
        assert wait(lambda: session.tick().phase is Phase.REACHING)  # (a tick with stale input holds, and waits)
        np.testing.assert_allclose(session.controller.state.reach_target, target)
        app.safety_panel.btn_estop.value = True
        assert wait(lambda: session.tick().phase is Phase.IDLE)
        frame = session.frame
        assert frame.safety.state is SafetyState.ESTOPPED
        app.render()
        assert "data-safety='e-stopped'" in app.banner.content and "E-STOP" in app.banner.content
        app.btn_grasp.value = True
        assert "e-stopped" in app.message.content and session.tick().phase is Phase.IDLE
        side.close()
    finally:
        app.close()
        session.close()


def robot_log(path, robot, each=None, ticks: int = 20, s: BridgeSettings | None = None):
    """An open ``lcm.EventLog`` as lcm-logger writes a robot's channels (``s``'s, else a test's
    own): per 5 ms tick, the joint state (the home posture plus 1 mrad a tick) and a tactile
    sample (``each(log, utime)`` adds more); with its first utime."""
    s = settings() if s is None else s
    log = lcm.EventLog(str(path), "w")
    t0 = wall_utime()
    for k in range(ticks):
        utime = t0 + 5000 * k
        log.write_event(utime, s.channel(STATE), state_msg(robot.spec.home + 0.001 * k, utime=utime).encode())
        log.write_event(utime + 100, s.channel(TACTILE), tactile_msg(utime=utime).encode())
        if each is not None:
            each(log, utime)
    return log, t0


def test_an_lcm_log_of_the_robots_channels_opens_as_an_episode(tmp_path, robot):
    """lcm.EventLog writes the file format lcm-logger writes: joint state and tactile only, one tick per state."""
    from reflexviz.recording import Recording

    s, path = settings(), tmp_path / "robot.lcmlog"
    log, t0 = robot_log(path, robot, lambda log, utime: log.write_event(utime + 200, "OTHER_TOOL_CHANNEL", b"not ours"), s=s)
    log.write_event(t0 + 200_000, s.channel(STATE), b"\x00garbage")
    log.close()
    rec = Recording.load(path)
    assert len(rec.t) == 20 and set(rec.phase) == {"idle"} and rec.header["backend"] == "lcm"
    np.testing.assert_allclose(rec.t - rec.t[0], 0.005 * np.arange(20), atol=1e-6)
    np.testing.assert_allclose(rec.q[-1], robot.spec.home + 0.019)
    assert np.all(np.isnan(rec.qdot_cmd)) and np.all(np.isnan(rec.angles))  # no command, no contact recorded
    two = tmp_path / "two.lcmlog"
    log = lcm.EventLog(str(two), "w")
    for prefix in ("A_", "B_"):
        log.write_event(t0, prefix + STATE, state_msg(robot.spec.home).encode())
    log.close()
    from reflexviz.log import LogError

    with pytest.raises(LogError, match="2 robots"):
        Recording.load(two)


def test_a_status_in_an_lcm_log_is_paired_with_the_state_and_tactile_its_step_read(tmp_path, robot):
    """The messages a period's step read came before its status, but newer ones may have come in
    between: the tick takes the ones the status names; a held period's status names none."""
    from reflexviz.recording import Recording

    s = settings()
    path = tmp_path / "paired.lcmlog"
    log = lcm.EventLog(str(path), "w")
    t0 = wall_utime()
    touching = touching_msg([[0.01, 0.0, 0.0], [-0.01, 0.0, 0.0]], utime=t0)
    status = controller_status_t()
    status.mode, status.state_utime, status.tactile_utime = "adjusting", t0, t0  # read the first sample
    held = controller_status_t()
    held.mode = "adjusting"  # read nothing (0, 0)
    for k, (channel, msg) in enumerate([(STATE, state_msg(robot.spec.home, utime=t0)), (TACTILE, touching),
                                        (STATE, state_msg(robot.spec.home + 0.01, utime=t0 + 5000)),
                                        (TACTILE, tactile_msg(utime=t0 + 5000)), (STATUS, status), (STATUS, held)]):
        log.write_event(t0 + 100 * k, s.channel(channel), msg.encode())
    log.close()
    rec = Recording.load(path)
    np.testing.assert_array_equal(rec.q[0], robot.spec.home)
    assert np.all(rec.probability[0] == 1.0)
    np.testing.assert_array_equal(rec.q[1], robot.spec.home + 0.01)  # the newest
    assert np.all(rec.probability[1] == 0.0)


def test_a_contact_lost_while_adjusting_replays_held_at_its_last_direction(tmp_path, robot):
    """The controller rides out a short contact loss while adjusting at the finger's last contact
    direction on the tip: the LCM log's replay reads that tick so too (it used to read the lost
    finger as no contact, and the angles as unknown); a loss while closing is no contact."""
    from reflexviz.recording import Recording

    s = settings()
    path = tmp_path / "held.lcmlog"
    log = lcm.EventLog(str(path), "w")
    t0 = wall_utime()
    touching = touching_msg([[0.0, 0.01, 0.0], [0.0, -0.01, 0.0]], utime=t0)
    lost = tactile_msg(utime=t0 + 5000)
    lost.probability = [1.0, 0.0]  # the second finger lost
    lost.point = [[0.0, 0.01, 0.0], [np.nan] * 3]
    k = 0
    for mode, tactile in [("adjusting", touching), ("adjusting", lost), ("closing", lost)]:
        state = state_msg(robot.spec.home, utime=tactile.utime)
        status = controller_status_t()
        status.mode, status.state_utime, status.tactile_utime = mode, state.utime, tactile.utime
        for channel, msg in [(STATE, state), (TACTILE, tactile), (STATUS, status)]:
            log.write_event(t0 + 100 * k, s.channel(channel), msg.encode())
            k += 1
        tactile.utime += 10_000  # the closing tick's own sample
    log.close()
    rec = Recording.load(path)
    assert rec.phase == ["adjusting", "adjusting", "closing"]
    assert np.all(np.isfinite(rec.contacts[:2])) and np.all(np.isfinite(rec.angles[:2]))
    np.testing.assert_allclose(rec.contacts[1], rec.contacts[0], atol=1e-15)  # one pose: held where it was
    np.testing.assert_allclose(rec.angles[1], rec.angles[0], atol=1e-12)
    assert np.all(np.isfinite(rec.contacts[2, 0])) and np.all(np.isnan(rec.contacts[2, 1]))
    assert np.all(np.isnan(rec.angles[2]))


@pytest.mark.slow
def test_a_grasp_recorded_with_lcm_logger_replays_and_exports(tmp_path):
    """The controller lifts on one sample of its own (the defaults: ½f below the stable threshold,
    no dwell), and the noisy sensor moves the angle by degrees from one sample to the next. Each
    period's status names the joint state and tactile message its step read, so the log's tick at
    the lift is made of the sample decided on, read again as the controller reads it — not of
    whichever sample arrived next before the status (that one was 16.7° once, against 10°)."""
    from reflexviz.app.replay import ReplayScene
    from reflexviz.cli import main
    from reflexviz.recording import Recording

    logger_exe = shutil.which("lcm-logger", path=str(Path(sys.executable).parent)) or shutil.which("lcm-logger")
    assert logger_exe, "lcm-logger (from the lcm package) is needed"
    s = settings()
    path = tmp_path / "grasp.lcmlog"
    logger = subprocess.Popen([logger_exe, "-l", s.url, "-c", f"{s.channel_prefix}.*", str(path)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, preexec_fn=ctrl_c_reaches_it)
    with stopped_at_exit(logger, signal.SIGINT):
        with stopped_at_exit(_sim_server(s, "--yaw", "20")), \
                closing(Session.on_robot(record_dir=None, bridge=s)) as session:
            session.start()
            assert wait(lambda: session.frame.safety.link_ok, timeout=30), "the sim-server never answered"
            arm(session)
            session.reach(target=np.array([0.5, 0.0, 0.05]))
            assert wait(lambda: session.frame.phase is Phase.HOLDING, timeout=30), session.frame.phase
            held = session.frame.time  # the robot's clock: 60 ticks of holding in the log
            assert wait(lambda: session.frame.time >= held + 0.3, timeout=30)
    rec = Recording.load(path)
    phases = list(dict.fromkeys(rec.phase))
    assert phases[:2] == ["idle", "reaching"] and phases[-2:] == ["lifting", "holding"], phases
    assert np.all(np.diff(rec.t) > 0) and np.all(np.isfinite(rec.q))
    lift = rec.phase.index("lifting")
    statuses = (controller_status_t.decode(e.data) for e in lcm.EventLog(str(path), "r")
                if e.channel == s.channel(STATUS))
    decided = next(m for m in statuses if m.mode == "lifting")
    params = rec.header["params"]
    assert params["stable_dwell_ms"] == 0.0
    assert rec.mean_angle_deg()[lift] < params["stable_threshold_deg"]
    assert rec.mean_angle_deg()[lift] == pytest.approx(math.degrees(decided.mean_angle), abs=1e-9)
    assert np.all(rec.probability[-1] > 0.5) and np.all(np.isfinite(rec.qdot_cmd[lift]))
    frame = ReplayScene(rec).frame(len(rec.t) - 1)
    np.testing.assert_array_equal(frame.q, rec.q[-1])
    assert main(["export", str(path), "-o", str(tmp_path / "export")]) == 0
    assert (tmp_path / "export" / "index.html").stat().st_size > 100_000
