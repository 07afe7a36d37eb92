"""What a backend gives the controller and what it takes back: the same for simulation and hardware."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TactileReading:
    """One fingertip's reading: contact probability, contact point in the tip frame
    (relative to the tip centre; NaN when there is none), normal force (N) and its time stamp."""

    stamp: float
    probability: float
    point_tip: np.ndarray
    force: float = 0.0

    @staticmethod
    def none(stamp: float = 0.0) -> "TactileReading":
        return TactileReading(stamp, 0.0, np.full(3, np.nan), 0.0)


@dataclass(frozen=True)
class Observation:
    stamp: float
    q: np.ndarray
    qdot: np.ndarray
    tactile: tuple[TactileReading, ...]


@dataclass(frozen=True)
class Command:
    """Desired joint velocities, already inside the velocity bounds."""

    stamp: float
    qdot: np.ndarray
