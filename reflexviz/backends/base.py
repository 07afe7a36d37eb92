"""The interface every backend implements; the controller cannot tell them apart.

A backend also says what else it can do: a simulation owns its physics (object pose, the
drag spring, the object, the emulated sensor, the true contacts); a robot link owns its
safety (arm, disarm, e-stop, watchdog, link status: :class:`SafetyStatus`). Callers ask
``backend.simulation`` / ``backend.safety`` (None when the backend cannot) instead of testing
what kind of backend they hold.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum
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


class SafetyState(Enum):
    """What a robot link allows now: the one state every view shows (banner, Safety panel)."""

    NO_ROBOT = "no robot"
    DISARMED = "disarmed"
    ARMED = "armed"
    FAULT = "fault"
    ESTOPPED = "e-stopped"

    def refusal(self, reason: str = "") -> str | None:
        """Why a motion request (grasp, reach, lift, release, drag) is refused in this state, and
        what to do; None when motion is allowed."""
        match self:
            case SafetyState.ARMED:
                return None
            case SafetyState.DISARMED:
                return "disarmed: press Arm to allow motion"
            case SafetyState.NO_ROBOT:
                return f"no robot ({reason}): start the robot side (e.g. reflexviz sim-server), then press Arm"
            case SafetyState.FAULT:
                return f"fault ({reason}): nothing moves until you re-arm (press Arm)"
            case SafetyState.ESTOPPED:
                return "e-stopped: nothing moves until you re-arm (press Arm)"


@dataclass(frozen=True)
class SafetyStatus:
    """A robot link as it is now, taken once per control tick."""

    state: SafetyState
    reason: str
    """The fault's reason (FAULT), or what is missing (NO_ROBOT); empty otherwise."""
    state_age_s: float
    """Since the newest joint state arrived (receiving side, monotonic clock); inf if never."""
    tactile_age_s: float
    link_ok: bool
    """Not lost: both streams heard, and younger than the fault age by the silence this side
    watched or with messages waiting for its receive thread; False turns the link indicator red."""
    fault_age_s: float
    holds: int
    """Ticks held still because the input was older than the hold age while the link was not lost."""
    skipped: int
    """Tactile samples a newer one replaced before any tick read them (this side fell behind)."""
    late: int
    """Ticks that began without a new tactile sample while the link was not lost (none came by a
    twentieth of a period past the tick's nominal time, a period after the tick before): each read the
    newest it had, or held."""
    superseded: int
    """Messages older than the newest already received (reordered by the network): not used."""
    malformed: int
    """Messages that failed validation: never used."""
    clamped: int
    """Commands clamped into the velocity and joint limits."""

    def refusal(self) -> str | None:
        return self.state.refusal(self.reason)


class Safety(Protocol):
    """What only a link to a real robot has: nothing moves until armed; stale input holds, lost
    input faults until a re-arm."""

    hold_age_s: float
    """Input older than this holds the robot still for the tick."""
    clock: Callable[[], float]
    """The monotonic clock (s) its arrival stamps are on."""

    def status(self) -> SafetyStatus: ...

    def arm(self) -> None:
        """Allow motion; clears a fault or an e-stop. Raises ValueError while the link is lost."""
        ...

    def disarm(self) -> None: ...

    def estop(self) -> None:
        """Zero velocity published and held, every period, until a re-arm."""
        ...

    def fault(self, reason: str) -> None:
        """Stop moving (zero velocity while armed, at once and every period), keep the reason until a re-arm."""
        ...

    def check_watchdog(self) -> str | None:
        """Once per tick: armed with the link lost (state or tactile older than the fault age, the
        silence watched by a side that was running), fault; the reason when that happened now, else None."""
        ...

    def publish_status(self, mode: str, reason: str, mean_angle: float, outcome: str = "") -> None: ...

    def wait_for_sample(self, timeout_s: float) -> float | None:
        """Block until a tactile sample newer than the one the last tick read has arrived (its
        arrival stamp on the backend's monotonic clock), or ``timeout_s`` has passed (None): the
        robot's sensor paces the control loop."""
        ...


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
        """The latest state and tactile readings; None when there are none fit to act on (a robot
        not heard yet, or input older than its hold age): the loop then commands zero velocity."""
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
