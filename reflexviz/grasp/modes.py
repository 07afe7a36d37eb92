"""The reflexive controller's two modes and its stop (Sec. III-A).

Pure and clock-free: the next state is a function of the current one and one
tactile sample with its time stamp. Closing → adjusting once every finger is in contact
and the grasp is unstable; back to closing on any contact loss (keeping the last normals
for eq. 3); stable, an absorbing state, once f < threshold with every finger in contact.

A contact-loss debounce (not in the paper) lets adjusting ride out a loss shorter than the
debounce: a noisy sensor with a force floor drops a contact for a tick or two as a finger
slides, and each drop would otherwise send every finger along its normal at the closing
speed. A stable dwell (not in the paper either) asks the stable condition to hold for a while
rather than one noisy sample. A debounce and a dwell of 0 are the paper's rule.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np


class Phase(enum.Enum):
    """The one mode enum. CLOSING, ADJUSTING and STABLE are the paper's modes (the
    transition rule below); the controller adds the phases around a grasp: DROPPED (the
    sensed contact lost while lifting or holding: fingers stopped) and HOMING (back to the
    scene's home pose) among them."""

    IDLE = "idle"
    REACHING = "reaching"
    CLOSING = "closing"
    ADJUSTING = "adjusting"
    STABLE = "stable"
    LIFTING = "lifting"
    HOLDING = "holding"
    RELEASING = "releasing"
    DROPPED = "dropped"
    HOMING = "homing"
    FAULT = "fault"


def next_mode(mode: Phase, in_contact: np.ndarray, f: float, threshold: float, lost_for: float = 0.0,
              debounce: float = 0.0, stable_for: float = 0.0, dwell: float = 0.0) -> Phase:
    """The transition rule of Sec. III-A. ``f`` is ignored unless every finger is in contact.
    While adjusting, a contact loss that has lasted ``lost_for`` seconds, less than ``debounce``,
    keeps adjusting (debounce 0: the paper's rule, back to closing at once). A grasp that has
    been stable for ``stable_for`` seconds, less than ``dwell``, keeps adjusting (dwell 0: the
    paper's rule, stable on the first such sample)."""
    return _next_mode(mode, bool(np.asarray(in_contact).all()), f, threshold, lost_for, debounce, stable_for, dwell)


def _next_mode(mode: Phase, all_in_contact: bool, f: float, threshold: float, lost_for: float, debounce: float,
               stable_for: float, dwell: float) -> Phase:
    if mode is not Phase.CLOSING and mode is not Phase.ADJUSTING:
        return mode  # STABLE is absorbing; the other phases are not the mode machine's
    if not all_in_contact:
        held = mode is Phase.ADJUSTING and lost_for < debounce - 1e-9  # stamps carry float error
        return Phase.ADJUSTING if held else Phase.CLOSING
    if math.isnan(f) or f == -math.inf:  # +inf: not judged yet (an average still warming), so not stable
        raise ValueError(f"stability value f must be finite (or +inf, not judged yet) when all fingers touch, got {f}")
    if f < threshold and stable_for >= dwell - 1e-9:
        return Phase.STABLE
    return Phase.ADJUSTING


@dataclass(frozen=True)
class ReflexState:
    """Mode plus the last contact normal of each finger (NaN rows: never touched), when the
    contact was lost while adjusting and since when the grasp has been stable (NaN: it is not)."""

    mode: Phase
    retained_normals: np.ndarray
    lost_at: float = math.nan
    stable_since: float = math.nan

    @property
    def holding(self) -> bool:
        """Adjusting through a contact loss shorter than the debounce."""
        return self.mode is Phase.ADJUSTING and math.isfinite(self.lost_at)

    @staticmethod
    def initial(num_fingers: int) -> "ReflexState":
        return ReflexState(Phase.CLOSING, np.full((num_fingers, 3), np.nan))

    def update(self, in_contact: np.ndarray, normals: np.ndarray, f: float, threshold: float, now: float = 0.0,
               debounce: float = 0.0, dwell: float = 0.0) -> "ReflexState":
        """One tactile sample taken at ``now`` (s): retain the normals of fingers in contact, then
        step the mode, a loss while adjusting debounced by ``debounce`` (s), stable once it has
        held ``dwell`` (s)."""
        touch = np.asarray(in_contact, dtype=bool)
        nrm = np.asarray(normals, dtype=float)
        if touch.shape != (self.retained_normals.shape[0],) or nrm.shape != self.retained_normals.shape:
            raise ValueError(
                f"expected in_contact of shape ({self.retained_normals.shape[0]},) and normals of shape "
                f"{self.retained_normals.shape}, got {touch.shape} and {nrm.shape}"
            )
        contacts = touch.tolist()  # over m fingers, Python's all/any cost a tenth of numpy's reductions
        every = all(contacts)
        if every:  # the common case while adjusting: one check (a sum is finite when every entry is)
            if not math.isfinite(nrm.sum()):
                raise ValueError("a finger in contact has a non-finite normal")
            retained = nrm.copy()
        elif any(contacts):
            if not np.isfinite(nrm[touch]).all():
                raise ValueError("a finger in contact has a non-finite normal")
            retained = np.where(touch[:, None], nrm, self.retained_normals)
        else:  # no contact (closing in free space): the retained normals as they are
            retained = self.retained_normals
        now = float(now)
        adjusting = self.mode is Phase.ADJUSTING
        lost_at = math.nan
        if adjusting and not every:
            lost_at = self.lost_at if math.isfinite(self.lost_at) else now
        since = math.nan
        if (adjusting or self.mode is Phase.CLOSING) and every and f < threshold:
            since = self.stable_since if math.isfinite(self.stable_since) else now
        mode = _next_mode(self.mode, every, f, threshold, now - lost_at if math.isfinite(lost_at) else 0.0,
                          debounce, now - since if math.isfinite(since) else 0.0, dwell)
        if mode is not Phase.ADJUSTING:
            lost_at = since = math.nan
        return ReflexState(mode, retained, lost_at, since)
