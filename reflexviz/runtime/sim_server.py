"""``reflexviz sim-server``: the MuJoCo backend behind the LCM protocol, as its own process —
a stand-in robot, so the whole hardware path runs here without hardware.

It ticks the one :class:`~reflexviz.runtime.loop.Loop` with the remote controller as its
policy: every control period it observes the simulation, publishes joint state and tactile
readings (each after ``latency_ms`` plus up to ``jitter_ms`` of delay, each lost with
probability ``loss``), executes the newest joint command (zero velocity if none arrived for
``command_timeout_periods``: the robot side's own watchdog) and steps the physics. A message
on the SIM_RESET channel (reflexviz's Reset) puts the robot home and the object back.
"""

from __future__ import annotations

import heapq
import logging
import math
import signal
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from reflexviz._realtime import above, prioritise
from reflexviz.backends.lcm_bridge import COMMAND, SIM_RESET, STATE, TACTILE, LcmLink, wall_utime
from reflexviz.backends.mujoco_sim import MujocoSim, default_pose
from reflexviz.backends.objects import parse_object
from reflexviz.backends.reflexviz_lcm import joint_command_t, joint_state_t, tactile_t
from reflexviz.config import BridgeSettings, SensorParams
from reflexviz.control.signals import Command, Observation
from reflexviz.robot import RobotModel, load_scene
from reflexviz.runtime.loop import Loop, Tick


@dataclass(frozen=True)
class LinkQuality:
    latency_ms: float = 0.0
    jitter_ms: float = 0.0
    loss: float = 0.0

    def __post_init__(self) -> None:
        if not (0 <= self.latency_ms <= 10_000 and 0 <= self.jitter_ms <= 10_000 and 0 <= self.loss < 1):
            raise ValueError("latency and jitter must be 0–10000 ms and loss in [0, 1)")


@dataclass
class SimServer:
    settings: BridgeSettings = field(default_factory=BridgeSettings)
    scene: str | None = None
    object_spec: str = "box:0.05x0.07x0.10"
    yaw_deg: float = 0.0
    sensor: SensorParams = field(default_factory=SensorParams)
    link_quality: LinkQuality = field(default_factory=LinkQuality)
    seed: int = 0
    command_timeout_periods: float = 3.0

    def __post_init__(self) -> None:
        self.robot = RobotModel(load_scene(self.scene))
        obj = parse_object(self.object_spec)
        self.sim = MujocoSim(self.robot.spec, self.robot, obj, self.sensor, self.seed,
                             default_pose(self.robot.spec, obj, math.radians(self.yaw_deg)))
        self.rng = np.random.default_rng(self.seed)
        self._command: tuple[joint_command_t, float] | None = None
        self._lock = threading.Lock()
        self._outbox: list[tuple[float, int, str, bytes]] = []
        self._count = 0
        self.commands_received = 0
        self.commands_dropped = 0
        self._stop = threading.Event()
        self._reset = threading.Event()
        self.resets = 0
        self.link = LcmLink(self.settings.url)
        self.link.subscribe(self.settings.channel(COMMAND), self._on_command)
        self.link.subscribe(self.settings.channel(SIM_RESET), lambda _data: self._reset.set())
        self.loop = Loop(self.sim, self, [self._publish])

    def _on_command(self, data: bytes) -> None:
        n = self.robot.nv
        try:
            msg = joint_command_t.decode(data)
        except Exception:
            self.commands_dropped += 1
            return
        if msg.num_joints != n or len(msg.qdot_des) != n or not np.isfinite(msg.qdot_des).all():
            self.commands_dropped += 1
            return
        with self._lock:
            if self._command is not None and msg.seq <= self._command[0].seq:
                self.commands_dropped += 1
                return
            self._command = (msg, time.monotonic())
            self.commands_received += 1

    def _send(self, channel: str, data: bytes) -> None:
        q = self.link_quality
        if q.loss > 0 and self.rng.random() < q.loss:
            return
        delay = (q.latency_ms + (self.rng.uniform(0, q.jitter_ms) if q.jitter_ms > 0 else 0.0)) / 1000.0
        self._count += 1
        heapq.heappush(self._outbox, (time.monotonic() + delay, self._count, channel, data))

    def _flush(self) -> None:
        now = time.monotonic()
        while self._outbox and self._outbox[0][0] <= now:
            _, _, channel, data = heapq.heappop(self._outbox)
            self.link.publish(channel, data)

    def step(self, obs: Observation, requests=()) -> tuple[Command, None]:
        """The remote controller as the loop's policy: its newest command, if fresh."""
        period = self.sim.control_period
        with self._lock:
            cmd = self._command
        qdot = np.zeros(self.robot.nv)
        if cmd is not None and time.monotonic() - cmd[1] <= self.command_timeout_periods * period:
            qdot = np.clip(np.asarray(cmd[0].qdot_des, dtype=float), -self.robot.spec.velocity_limits,
                           self.robot.spec.velocity_limits)
        return Command(obs.stamp, qdot), None

    def fault(self, reason: str) -> None:
        """A simulated observation is never malformed; nothing to stop on the robot side."""

    def _publish(self, tick: Tick) -> None:
        """The loop's observer: this period's state and tactile readings out."""
        obs = tick.observation
        now = wall_utime()
        state = joint_state_t()
        state.utime, state.num_joints = now, self.robot.nv
        state.q, state.qdot = obs.q.tolist(), obs.qdot.tolist()
        state.tau = [0.0] * self.robot.nv
        tac = tactile_t()
        tac.utime, tac.num_tips = now, len(obs.tactile)
        tac.tip_utime = [now] * len(obs.tactile)
        tac.probability = [float(r.probability) for r in obs.tactile]
        tac.point = [[float(v) for v in r.point_tip] for r in obs.tactile]
        force = []
        for r in obs.tactile:
            p = np.asarray(r.point_tip, dtype=float)
            # The normal force on the tip, along the inward normal at the contact point.
            force.append((-r.force * p / np.linalg.norm(p)).tolist() if np.isfinite(p).all() and np.linalg.norm(p) > 0
                         else [0.0, 0.0, float(r.force)])
        tac.force = force
        self._send(self.settings.channel(STATE), state.encode())
        self._send(self.settings.channel(TACTILE), tac.encode())

    def run(self, duration_s: float | None = None) -> None:
        """Real time at the sensor rate until ``stop()``, SIGTERM, Ctrl-C or ``duration_s``, at
        real-time priority when allowed: it stands in for a robot's own controller on a computer of
        its own, so on a shared host it runs above reflexviz's threads (two steps above the control
        thread, one above its receive thread) and never waits for the side it serves."""
        priority = above(self.settings.priority, 2)
        self.scheduling = prioritise(priority)
        self.link.start(priority)
        period = self.sim.control_period
        start = deadline = time.monotonic()
        try:
            while not self._stop.is_set() and (duration_s is None or time.monotonic() - start < duration_s):
                if self._reset.is_set():
                    self._reset.clear()
                    self.sim.reset()
                    with self._lock:
                        self._command = None  # a command from before the reset moves nothing
                    self.resets += 1
                self.loop.tick()
                deadline += period
                while True:  # deliver delayed messages on time while waiting for the next period
                    self._flush()
                    now = time.monotonic()
                    if now >= deadline:
                        break
                    wait = deadline - now
                    if self._outbox:
                        wait = min(wait, max(0.0, self._outbox[0][0] - now))
                    time.sleep(min(wait, 0.001) if wait > 0 else 0)
                if time.monotonic() - deadline > 0.1:
                    deadline = time.monotonic()
        finally:
            self.link.close()

    def stop(self) -> None:
        self._stop.set()


log = logging.getLogger(__name__)


def serve(server: SimServer, duration_s: float | None = None) -> int:
    signal.signal(signal.SIGTERM, lambda *_: server.stop())
    log.info("reflexviz sim-server: %s scene, object %s, channels %s*, %s", server.robot.spec.name,
             server.object_spec, server.settings.channel_prefix, server.settings.url)
    try:
        server.run(duration_s)
    except KeyboardInterrupt:
        pass
    return 0
