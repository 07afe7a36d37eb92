"""The hardware backend: the controller's observations and commands over LCM.

The robot side (a lab's adapter, or ``reflexviz sim-server``) publishes joint state and
fingertip tactile messages and executes joint commands; the protocol is in
``static/lcm-protocol.md``. Everything received is validated before use (a malformed message is
dropped and counted; one older than the newest already received is superseded, counted apart),
every command is clamped into the joint and velocity limits before it leaves, and nothing moves
until the user arms. Each tactile message starts a control tick
(:meth:`HardwareBackend.wait_for_sample`): the robot's sensor paces the loop. The watchdog tells
jitter from loss, as robot drivers do, by the age of the newest input on the receiving side's
monotonic clock: older than the hold age, the tick holds the robot still (counted); older than
the fault age, the link is lost and the controller faults (zero velocity) until the user
re-arms. A loss is a silence this side watched: the time it was not running (ticks that came
late: a stalled CPU holds the receive thread too, and what arrived meanwhile waits in the
socket) does not count, and nothing is lost while messages wait in LCM's queue for the receive
thread (the link is delivering, this side is late taking them: its threads kept from the CPU or
the GIL). Such ticks hold still.

Three parts, composed by :class:`HardwareBackend`: the :class:`Transport` (decode, validate,
stamp on arrival, the newest message of each stream), the :class:`Watchdog` (a pure function
of the streams' arrival stamps and an injected clock) and the :class:`SafetyGate` (the arm /
disarm / fault / e-stop state machine). A stopped robot — e-stopped, or faulted while armed —
is the gate's own business: the zero command goes out before ``estop`` returns, and the gate's
thread publishes it every period after, whether the control loop runs, is paused or is held up.
"""

from __future__ import annotations

import math
import select
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import lcm
import mujoco
import numpy as np

from reflexviz._realtime import above, prioritise
from reflexviz.backends.base import Display, SafetyState, SafetyStatus
from reflexviz.backends.reflexviz_lcm import controller_status_t, joint_command_t, joint_state_t, sim_reset_t, tactile_t
from reflexviz.config import BridgeSettings
from reflexviz.control.signals import Command, Observation, TactileReading
from reflexviz.robot.model import RobotModel
from reflexviz.robot.scene import SceneError, SceneSpec

STATE, COMMAND, TACTILE, STATUS, SIM_RESET = "JOINT_STATE", "JOINT_COMMAND", "TACTILE", "STATUS", "SIM_RESET"


def wall_utime() -> int:
    """Microseconds since the epoch: the utime convention of the protocol."""
    return time.time_ns() // 1000


class MessageError(ValueError):
    """A received message that must not be used; the text is the drop reason."""


def on_new_samples(read: list[int] | np.ndarray) -> np.ndarray:
    """For each tick after the first, whether it read a tactile sample no tick had read before it:
    ``read`` holds each tick's tactile utime (:attr:`HardwareBackend.read_utimes`, 0 for a held tick)."""
    r = np.asarray(read, dtype=np.int64)
    return (r[1:] > r[:-1]) & (r[:-1] > 0)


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


def observation(state: joint_state_t, tactile: tactile_t | None, stamp: float, num_tips: int,
                sampled: float | None = None) -> Observation:
    """What the controller is given from a robot's validated messages (no tactile message yet: no
    contact): the tick's ``stamp``, the readings stamped when their message arrived (``sampled``,
    on the same clock; the tick's stamp if not given), so that a tick on the sample held reads
    the earlier stamp again and the controller can tell it is no new sample."""
    sampled = stamp if sampled is None else sampled
    if tactile is None:
        readings = tuple(TactileReading.none(sampled) for _ in range(num_tips))
    else:
        readings = tuple(
            TactileReading(sampled, float(tactile.probability[i]), np.asarray(tactile.point[i], dtype=float),
                           float(np.linalg.norm(tactile.force[i]))) for i in range(num_tips))
    return Observation(stamp, np.asarray(state.q, dtype=float), np.asarray(state.qdot, dtype=float), readings)


class LcmLink:
    """One LCM instance and its own receive thread, which decodes and stamps each message as it
    arrives, apart from the control thread. LCM reads its socket on a thread of its own, started
    by the first subscription and scheduled as the thread that makes it: the subscriptions are
    made on the receive thread once it has its priority, or a busy machine delays delivery."""

    def __init__(self, url: str):
        try:
            self.lc = lcm.LCM(url)
        except (RuntimeError, OSError) as e:
            raise ValueError(f"cannot open LCM at {url!r}: {e}") from e
        self._running = threading.Event()
        self._thread: threading.Thread | None = None
        self._handlers: list[tuple[str, object]] = []
        self._subs = []
        self.scheduling = "not started"

    def subscribe(self, channel: str, handler) -> None:
        """Deliver ``channel``'s messages to ``handler(data)`` on the receive thread (from ``start``)."""
        self._handlers.append((channel, handler))

    def publish(self, channel: str, data: bytes) -> None:
        self.lc.publish(channel, data)

    def start(self, priority: int = 0) -> None:
        self._running.set()
        ready = threading.Event()
        self._thread = threading.Thread(target=self._loop, args=(priority, ready), name="reflexviz-lcm", daemon=True)
        self._thread.start()
        ready.wait()

    def _loop(self, priority: int, ready: threading.Event) -> None:
        self.scheduling = prioritise(priority)
        lc = self.lc
        for channel, handler in self._handlers:
            self._subs.append(lc.subscribe(channel, lambda _channel, data, handler=handler: handler(data)))
        ready.set()
        while self._running.is_set():
            lc.handle_timeout(20)

    def behind(self) -> bool:
        """Messages wait in LCM's queue for a running receive thread (its wake-up pipe is readable
        exactly while the queue holds a message of a subscribed channel): input is arriving, and
        this side is late taking it."""
        if self._thread is None or not self._thread.is_alive():
            return False
        return bool(select.select([self.lc.fileno()], [], [], 0)[0])

    def close(self) -> None:
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        for s in self._subs:
            self.lc.unsubscribe(s)
        self._subs.clear()
        self._handlers.clear()
        # LCM's socket thread, which wakes for every message on the group, ends with its instance:
        # let it go now. The handlers refer back to their owner, which refers to this link, a cycle
        # that only the collector would break, and never once the objects are frozen out of it.
        self.lc = None


Clock = Callable[[], float]
"""Monotonic seconds (``time.monotonic``, or a test's own)."""


@dataclass(frozen=True)
class Received:
    """A validated message as it arrived: stamped on the receiving side's monotonic clock."""

    msg: object
    arrival: float
    absent: float  # how long the receiving side had not been running, in total, at the arrival


class Transport:
    """The robot's messages in and the commands out over one :class:`LcmLink`: each message is
    decoded, validated and stamped on arrival on the receive thread; the newest valid one of each
    stream is kept (an older one is superseded, a malformed one dropped, both counted)."""

    def __init__(self, robot: RobotModel, settings: BridgeSettings, fault_age_s: float,
                 absent: Callable[[], float] = lambda: 0.0, clock: Clock = time.monotonic):
        self.robot, self.settings, self.fault_age_s = robot, settings, fault_age_s
        self._absent, self._clock = absent, clock
        self._lock = threading.Lock()
        self._arrived = threading.Condition(self._lock)  # notified with each valid tactile message
        self.state: Received | None = None
        self.tactile: Received | None = None
        self._tactile_taken = 0  # valid tactile messages kept so far
        self._tactile_read = 0  # ... of them, when the last tick read one
        self.skipped = 0  # tactile samples a newer one replaced before any tick read them
        self.malformed: Counter[str] = Counter()
        self.superseded = 0
        self.received = 0
        self.link = LcmLink(settings.url)
        self.link.subscribe(settings.channel(STATE), self.on_state)
        self.link.subscribe(settings.channel(TACTILE), self.on_tactile)

    def start(self, priority: int) -> None:
        self.link.start(priority)

    def on_state(self, data: bytes) -> None:
        r = self.robot
        self._receive(data, lambda d: decode_state(d, r.nv, r.q_min, r.q_max, self.settings.joint_margin), "state")

    def on_tactile(self, data: bytes) -> None:
        self._receive(data, lambda d: decode_tactile(d, self.robot.num_fingers), "tactile")

    def _receive(self, data: bytes, decode, slot: str) -> None:
        """Keep a valid message newer than the last one in ``slot``. An older one arrived late
        (reordered): it is superseded, not bad; but after a loss longer than the fault age any
        valid message is taken, so a restarted sender with another clock is heard again."""
        arrival = self._clock()
        try:
            msg = decode(data)
        except MessageError as e:
            with self._lock:
                self.malformed[str(e)] += 1
            return
        with self._lock:
            last = getattr(self, slot)
            if last is not None and msg.utime <= last.msg.utime and arrival - last.arrival <= self.fault_age_s:
                self.superseded += 1
                return
            setattr(self, slot, Received(msg, arrival, self._absent()))
            self.received += 1
            if slot == "tactile":
                self._tactile_taken += 1
                self._arrived.notify_all()

    def wait_for_sample(self, timeout_s: float) -> float | None:
        """Block until a tactile sample newer than the one the last tick read has arrived (its
        arrival stamp), or ``timeout_s`` has passed (None)."""
        with self._arrived:
            if self._arrived.wait_for(lambda: self._tactile_taken != self._tactile_read, timeout_s):
                return self.tactile.arrival
            return None

    def latest(self) -> tuple[Received | None, Received | None]:
        """The newest joint state and tactile message."""
        with self._lock:
            return self.state, self.tactile

    def take(self) -> tuple[Received | None, Received | None, int]:
        """For a tick: the newest joint state and tactile message, and how many tactile samples
        came since the last tick took them (those replaced before any tick read them: skipped)."""
        with self._lock:
            new = self._tactile_taken - self._tactile_read
            self.skipped += max(0, new - 1)
            self._tactile_read = self._tactile_taken
            return self.state, self.tactile, new

    def counts(self) -> tuple[int, int]:
        """(superseded, malformed)"""
        with self._lock:
            return self.superseded, sum(self.malformed.values())

    def behind(self) -> bool:
        return self.link.behind()

    def publish(self, channel: str, data: bytes) -> None:
        self.link.publish(self.settings.channel(channel), data)

    def close(self) -> None:
        self.link.close()


class Watchdog:
    """Tells jitter from loss by the streams' ages on the receiving side's clock (injected): older
    than the hold age, a tick holds still; older than the fault age by the silence this side
    watched, the link is lost. The time this side was not running (a tick more than the hold age
    after the one before: the time beyond one period) does not count as silence watched."""

    def __init__(self, period: float, hold_age_s: float, fault_age_s: float, check_latency: bool = False,
                 clock: Clock = time.monotonic, wall: Callable[[], int] = wall_utime):
        if hold_age_s >= fault_age_s:
            raise ValueError(f"the hold age ({1e3 * hold_age_s:.0f} ms) must be below the fault age "
                             f"({1e3 * fault_age_s:.0f} ms)")
        self.period, self.hold_age_s, self.fault_age_s = period, hold_age_s, fault_age_s
        self.check_latency, self.clock, self.wall = check_latency, clock, wall
        self.absent_s = 0.0  # how long this side was not running (late ticks, beyond one period), in total
        self._looked = math.nan  # when the watchdog last looked

    def look(self) -> float:
        """Once per tick: now, and the time this side was not running since the tick before added up."""
        now = self.clock()
        since, self._looked = now - self._looked, now
        if since > self.hold_age_s:
            self.absent_s += since - self.period
        return now

    def age(self, received: Received | None, now: float) -> float:
        if received is None:
            return math.inf
        age = now - received.arrival
        if self.check_latency:
            age = max(age, (self.wall() - received.msg.utime) * 1e-6)
        return age

    def lost(self, streams: Sequence[tuple[str, Received | None]], now: float,
             behind: Callable[[], bool] = lambda: False) -> str | None:
        """Why the link is lost — a stream never heard, or older than the fault age by the silence
        this side watched — or None. A stream heard before is not lost while messages wait for the
        receive thread (``behind``: they may be its fresh input); one never heard is, whatever waits
        (a robot starting up sends its joint state before its first tactile sample)."""
        for name, r in streams:
            if r is None:
                return f"{name} never received"
            age = self.age(r, now)
            if age - (self.absent_s - r.absent) > self.fault_age_s:
                if behind():
                    return None
                return f"{name} {1e3 * age:.0f} ms old (limit {1e3 * self.fault_age_s:.0f} ms)"
        return None


class SafetyGate:
    """Arm, disarm, fault and e-stop: nothing moves until armed; a fault (while armed) or an e-stop
    stops the robot until a re-arm. Stopped, the gate owns the robot's commands: ``hold()`` (the
    zero command at the measured pose) goes out at once, from the caller's thread, and then every
    ``period`` from the gate's own thread, whatever the control loop does."""

    def __init__(self, period: float, hold: Callable[[], None], priority: int = 0):
        self.period, self._hold, self.priority = period, hold, priority
        self.armed = False
        self.estopped = False
        self.fault_reason: str | None = None
        self.holds_published = 0  # zero commands the gate published (at once and every period)
        self._changed = threading.Condition()
        self._closed = False
        self._thread: threading.Thread | None = None

    @property
    def stopped(self) -> bool:
        return self.estopped or (self.armed and self.fault_reason is not None)

    @property
    def moving_allowed(self) -> bool:
        return self.armed and not self.stopped

    def state(self, lost: str | None) -> tuple[SafetyState, str]:
        """The state every view shows, and its reason, given why the link is lost (or None)."""
        if self.estopped:
            return SafetyState.ESTOPPED, ""
        if self.fault_reason is not None:
            return SafetyState.FAULT, self.fault_reason
        if lost is not None:
            return SafetyState.NO_ROBOT, lost
        return (SafetyState.ARMED if self.armed else SafetyState.DISARMED), ""

    def arm(self, lost: str | None) -> None:
        """Allow motion, clearing a fault or an e-stop; refused (ValueError) while the link is lost."""
        if lost is not None:
            raise ValueError(f"cannot arm: {lost}")
        with self._changed:
            self.fault_reason = None
            self.estopped = False
            self.armed = True

    def disarm(self) -> None:
        """No motion commands from now: a robot that was moving gets one zero command."""
        with self._changed:
            was = self.armed and not self.stopped
            self.armed = False
        if was:
            self._publish_hold()

    def estop(self) -> None:
        """Stopped, now: the zero command is published before this returns, then every period."""
        with self._changed:
            self.estopped = True
            self.armed = False
            self._changed.notify_all()
        self._publish_hold()

    def fault(self, reason: str) -> None:
        """Stop moving (zero velocity while armed, at once and every period), keep the reason until a re-arm."""
        with self._changed:
            if self.fault_reason is not None:
                return
            self.fault_reason = reason
            self._changed.notify_all()
        if self.armed:
            self._publish_hold()

    def _publish_hold(self) -> None:
        self._hold()
        self.holds_published += 1

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="reflexviz-safety", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        prioritise(self.priority)
        deadline = time.monotonic()
        while True:
            with self._changed:
                while not (self._closed or self.stopped):
                    self._changed.wait()
                    deadline = time.monotonic()
                if self._closed:
                    return
            deadline += self.period
            delay = deadline - time.monotonic()
            if delay < -self.period:  # held up: publish now and keep the period from here
                deadline, delay = time.monotonic(), 0.0
            with self._changed:
                if self._changed.wait_for(lambda: self._closed, max(delay, 0.0)):
                    return
            if self.stopped:
                self._publish_hold()

    def close(self) -> None:
        with self._changed:
            self._closed = True
            self._changed.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=1.0)


class HardwareBackend:
    """A robot behind LCM, with the same interface as the MuJoCo backend: a :class:`Transport`, a
    :class:`Watchdog` and a :class:`SafetyGate` composed."""

    realtime = True
    simulation = None  # the robot cannot see the object, and its physics is its own

    def __init__(self, scene: SceneSpec, robot: RobotModel, settings: BridgeSettings = BridgeSettings(),
                 rate_hz: float = 200.0, clock: Clock = time.monotonic):
        self.scene, self.robot, self.settings, self.clock = scene, robot, settings, clock
        self.control_period = 1.0 / rate_hz
        self.watchdog = Watchdog(self.control_period, settings.hold_age_periods * self.control_period,
                                 settings.fault_age_ms * 1e-3, settings.check_latency, clock)
        self.hold_age_s, self.fault_age_s = self.watchdog.hold_age_s, self.watchdog.fault_age_s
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
        self.late = 0  # ticks that began without a new tactile sample while the link was not lost
        self.holds = 0
        self.input_age_s = math.inf  # of the input the last tick saw (the older of state and tactile)
        self.input_sender_age_s = math.inf  # the same by the sender's stamps (true on one host's clock)
        self.read_utimes = (0, 0)  # the sender stamps of the state and tactile message the last tick read (0: held)
        self.published = 0
        self.clamped = 0
        self.seq = 0
        self.last_command: joint_command_t | None = None
        self._out = threading.Lock()  # one command at a time, in seq order (the control and the gate's thread)
        self._t0 = clock()
        self.transport = Transport(robot, settings, self.fault_age_s, lambda: self.watchdog.absent_s, clock)
        self.gate = SafetyGate(self.control_period, self._hold, settings.priority)
        self.gate.start()
        self.transport.start(above(settings.priority, 1))  # above the control thread it feeds

    @property
    def safety(self) -> "HardwareBackend":
        return self

    # The parts' counts and state, as the views and tests read them ---------------------------
    link = property(lambda self: self.transport.link)
    received = property(lambda self: self.transport.received)
    superseded = property(lambda self: self.transport.superseded)
    malformed = property(lambda self: self.transport.malformed)
    skipped = property(lambda self: self.transport.skipped)
    absent_s = property(lambda self: self.watchdog.absent_s)
    armed = property(lambda self: self.gate.armed)
    estopped = property(lambda self: self.gate.estopped)
    fault_reason = property(lambda self: self.gate.fault_reason)

    @property
    def malformed_total(self) -> int:
        return self.transport.counts()[1]

    def wait_for_sample(self, timeout_s: float) -> float | None:
        """Block until a tactile sample newer than the one the last tick read has arrived (its
        arrival stamp on :attr:`clock`), or ``timeout_s`` has passed (None). The reflex acts on touch (Sec. III): a tick runs on
        each tactile sample, with the newest joint state beside it."""
        return self.transport.wait_for_sample(timeout_s)

    # Ages and the watchdog ------------------------------------------------------------------
    @property
    def time(self) -> float:
        return self.clock() - self._t0

    def _lost(self, now: float) -> str | None:
        state, tactile = self.transport.latest()
        return self.watchdog.lost((("joint state", state), ("tactile", tactile)), now, self.transport.behind)

    def check_watchdog(self) -> str | None:
        """Once per tick: armed with the link lost, fault; the reason when that happened now, else
        None. A tick more than the hold age after the one before came late: the time beyond one
        period is time this side was not running (a stalled CPU held the receive and control
        threads alike, 100 ms in one traced run, while the robot's messages waited in the socket)."""
        now = self.watchdog.look()
        if not self.gate.armed or self.gate.fault_reason is not None:
            return None
        reason = self._lost(now)
        if reason is not None:
            self.gate.fault(reason)
        return reason

    def status(self) -> SafetyStatus:
        now = self.clock()
        state, tactile = self.transport.latest()
        lost = self._lost(now)
        shown, reason = self.gate.state(lost)
        superseded, malformed = self.transport.counts()
        return SafetyStatus(shown, reason, self.watchdog.age(state, now), self.watchdog.age(tactile, now), lost is None,
                            self.fault_age_s, self.holds, self.transport.skipped, self.late, superseded, malformed,
                            self.clamped)

    # Backend interface ----------------------------------------------------------------------
    def observe(self) -> Observation | None:
        """The newest valid state and tactile readings; None before the robot has spoken or when
        either is older than the hold age (the tick then holds still; counted while the link is
        not lost)."""
        now = self.clock()
        state, tactile, new = self.transport.take()
        age = max(self.watchdog.age(state, now), self.watchdog.age(tactile, now))
        self.input_age_s = age
        if age > self.hold_age_s:
            if self._lost(now) is None:
                self.holds += 1
                self.late += not new
            self.read_utimes = (0, 0)
            return None
        self.late += not new  # input younger than the hold age: the link is not lost
        self.input_sender_age_s = (wall_utime() - min(state.msg.utime, tactile.msg.utime)) * 1e-6
        self.read_utimes = (state.msg.utime, tactile.msg.utime)
        return observation(state.msg, tactile.msg, now - self._t0, self.robot.num_fingers, tactile.arrival - self._t0)

    def _state_q(self) -> np.ndarray | None:
        state, _ = self.transport.latest()
        return None if state is None else np.asarray(state.msg.q, dtype=float)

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
        """Publish the command if armed and not stopped (stopped, the safety gate publishes the
        zero command every period itself; disarmed, nothing is published)."""
        if not self.gate.moving_allowed:
            return
        q = self._state_q()
        if q is None:
            return
        q_des, v, clamped = self.limit_command(q, np.asarray(command.qdot, dtype=float))
        self.clamped += clamped
        with self._out:
            if self.gate.moving_allowed:  # not stopped meanwhile: a command never follows the stop
                self._publish(q_des, v)

    def _hold(self) -> None:
        """The zero command at the measured pose (the safety gate's; nothing before the robot has spoken)."""
        q = self._state_q()
        if q is not None:
            with self._out:
                self._publish(q, np.zeros(self.robot.nv))

    def _publish(self, q_des: np.ndarray, qdot: np.ndarray) -> None:
        n = self.robot.nv
        msg = joint_command_t()
        msg.utime, msg.seq, msg.num_joints = wall_utime(), self.seq, n
        msg.q_des, msg.qdot_des = q_des.tolist(), qdot.tolist()
        msg.tau_ff = [0.0] * n
        msg.kp, msg.kd = [self.settings.kp] * n, [self.settings.kd] * n
        self.transport.publish(COMMAND, msg.encode())
        self.seq += 1
        self.published += 1
        self.last_command = msg

    def advance(self) -> None:
        """Real time passes on its own; the session's loop keeps the period."""

    def reset(self) -> None:
        """A real robot cannot be put back home: it stops and is disarmed (a simulated one,
        ``reflexviz sim-server``, puts itself back on the SIM_RESET channel)."""
        self.disarm()
        msg = sim_reset_t()
        msg.utime = wall_utime()
        self.transport.publish(SIM_RESET, msg.encode())

    def publish_status(self, mode: str, reason: str, mean_angle: float, outcome: str = "") -> None:
        """This period's status, naming the joint state and tactile message its step read (by their
        utime), so that a recording of the channels pairs the status with the sample decided on."""
        msg = controller_status_t()
        msg.utime, msg.seq, msg.mode, msg.reason, msg.outcome = wall_utime(), self.seq, mode, reason, outcome
        msg.armed = self.gate.armed
        msg.mean_angle = float(mean_angle)
        msg.state_utime, msg.tactile_utime = self.read_utimes
        msg.dropped_messages, msg.clamped_commands = self.malformed_total, self.clamped
        self.transport.publish(STATUS, msg.encode())

    # Safety ----------------------------------------------------------------------------------
    def arm(self) -> None:
        self.gate.arm(self._lost(self.clock()))

    def disarm(self) -> None:
        self.gate.disarm()

    def estop(self) -> None:
        """Zero velocity published before this returns, then every period until a re-arm."""
        self.gate.estop()

    def fault(self, reason: str) -> None:
        """Stop moving (zero velocity while armed), keep the reason until a re-arm."""
        self.gate.fault(reason)

    # View ------------------------------------------------------------------------------------
    def display(self) -> Display:
        """The measured pose on the scene model."""
        q = self._state_q()
        if q is not None:
            self.data.qpos[self.qpos_adr] = q
            mujoco.mj_kinematics(self.model, self.data)
        return Display(self.model, self.data.qpos[self.qpos_adr].copy(), self.data.xpos.copy(), self.data.xquat.copy())

    def close(self) -> None:
        self.gate.close()
        self.transport.close()
