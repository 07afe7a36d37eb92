"""The hardware backend: the controller's observations and commands over LCM.

The robot side (a lab's adapter, or ``reflexviz sim-server``) publishes joint state and
fingertip tactile messages and executes joint commands; the protocol is in
``static/lcm-protocol.md``. Everything received is validated before use (a bad message is
dropped and counted), every command is clamped into the joint and velocity limits before
it leaves, nothing moves until the user arms, and stale or delayed input faults the
controller (zero velocity) until the user re-arms.
"""

from __future__ import annotations

import math
import threading
import time
from collections import Counter
from dataclasses import dataclass

import lcm
import mujoco
import numpy as np

from reflexviz.backends.base import Display
from reflexviz.backends.reflexviz_lcm import controller_status_t, joint_command_t, joint_state_t, tactile_t
from reflexviz.config import BridgeSettings
from reflexviz.control.signals import Command, Observation, TactileReading
from reflexviz.robot.model import RobotModel
from reflexviz.robot.scene import SceneError, SceneSpec

STATE, COMMAND, TACTILE, STATUS = "JOINT_STATE", "JOINT_COMMAND", "TACTILE", "STATUS"


def wall_utime() -> int:
    """Microseconds since the epoch: the utime convention of the protocol."""
    return time.time_ns() // 1000


class MessageError(ValueError):
    """A received message that must not be used; the text is the drop reason."""


def decode_state(data: bytes, n: int, q_min: np.ndarray, q_max: np.ndarray, margin: float) -> joint_state_t:
    try:
        msg = joint_state_t.decode(data)
    except Exception as e:  # lcm raises ValueError or struct.error on bad or short bytes
        raise MessageError(f"undecodable joint state ({type(e).__name__})") from None
    if msg.num_joints != n or len(msg.q) != n or len(msg.qdot) != n or len(msg.tau) != n:
        raise MessageError(f"joint state has {msg.num_joints} joints, the robot has {n}")
    q = np.asarray(msg.q, dtype=float)
    if not (np.isfinite(q).all() and np.isfinite(msg.qdot).all() and np.isfinite(msg.tau).all()):
        raise MessageError("joint state has NaN or infinite values")
    if np.any(q < q_min - margin) or np.any(q > q_max + margin):
        raise MessageError("joint state has a joint outside its limits")
    return msg


def decode_tactile(data: bytes, m: int) -> tactile_t:
    try:
        msg = tactile_t.decode(data)
    except Exception as e:
        raise MessageError(f"undecodable tactile message ({type(e).__name__})") from None
    if msg.num_tips != m or len(msg.probability) != m or len(msg.point) != m or len(msg.force) != m:
        raise MessageError(f"tactile message has {msg.num_tips} tips, the robot has {m}")
    p = np.asarray(msg.probability, dtype=float)
    if not np.isfinite(p).all() or np.any(p < 0) or np.any(p > 1):
        raise MessageError("tactile probability must be finite and in [0, 1]")
    point = np.asarray(msg.point, dtype=float)
    # A NaN point means "no contact"; a partly-NaN or infinite one is malformed.
    rows_ok = np.isfinite(point).all(axis=1) | np.isnan(point).all(axis=1)
    if not rows_ok.all() or not np.isfinite(np.asarray(msg.force, dtype=float)).all():
        raise MessageError("tactile point or force has invalid values")
    return msg


class LcmLink:
    """One LCM instance and the thread that dispatches its messages."""

    def __init__(self, url: str):
        try:
            self.lc = lcm.LCM(url)
        except (RuntimeError, OSError) as e:
            raise ValueError(f"cannot open LCM at {url!r}: {e}") from e
        self._running = threading.Event()
        self._thread: threading.Thread | None = None
        self._subs = []

    def subscribe(self, channel: str, handler) -> None:
        self._subs.append(self.lc.subscribe(channel, lambda _channel, data: handler(data)))

    def publish(self, channel: str, data: bytes) -> None:
        self.lc.publish(channel, data)

    def start(self) -> None:
        self._running.set()
        self._thread = threading.Thread(target=self._loop, name="reflexviz-lcm", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        while self._running.is_set():
            self.lc.handle_timeout(20)

    def close(self) -> None:
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        for s in self._subs:
            self.lc.unsubscribe(s)
        self._subs.clear()


@dataclass
class _Received:
    msg: object
    arrival: float  # time.monotonic()


class HardwareBackend:
    """A robot behind LCM, with the same interface as the MuJoCo backend."""

    realtime = True
    simulation = None  # the robot cannot see the object, and its physics is its own

    def __init__(self, scene: SceneSpec, robot: RobotModel, settings: BridgeSettings = BridgeSettings(),
                 rate_hz: float = 200.0):
        self.scene, self.robot, self.settings = scene, robot, settings
        self.control_period = 1.0 / rate_hz
        self.vmax = np.asarray(scene.velocity_limits, dtype=float)
        # A MuJoCo copy of the scene (no object: the robot cannot see it) to show the measured pose.
        try:
            self.model = mujoco.MjModel.from_xml_path(str(scene.mjcf))
        except ValueError as e:
            raise SceneError(f"{scene.mjcf}: MuJoCo could not read this scene: {e}") from e
        self.data = mujoco.MjData(self.model)
        self.qpos_adr = np.array([self.model.jnt_qposadr[self.model.joint(n).id] for n in robot.joint_names])
        self.data.qpos[self.qpos_adr] = scene.home
        mujoco.mj_kinematics(self.model, self.data)
        self._lock = threading.Lock()
        self._state: _Received | None = None
        self._tactile: _Received | None = None
        self.dropped: Counter[str] = Counter()
        self.received = 0
        self.published = 0
        self.clamped = 0
        self.seq = 0
        self.armed = False
        self.estopped = False
        self.fault_reason: str | None = None
        self.last_command: joint_command_t | None = None
        self._t0 = time.monotonic()
        self.link = LcmLink(settings.url)
        self.link.subscribe(settings.channel(STATE), self._on_state)
        self.link.subscribe(settings.channel(TACTILE), self._on_tactile)
        self.link.start()

    @property
    def safety(self) -> "HardwareBackend":
        return self

    # Receiving (LCM thread) -----------------------------------------------------------------
    def _on_state(self, data: bytes) -> None:
        r = self.robot
        self._receive(data, lambda d: decode_state(d, r.nv, r.q_min, r.q_max, self.settings.joint_margin),
                      "_state", "joint state")

    def _on_tactile(self, data: bytes) -> None:
        self._receive(data, lambda d: decode_tactile(d, self.robot.num_fingers), "_tactile", "tactile")

    def _receive(self, data: bytes, decode, slot: str, what: str) -> None:
        """Keep a decoded, valid message newer than the last one in ``slot``; drop and count the rest."""
        try:
            msg = decode(data)
            with self._lock:
                last = getattr(self, slot)
                if last is not None and msg.utime <= last.msg.utime:
                    raise MessageError(f"{what} time stamp not after the previous one")
                setattr(self, slot, _Received(msg, time.monotonic()))
                self.received += 1
        except MessageError as e:
            with self._lock:
                self.dropped[str(e)] += 1

    @property
    def dropped_total(self) -> int:
        return sum(self.dropped.values())

    # Backend interface ----------------------------------------------------------------------
    @property
    def time(self) -> float:
        return time.monotonic() - self._t0

    def _age_s(self, received: _Received | None, now: float) -> float:
        if received is None:
            return math.inf
        age = now - received.arrival
        if self.settings.check_latency:
            age = max(age, (wall_utime() - received.msg.utime) * 1e-6)
        return age

    def check_watchdog(self) -> str | None:
        """The reason to fault, if state or tactile input is older than the watchdog allows."""
        limit = self.settings.watchdog_periods * self.control_period
        now = time.monotonic()
        with self._lock:
            state, tactile = self._state, self._tactile
        for name, rec in (("joint state", state), ("tactile", tactile)):
            age = self._age_s(rec, now)
            if age > limit:
                what = "never received" if rec is None else f"{1e3 * age:.0f} ms old (limit {1e3 * limit:.0f} ms)"
                return f"{name} {what}"
        return None

    def observe(self) -> Observation | None:
        """The newest valid state and tactile readings, or None before the robot has spoken."""
        with self._lock:
            state, tactile = self._state, self._tactile
        if state is None:
            return None
        msg = state.msg
        stamp = self.time
        m = self.robot.num_fingers
        if tactile is None:
            readings = tuple(TactileReading.none(stamp) for _ in range(m))
        else:
            t = tactile.msg
            readings = tuple(
                TactileReading(stamp, float(t.probability[i]), np.asarray(t.point[i], dtype=float),
                               float(np.linalg.norm(t.force[i]))) for i in range(m))
        return Observation(stamp, np.asarray(msg.q, dtype=float), np.asarray(msg.qdot, dtype=float), readings)

    def _state_q(self) -> tuple[np.ndarray | None, float]:
        with self._lock:
            state = self._state
        if state is None:
            return None, math.inf
        return np.asarray(state.msg.q, dtype=float), self._age_s(state, time.monotonic())

    def limit_command(self, q: np.ndarray, qdot: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
        """(q_des, q̇_des, clamped): q̇ inside ±q̇_max, never carrying a joint past a limit in one
        period (a joint already past one may only return), and q_des inside the joint limits."""
        r, T = self.robot, self.control_period
        bad = qdot.shape != (r.nv,) or not np.isfinite(qdot).all()
        v = np.zeros(r.nv) if bad else np.clip(qdot, -self.vmax, self.vmax)
        v = np.clip(v, np.minimum((r.q_min - q) / T, 0.0), np.maximum((r.q_max - q) / T, 0.0))
        q_des = np.clip(q + v * T, r.q_min, r.q_max)
        clamped = bad or not np.array_equal(v, qdot)
        return q_des, v, bool(clamped)

    def apply(self, command: Command) -> None:
        """Publish the command if armed and fresh; zero velocity (hold) when e-stopped or faulted."""
        q, age = self._state_q()
        if q is None:
            return
        hold = self.estopped or (self.armed and self.fault_reason is not None)
        fresh = age <= self.settings.motion_max_age_periods * self.control_period
        if hold or (self.armed and not fresh):
            self._publish(q, np.zeros(self.robot.nv))
            return
        if not self.armed:
            return  # nothing is published until the user arms
        q_des, v, clamped = self.limit_command(q, np.asarray(command.qdot, dtype=float))
        self.clamped += clamped
        self._publish(q_des, v)

    def _publish(self, q_des: np.ndarray, qdot: np.ndarray) -> None:
        n = self.robot.nv
        msg = joint_command_t()
        msg.utime, msg.seq, msg.num_joints = wall_utime(), self.seq, n
        msg.q_des, msg.qdot_des = q_des.tolist(), qdot.tolist()
        msg.tau_ff = [0.0] * n
        msg.kp, msg.kd = [self.settings.kp] * n, [self.settings.kd] * n
        self.link.publish(self.settings.channel(COMMAND), msg.encode())
        self.seq += 1
        self.published += 1
        self.last_command = msg

    def advance(self) -> None:
        """Real time passes on its own; the session's loop keeps the period."""

    def reset(self) -> None:
        """A real robot cannot be put back home: it stops and is disarmed."""
        self.disarm()

    def publish_status(self, mode: str, reason: str, mean_angle: float) -> None:
        msg = controller_status_t()
        msg.utime, msg.seq, msg.mode, msg.reason = wall_utime(), self.seq, mode, reason
        msg.armed = self.armed
        msg.mean_angle = float(mean_angle)
        msg.dropped_messages, msg.clamped_commands = self.dropped_total, self.clamped
        self.link.publish(self.settings.channel(STATUS), msg.encode())

    # Safety ----------------------------------------------------------------------------------
    def arm(self) -> None:
        reason = self.check_watchdog()
        if reason is not None:
            raise ValueError(f"cannot arm: {reason}")
        self.fault_reason = None
        self.estopped = False
        self.armed = True

    def disarm(self) -> None:
        self.armed = False

    def estop(self) -> None:
        self.estopped = True
        self.armed = False

    def fault(self, reason: str) -> None:
        """Stop moving (zero velocity while armed), keep the reason until a re-arm."""
        if self.fault_reason is None:
            self.fault_reason = reason

    # View ------------------------------------------------------------------------------------
    def display(self) -> Display:
        """The measured pose on the scene model."""
        q, _ = self._state_q()
        if q is not None:
            self.data.qpos[self.qpos_adr] = q
            mujoco.mj_kinematics(self.model, self.data)
        return Display(self.model, self.data.qpos[self.qpos_adr].copy(), self.data.xpos.copy(), self.data.xquat.copy())

    def close(self) -> None:
        self.link.close()
