"""The interface every backend implements; the controller cannot tell them apart.

A backend also says what else it can do: a simulation owns its physics (object pose, the
drag spring, the object, the emulated sensor, the true contacts); a robot link owns its
safety (arm, disarm, e-stop, watchdog, link status). Callers ask ``backend.simulation`` /
``backend.safety`` (None when the backend cannot) instead of testing what kind of backend they hold.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import mujoco
import numpy as np

from reflexviz.backends.objects import ObjectSpec
from reflexviz.backends.truth import ContactTruth
from reflexviz.config import SensorParams
from reflexviz.control.signals import Command, Observation


@dataclass(frozen=True)
class Display:
    """What a view draws: the scene model and its pose."""

    model: mujoco.MjModel
    q: np.ndarray
    body_xpos: np.ndarray  # (nbody, 3)
    body_xquat: np.ndarray  # (nbody, 4) wxyz


@dataclass(frozen=True)
class ObjectPose:
    position: np.ndarray
    yaw: float = 0.0


class Simulation(Protocol):
    """What only a simulation can do."""

    object: ObjectSpec
    start_pose: ObjectPose
    """Where the object stands after a reset."""

    def object_position(self) -> np.ndarray: ...
    def object_quat(self) -> np.ndarray: ...

    def truth(self) -> ContactTruth:
        """Each fingertip's true contact with the object now: never for the controller, for
        logs, studies and the app's truth overlay."""
        ...

    def place_object(self, pose: ObjectPose) -> None:
        """Teleport the object there, and make it the reset pose."""
        ...

    def pull_object(self, target: np.ndarray | None) -> None:
        """Pull the object toward ``target`` with a spring (None: let go), as MuJoCo's viewer drags bodies."""
        ...

    def set_object(self, obj: ObjectSpec, pose: ObjectPose) -> None:
        """Another object (rebuilds the model); the robot goes home."""
        ...

    def set_sensor(self, params: SensorParams) -> None:
        """New sensor parameters; the rate applies at the next reset."""
        ...

    def snapshot(self) -> dict:
        """Everything the next period depends on, as plain numbers (JSON)."""
        ...

    def restore(self, snap: dict) -> None:
        """Back to a snapshot taken of this simulation's model."""
        ...


class Safety(Protocol):
    """What only a link to a real robot has: nothing moves until armed."""

    armed: bool
    estopped: bool
    fault_reason: str | None
    clamped: int

    @property
    def dropped_total(self) -> int: ...

    def arm(self) -> None:
        """Allow motion; clears a fault. Raises ValueError while the link is stale."""
        ...

    def disarm(self) -> None: ...
    def estop(self) -> None: ...

    def fault(self, reason: str) -> None:
        """Hold still (zero velocity) until a re-arm."""
        ...

    def check_watchdog(self) -> str | None:
        """The reason to fault, if input is older than the watchdog allows."""
        ...

    def publish_status(self, mode: str, reason: str, mean_angle: float) -> None: ...


class Backend(Protocol):
    control_period: float
    """Seconds between observations (1 / tactile rate)."""
    realtime: bool
    """True when time passes on its own (hardware); False when ``advance`` makes it pass."""
    simulation: Simulation | None
    safety: Safety | None

    @property
    def time(self) -> float: ...

    def observe(self) -> Observation | None:
        """The latest state and tactile readings; None while a robot has not spoken yet."""
        ...

    def apply(self, command: Command) -> None:
        """Send desired joint velocities; they hold until the next command."""
        ...

    def advance(self) -> None:
        """Let one control period pass (simulated time in simulation, nothing on hardware)."""
        ...

    def reset(self) -> None:
        """Back to the start: a simulation puts robot and object back; a real robot is disarmed."""
        ...

    def display(self) -> Display: ...

    def close(self) -> None: ...
