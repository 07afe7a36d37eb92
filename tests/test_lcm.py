"""The hardware bridge: message validation, arming and clamping in-process, and the whole
path across processes against ``reflexviz sim-server``. All traffic stays on this host (ttl=0)."""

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
from pathlib import Path

import lcm
import numpy as np
import pytest

from reflexviz.runtime.session import Session
from reflexviz.backends.lcm_bridge import COMMAND, STATE, TACTILE, HardwareBackend, wall_utime
from reflexviz.backends.reflexviz_lcm import joint_command_t, joint_state_t, tactile_t
from reflexviz.config import BridgeSettings
from reflexviz.control.controller import Phase
from reflexviz.control.signals import Command
from reflexviz.log import read_log

from conftest import wait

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
        self.lc = lcm.LCM(URL)
        self.live = threading.Event()
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        while not self._stop.is_set():
            if self.live.is_set():
                self.lc.publish(self.s.channel(STATE), state_msg(self.q).encode())
                self.lc.publish(self.s.channel(TACTILE), tactile_msg().encode())
            time.sleep(0.005)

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


def test_bad_messages_are_dropped_counted_and_never_used(bridge, robot):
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
        state_msg(home + 0.1, utime=good.utime - 1000).encode(),          # out of order
    ]
    t = tactile_msg()
    t.probability = [1.5, 0.0]
    bad_tactile = [t.encode(), tactile_msg(3).encode(), b"\x01\x02"]
    for data in bad:
        lc.publish(s.channel(STATE), data)
    for data in bad_tactile:
        lc.publish(s.channel(TACTILE), data)
    assert wait(lambda: hw.dropped_total == len(bad) + len(bad_tactile)), dict(hw.dropped)
    assert hw.received == 1
    obs = hw.observe()
    np.testing.assert_array_equal(obs.q, home)  # still the one good state
    reasons = " ".join(hw.dropped)
    for word in ("undecodable", "NaN", "joints, the robot has", "outside its limits", "not after", "probability"):
        assert word in reasons


def test_nothing_moves_until_armed_then_commands_are_clamped_and_estop_holds(bridge, robot):
    hw, lc, s, commands, side = bridge
    home = robot.spec.home
    side.live.set()
    assert wait(lambda: hw.check_watchdog() is None)
    hw.apply(Command(0.0, np.full(15, 0.5)))
    time.sleep(0.05)
    lc.handle_timeout(10)
    assert commands == [] and hw.published == 0  # disarmed: silent
    hw.arm()
    wild = np.r_[np.full(7, 50.0), np.full(8, -50.0)]
    hw.apply(Command(0.0, wild))
    assert wait(lambda: (lc.handle_timeout(10) or True) and len(commands) == 1)
    cmd = commands[0]
    vmax = robot.spec.velocity_limits
    assert np.all(np.abs(cmd.qdot_des) <= vmax + 1e-12) and hw.clamped == 1
    assert np.all(np.asarray(cmd.q_des) >= robot.q_min) and np.all(np.asarray(cmd.q_des) <= robot.q_max)
    hw.apply(Command(0.0, np.full(15, np.nan)))  # a NaN command leaves as zero velocity
    assert wait(lambda: (lc.handle_timeout(10) or True) and len(commands) == 2)
    assert np.all(np.asarray(commands[1].qdot_des) == 0)
    hw.estop()
    hw.apply(Command(0.0, np.full(15, 0.5)))
    assert wait(lambda: (lc.handle_timeout(10) or True) and len(commands) == 3)
    assert np.all(np.asarray(commands[2].qdot_des) == 0) and np.allclose(commands[2].q_des, home)
    assert [c.seq for c in commands] == [0, 1, 2]


def test_stale_or_delayed_input_faults_and_stops_motion(bridge, robot):
    hw, lc, s, commands, side = bridge
    home = robot.spec.home
    side.live.set()
    assert wait(lambda: hw.check_watchdog() is None)
    hw.arm()
    side.live.clear()
    time.sleep(4 * hw.control_period)  # nothing new arrives
    # No motion from a state older than 2 periods, whatever the controller asks.
    hw.apply(Command(0.0, np.full(15, 0.5)))
    assert wait(lambda: (lc.handle_timeout(10) or True) and len(commands) == 1)
    assert np.all(np.asarray(commands[0].qdot_des) == 0)
    assert "ms old" in hw.check_watchdog()
    # Delayed packets: fresh arrivals, but stamped 50 ms ago.
    for k in range(3):
        lc.publish(s.channel(STATE), state_msg(home, utime=wall_utime() - 50_000 + k).encode())
        lc.publish(s.channel(TACTILE), tactile_msg(utime=wall_utime() - 50_000 + k).encode())
    time.sleep(0.05)
    reason = hw.check_watchdog()
    assert reason is not None and "ms old" in reason
    with pytest.raises(ValueError, match="cannot arm"):
        hw.arm()


def _sim_server(s: BridgeSettings, *extra: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "reflexviz.cli", "sim-server", "--bridge.url", s.url, "--bridge.channel-prefix",
           s.channel_prefix, *extra]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


@pytest.fixture()
def hardware_session(tmp_path):
    s = settings()
    server = _sim_server(s, "--yaw", "20")
    session = Session.on_robot(record_dir=tmp_path, bridge=s)
    session.start()
    assert wait(lambda: session.safety.check_watchdog() is None, timeout=30), "the sim-server never answered"
    yield session, server
    session.close()
    if server.poll() is None:
        server.terminate()
        server.wait(timeout=10)


@pytest.mark.slow
def test_cfgd_grasp_across_processes(hardware_session):
    session, server = hardware_session
    with pytest.raises(ValueError, match="object's position is unknown"):
        session.reach()
    with pytest.raises(ValueError, match="robot"):
        session.set_object(np.array([0.5, 0.0, 0.05]))
    session.arm()
    session.reach(target=np.array([0.5, 0.0, 0.05]))
    assert wait(lambda: session.frame.phase is Phase.HOLDING, timeout=30), session.frame.phase
    assert session.safety.dropped_total == 0
    log = session.logs[-1]
    _, ticks, _ = read_log(log)
    lift = next(t for t in ticks if t["phase"] == "lifting")
    assert np.degrees(np.mean(lift["angles"])) < 10.0


def test_killing_the_sim_server_mid_grasp_faults_and_stops_motion(hardware_session):
    session, server = hardware_session
    hw = session.safety
    session.arm()
    session.reach(target=np.array([0.5, 0.0, 0.05]))
    assert wait(lambda: session.frame.phase in (Phase.CLOSING, Phase.ADJUSTING), timeout=30)
    server.send_signal(signal.SIGKILL)
    server.wait(timeout=5)
    assert wait(lambda: session.frame.phase is Phase.FAULT, timeout=2.0), session.frame.phase
    assert "watchdog" in session.frame.info.reason
    last = hw.last_command
    assert last is not None and np.all(np.asarray(last.qdot_des) == 0)
    with pytest.raises(ValueError, match="cannot arm"):
        session.arm()


@pytest.mark.slow
def test_soak_sixty_seconds_loses_no_log_entries_and_stays_inside_the_limits(hardware_session, robot):
    session, server = hardware_session
    s = session.backend.settings
    lc = lcm.LCM(URL)
    commands = []
    lc.subscribe(s.channel(COMMAND), lambda _c, data: commands.append(joint_command_t.decode(data)))
    session.arm()
    session.reach(target=np.array([0.5, 0.0, 0.05]))
    assert wait(lambda: len(session.logs) == 1)
    first_tick = session.frame.tick
    start = time.monotonic()
    rng = np.random.default_rng(0)
    while time.monotonic() - start < 60.0:
        lc.handle_timeout(20)
        if rng.random() < 0.01:
            session.set_param("adjust_speed", float(rng.uniform(0.001, 0.002)))
    ticks_seen = session.frame.tick
    session.close()
    for _ in range(20):
        lc.handle_timeout(10)
    vmax = robot.spec.velocity_limits
    assert len(commands) > 0.9 * 60 * 200  # 200 Hz for a minute, give or take scheduling
    q_des = np.array([c.q_des for c in commands])
    qdot = np.array([c.qdot_des for c in commands])
    assert np.all(np.abs(qdot) <= vmax + 1e-12)
    assert np.all(q_des >= robot.q_min - 1e-12) and np.all(q_des <= robot.q_max + 1e-12)
    seqs = [c.seq for c in commands]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    assert seqs[-1] - seqs[0] + 1 - len(seqs) <= 0.001 * len(seqs)  # (multicast on loopback may lose a rare one)
    header, ticks, events = read_log(session.logs[-1])
    assert header["backend"] == "lcm"
    stamps = np.array([t["t"] for t in ticks])
    assert np.all(np.diff(stamps) > 0)
    assert ticks_seen - first_tick - 2 <= len(ticks) <= ticks_seen  # every tick of the episode is in the log
    assert sum("params" in e for e in events) >= 1  # tuning is recorded with its time
    for t in ticks:
        assert np.all(np.abs(np.asarray(t["qdot_cmd"], dtype=float)) <= vmax + 1e-12)


def test_the_app_on_hardware_arms_only_with_a_live_robot_and_estop_is_immediate(robot):
    from reflexviz.app.app import App

    s = settings()
    session = Session.on_robot(record_dir=None, bridge=s)
    app = App(session, port=8700)
    try:
        assert app.hardware and not app.object_gizmo.visible
        assert "waiting for the robot: joint state never received" in session.tick().message
        app.btn_arm.value = True
        assert "cannot arm" in app.message.content and not session.safety.armed
        app.btn_reach.value = True
        assert "unknown" in app.message.content
        side = RobotSide(s, robot.spec.home)
        side.live.set()
        assert wait(lambda: session.safety.check_watchdog() is None)
        assert "waiting" not in session.tick().message
        app.btn_arm.value = True
        assert session.safety.armed
        app.btn_estop.value = True
        assert session.safety.estopped and not session.safety.armed
        session.tick()
        app.render()
        assert "E-STOPPED" in app.safety.content
        side.close()
    finally:
        app.close()
        session.close()
