"""``reflexviz hw``'s control process: the robot-facing loop in a process of its own, the app's end
of the channel (requests validated, numbered, answered; frames out), the app's death stopping the
robot, the control process's death shown and restarted, and a headless controller attached to."""

import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from reflexviz.backends.base import SafetyState
from reflexviz.backends.lcm_bridge import wall_utime
from reflexviz.config import BridgeSettings
from reflexviz.grasp import Phase
from reflexviz.runtime.control_process import ControlOptions, ControlProcess, serve_headless

from conftest import wait
from test_lcm import RobotSide
from test_safety_gate import Subscriber, own_url


def _settings(name: str) -> BridgeSettings:
    return BridgeSettings(url=own_url(), channel_prefix=f"{name}{os.getpid()}_")


@pytest.fixture()
def robot_side(robot):
    s = _settings("C")
    side = RobotSide(s, robot.spec.home)
    side.live.set()
    yield s
    side.close()


def _armed(control) -> None:
    def pressed() -> bool:
        try:
            control.arm()
            return True
        except ValueError:
            return False
    assert wait(pressed, timeout=20)


def test_the_control_process_answers_requests_sends_frames_and_its_death_is_shown_and_restarted(robot_side):
    s = robot_side
    sub = Subscriber(s)
    control = ControlProcess(ControlOptions(bridge=s, record_dir=None))
    control.start()
    try:
        assert wait(lambda: control.frame.safety.link_ok, timeout=30), control.frame.safety
        assert control.process.pid != os.getpid() and control.frame.safety.state is SafetyState.DISARMED
        with pytest.raises(ValueError, match="disarmed: press Arm"):  # refused there, and why
            control.reach(target=np.array([0.5, 0.0, 0.05]))
        with pytest.raises(ValueError, match="below the table top"):  # refused here, before it is sent
            control.reach(target=np.array([0.5, 0.0, -1.0]))
        with pytest.raises(ValueError, match="outside its range"):
            control.set_param("adjust_speed", -5.0)
        with pytest.raises(ValueError, match="real robot"):
            control.set_object(np.zeros(3))
        _armed(control)
        first = control.reach(target=np.array([0.5, 0.0, 0.05]))
        assert control.stop() > first  # numbered in order
        assert control.reach(target=np.array([0.5, 0.0, 0.05])) > first
        assert wait(lambda: control.frame.phase is Phase.REACHING, timeout=10)
        assert sub.until(lambda c: len(c) > 10)  # the control process commands the robot
        assert control.set_param("adjust_speed", 0.0018).adjust_speed == 0.0018
        assert wait(lambda: control.params.adjust_speed == 0.0018)  # the frames carry the parameters in force
        assert wait(lambda: control.history.recorded > 0 and len(control.history.series().t) > 0, timeout=5)
        control.process.kill()  # the control process dies
        assert wait(lambda: not control.alive, timeout=5)
        assert "control process ended" in control.frame.message and not control.frame.safety.link_ok
        with pytest.raises(ValueError, match="control process ended"):
            control.grasp()
        control.restart()
        assert wait(lambda: control.frame.safety.link_ok, timeout=30)
        assert control.frame.safety.state is SafetyState.DISARMED  # a new process: nothing moves until armed
    finally:
        control.close()
    assert control.process.exitcode == 0  # detached: it stopped the robot and exited


APP = """
import sys, time
import numpy as np
import pinocchio as pin
from reflexviz.config import BridgeSettings
from reflexviz.runtime.control_process import ControlOptions, ControlProcess

if __name__ == "__main__":
    control = ControlProcess(ControlOptions(bridge=BridgeSettings(url=sys.argv[1], channel_prefix=sys.argv[2]),
                                            record_dir=None))
    control.start()
    while True:
        try:
            control.arm()
            break
        except ValueError:
            time.sleep(0.05)
    palm = control.frame.palm
    control.move_palm(pin.SE3(palm.rotation, palm.translation + np.array([0.0, 0.0, 0.05])))  # the robot
    print(control.process.pid, flush=True)  # side stands still: the arm is commanded to move, every tick
    time.sleep(60)
"""


def test_when_the_app_dies_the_control_process_stops_the_robot_and_exits(robot_side, tmp_path):
    s = robot_side
    sub = Subscriber(s)
    script = tmp_path / "app.py"
    script.write_text(APP)
    app = subprocess.Popen([sys.executable, str(script), s.url, s.channel_prefix], stdout=subprocess.PIPE, text=True)
    try:
        child = int(app.stdout.readline())
        assert sub.until(lambda c: len(c) > 5 and _moving(c[-1]), timeout=20)  # armed, moving: commands each tick
        app.send_signal(signal.SIGSTOP)  # an app alive but stopped: the loop carries on
        try:
            n = len(sub.commands)
            assert sub.until(lambda c: len(c) > n + 40, timeout=10)  # 40 periods of commands meanwhile
        finally:
            app.send_signal(signal.SIGCONT)
        assert sub.until(lambda c: _moving(c[-1]))  # resumed, still moving
        killed = wall_utime()
        app.send_signal(signal.SIGKILL)
        app.wait(timeout=5)
        assert wait(lambda: not Path(f"/proc/{child}").exists() or _zombie(child), timeout=5), "the control process lives on"
        # gone, it sends nothing more: its last word, once heard, is the zero command (a held tick's
        # command is zero too, so only the last word tells the stop)
        assert sub.until(lambda c: c[-1].utime > killed and not _moving(c[-1])), "no zero command after the app's death"
    finally:
        if app.poll() is None:
            app.kill()


def _moving(command) -> bool:
    return bool(np.any(np.asarray(command.qdot_des) != 0))


def _zombie(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] == "Z"
    except OSError:
        return True


def test_a_headless_controller_is_attached_to_and_stops_the_robot_when_the_app_detaches(robot_side, tmp_path):
    s = robot_side
    sub = Subscriber(s)
    stop = threading.Event()
    socket = tmp_path / "controller.sock"
    server = threading.Thread(target=serve_headless, args=(ControlOptions(bridge=s, record_dir=None), socket, stop))
    server.start()
    try:
        assert wait(lambda: socket.exists() and (tmp_path / "controller.sock.key").exists())
        assert socket.stat().st_mode & 0o077 == 0  # this user's only
        for _ in range(2):  # attached, detached, attached again
            app = ControlProcess(ControlOptions(bridge=s, record_dir=None), attach=socket)
            app.start()
            assert wait(lambda: app.frame.safety.link_ok, timeout=20)
            _armed(app)
            app.move_palm(app.frame.palm)
            n = len(sub.commands)
            assert sub.until(lambda c: len(c) > n + 5)
            app.close()
            assert sub.until(lambda c: len(c) > n + 10 and not np.any(c[-1].qdot_des))  # stopped, held
    finally:
        stop.set()
        server.join(timeout=10)


def test_the_app_shows_a_control_process_as_it_shows_a_session_and_offers_a_restart(robot_side):
    from reflexviz.app.app import App

    control = ControlProcess(ControlOptions(bridge=robot_side, record_dir=None))
    app = App(control, port=8760)
    control.start()
    try:
        assert app.hardware and app.safety_panel.btn_restart is not None
        assert wait(lambda: control.frame.safety.link_ok, timeout=30)
        app.render()
        app.safety_panel.update(control.frame)
        assert "data-state='disarmed'" in app.safety_panel.state.content and not app.safety_panel.btn_restart.visible
        app.safety_panel.btn_arm.value = True
        assert wait(lambda: control.frame.safety.state is SafetyState.ARMED, timeout=5)
        app.safety_panel.btn_estop.value = True
        assert wait(lambda: control.frame.safety.state is SafetyState.ESTOPPED, timeout=5)
        control.process.kill()
        assert wait(lambda: not control.alive, timeout=5)
        app.render()
        app.safety_panel.update(control.frame)
        assert app.safety_panel.btn_restart.visible and "control process ended" in app.banner.content
        app.safety_panel.btn_restart.value = True
        assert wait(lambda: control.frame.safety.link_ok, timeout=30)
    finally:
        app.close()
        control.close()
