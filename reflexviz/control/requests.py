"""What a user may ask of the controller. Each request is validated when it is made (on the
caller's thread) and takes effect inside the next ``ReflexController.step``, in order."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from reflexviz.config import ControllerParams, validated


@dataclass(frozen=True)
class Reach:
    """Move the fingertip centre to ``target`` (eq. 13), then grasp if ``then_grasp``."""

    target: np.ndarray
    then_grasp: bool = False

    def __post_init__(self) -> None:
        target = np.array(self.target, dtype=float)
        if target.shape != (3,) or not np.all(np.isfinite(target)):
            raise ValueError(f"reach target must be 3 finite numbers, got {self.target!r}")
        object.__setattr__(self, "target", target)


@dataclass(frozen=True)
class MovePalm:
    """The pre-closure pose the arm follows while idle."""

    target: pin.SE3

    def __post_init__(self) -> None:
        if not (np.all(np.isfinite(self.target.translation)) and np.all(np.isfinite(self.target.rotation))):
            raise ValueError("palm target must be finite")


@dataclass(frozen=True)
class Grasp:
    """Reflexive grasp from the current pose: close → adjust → stable → lift."""


@dataclass(frozen=True)
class Lift:
    """Lift now, whatever the grasp's stability."""


@dataclass(frozen=True)
class Release:
    """Open the fingers to the home finger posture, the palm held still; then idle."""


@dataclass(frozen=True)
class Home:
    """Back to the scene's home pose, every joint, through the QP (its limits and collision rows)."""


@dataclass(frozen=True)
class Stop:
    """Back to idle: zero velocity, any fault cleared."""


@dataclass(frozen=True)
class SetParams:
    """New controller parameters."""

    params: ControllerParams

    def __post_init__(self) -> None:
        validated(self.params)


Request = Reach | MovePalm | Grasp | Lift | Release | Home | Stop | SetParams
