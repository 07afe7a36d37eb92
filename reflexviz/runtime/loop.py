"""The one control loop: observe → step → apply → record → advance, for every verb.

Episodes, the study, the app's session, scenario scripts, compare and the sim-server all
tick through :class:`Loop`; what they make of a tick (an episode's outcome, a log, a plot,
a status message) is an observer's business. A malformed observation is handled here,
once: the controller faults, the command is zero velocity, and the loop carries on. A tick
with no observation fit to act on (a robot not heard yet, or stale input) commands zero
velocity without stepping the controller: the robot holds still, the controller waits.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Protocol

import numpy as np

from reflexviz.backends.base import Backend
from reflexviz.control.controller import StepInfo
from reflexviz.control.requests import Request
from reflexviz.control.signals import Command, Observation
from reflexviz.grasp import Phase
from reflexviz.robot.model import RobotModel


class Policy(Protocol):
    """What decides the command: the reflex controller, or (in the sim-server) a remote one."""

    robot: RobotModel

    def step(self, obs: Observation, requests: Sequence[Request] = ()) -> tuple[Command, StepInfo | None]: ...

    def fault(self, reason: str) -> None:
        """Stop: zero velocity until told otherwise."""
        ...


@dataclass(frozen=True)
class Tick:
    """One control period as it happened: what was seen, decided and commanded."""

    index: int
    observation: Observation | None  # None while a robot has not spoken yet
    command: Command | None
    info: StepInfo | None


Observer = Callable[[Tick], None]


@dataclass
class TickTimes:
    """Where the loop's wall time went, summed over its ticks (s): reading the backend
    (``observe``: the encoders and the tactile sensors, emulated in simulation), the
    controller's step (``control``), the observers (``observers``: truth, measures, logs) and
    the backend's period (``advance``: in simulation the physics steps)."""

    ticks: int = 0
    observe: float = 0.0
    control: float = 0.0
    observers: float = 0.0
    advance: float = 0.0

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


class Loop:
    """Owns the order of one control period over one backend and one controller."""

    def __init__(self, backend: Backend, controller: Policy, observers: Sequence[Observer] = ()):
        self.backend, self.controller = backend, controller
        self.observers: list[Observer] = list(observers)
        self.ticks = 0
        self.times = TickTimes()
        self._waiting: list[Request] = []  # requests made while there was no observation
        self._still = np.zeros(controller.robot.nv)

    def tick(self, requests: Sequence[Request] = ()) -> Tick:
        """One period. ``requests`` reach the controller inside its step, in order; with no
        observation they wait for the next tick that has one, and the robot holds still."""
        backend, controller, times, clock = self.backend, self.controller, self.times, time.perf_counter
        t0 = clock()
        obs = backend.observe()
        t1 = clock()
        if self._waiting:
            requests, self._waiting = [*self._waiting, *requests], []
        if obs is None:
            self._waiting = list(requests)
            backend.apply(Command(backend.time, self._still))
            tick = Tick(self.ticks, None, None, None)
        else:
            try:
                command, info = controller.step(obs, requests)
            except ValueError as e:  # a malformed observation: zero velocity, fault, say why
                reason = f"bad observation: {e}"
                controller.fault(reason)
                command = Command(obs.stamp, np.zeros(controller.robot.nv))
                info = StepInfo.empty(Phase.FAULT, controller.robot.num_fingers, reason=reason)
            backend.apply(command)
            tick = Tick(self.ticks, obs, command, info)
        t2 = clock()
        for observe in self.observers:
            observe(tick)
        t3 = clock()
        backend.advance()
        t4 = clock()
        self.ticks += 1
        times.ticks += 1
        times.observe += t1 - t0
        times.control += t2 - t1
        times.observers += t3 - t2
        times.advance += t4 - t3
        return tick

    def run(self, until: Callable[[Tick], bool], duration_s: float) -> Tick | None:
        """Tick a non-realtime backend until ``until(tick)`` or ``duration_s`` of its time."""
        end = self.backend.time + duration_s
        tick = None
        while self.backend.time < end:
            tick = self.tick()
            if until(tick):
                break
        return tick
