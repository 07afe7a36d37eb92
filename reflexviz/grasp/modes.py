"""The reflexive controller's two modes and its stop (Sec. III-A).

Pure and clock-free: the next state is a function of the current one and one
tactile sample. Closing → adjusting once every finger is in contact and the grasp
is unstable; back to closing on any contact loss (keeping the last normals for
eq. 3); stable, an absorbing state, once f < threshold with every finger in contact.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np


class Phase(enum.Enum):
    """The one mode enum. CLOSING, ADJUSTING and STABLE are the paper's modes (the
    transition rule below); the controller adds the phases around a grasp."""

    IDLE = "idle"
    REACHING = "reaching"
    CLOSING = "closing"
    ADJUSTING = "adjusting"
    STABLE = "stable"
    LIFTING = "lifting"
    HOLDING = "holding"
    RELEASING = "releasing"
    FAULT = "fault"


def next_mode(mode: Phase, in_contact: np.ndarray, f: float, threshold: float) -> Phase:
    """The transition rule of Sec. III-A. ``f`` is ignored unless every finger is in contact."""
    if mode not in (Phase.CLOSING, Phase.ADJUSTING):
        return mode  # STABLE is absorbing; the other phases are not the mode machine's
    if not bool(np.asarray(in_contact).all()):
        return Phase.CLOSING
    if not np.isfinite(f):
        raise ValueError(f"stability value f must be finite when all fingers touch, got {f}")
    return Phase.STABLE if f < threshold else Phase.ADJUSTING


@dataclass(frozen=True)
class ReflexState:
    """Mode plus the last contact normal of each finger (NaN rows: never touched)."""

    mode: Phase
    retained_normals: np.ndarray

    @staticmethod
    def initial(num_fingers: int) -> "ReflexState":
        return ReflexState(Phase.CLOSING, np.full((num_fingers, 3), np.nan))

    def update(self, in_contact: np.ndarray, normals: np.ndarray, f: float, threshold: float) -> "ReflexState":
        """One tactile sample: retain the normals of fingers in contact, then step the mode."""
        touch = np.asarray(in_contact, dtype=bool)
        nrm = np.asarray(normals, dtype=float)
        if touch.shape != (self.retained_normals.shape[0],) or nrm.shape != self.retained_normals.shape:
            raise ValueError(
                f"expected in_contact of shape ({self.retained_normals.shape[0]},) and normals of shape "
                f"{self.retained_normals.shape}, got {touch.shape} and {nrm.shape}"
            )
        if (touch & ~np.isfinite(nrm).all(axis=1)).any():
            raise ValueError("a finger in contact has a non-finite normal")
        retained = np.where(touch[:, None], nrm, self.retained_normals)
        return ReflexState(next_mode(self.mode, touch, f, threshold), retained)
