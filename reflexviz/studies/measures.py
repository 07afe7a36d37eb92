"""What an episode's ticks say beyond its outcome: the true angle beside the sensed one, how long
the adjustment itself took, how often the mode machine switched, how far the sensing angle θ_i
strayed and how far the object was pushed before the lift.

Times are counted in ticks and given in seconds as a whole number of control periods.

The tips bounce: a tip pressed on at the closing speed is off the object for a tick now and then
even while the (latent) sensor still reports it. The true angle at the lift is therefore the one
at the last tick, at most TRUTH_WINDOW_S before the lift, with both tips on the object.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from reflexviz.grasp import Phase
from reflexviz.runtime.loop import Tick
from reflexviz.runtime.truth import TruthObserver

_MODES = (Phase.CLOSING, Phase.ADJUSTING)
TRUTH_WINDOW_S = 0.02

class Measures:
    """An observer of an episode's ticks (after ``truth`` has read the tick's true contacts)."""

    def __init__(self, truth: TruthObserver, object_position: Callable[[], np.ndarray], period: float):
        self.truth, self.object_position, self.period = truth, object_position, period
        self.start_xy = tuple(float(v) for v in object_position()[:2])
        self.contact_tick: int | None = None  # the first tick with every finger in sensed contact
        self.lift_tick: int | None = None  # the first lifting tick: the stable decision
        self.switches = 0
        self.max_theta = -math.inf
        self.shift = 0.0
        self.true_at_lift = math.nan
        self.true_last, self._true_last_tick = math.nan, 0
        self._hold: list[float] = []
        self._previous: Phase | None = None

    def wants_truth(self, tick: Tick) -> bool:
        """Whether these measures read ``tick``'s true contacts (the truth observer's ``when`` in an
        episode that writes no log): in the two modes, on the first lifting tick (the angle at the
        lift) and over the hold; not in the reach, the rest of the lift, the release or the ends."""
        info = tick.info
        if info is None:
            return False
        phase = info.phase
        return phase in _MODES or phase is Phase.HOLDING or (phase is Phase.LIFTING and self.lift_tick is None)

    def __call__(self, tick: Tick) -> None:
        info = tick.info
        if info is None:
            return
        phase, truth = info.phase, self.truth.latest
        true_mean = truth.mean_angle if truth is not None else math.nan
        if self.lift_tick is None:
            if self._previous in _MODES and phase in _MODES and phase is not self._previous:
                self.switches += 1
            if self.contact_tick is None and phase in (*_MODES, Phase.LIFTING) and info.in_contact.all():
                self.contact_tick = tick.index
            if phase is Phase.ADJUSTING:
                for theta in info.sensing_angles.tolist():
                    if theta > self.max_theta:  # NaN (no θ) compares False
                        self.max_theta = theta
            if phase in (*_MODES, Phase.LIFTING) and math.isfinite(true_mean):
                self.true_last, self._true_last_tick = true_mean, tick.index
            x, y, _ = self.object_position().tolist()
            dx, dy = x - self.start_xy[0], y - self.start_xy[1]
            self.shift = math.sqrt(dx * dx + dy * dy)
            if phase is Phase.LIFTING:
                self.lift_tick = tick.index
                if (tick.index - self._true_last_tick) * self.period <= TRUTH_WINDOW_S + 1e-9:
                    self.true_at_lift = self.true_last
        elif phase is Phase.HOLDING and math.isfinite(true_mean):
            self._hold.append(true_mean)
        self._previous = phase

    def results(self) -> dict:
        """The episode's measures (None where they do not apply); angles in degrees."""
        def deg(a: float) -> float | None:
            return math.degrees(a) if math.isfinite(a) else None

        lift, contact = self.lift_tick, self.contact_tick
        return {
            "time_to_stable_s": None if lift is None else lift * self.period,
            "adjust_time_s": None if lift is None or contact is None else (lift - contact) * self.period,
            "true_angle_at_lift_deg": deg(self.true_at_lift),
            "true_angle_hold_deg": deg(float(np.median(self._hold))) if self._hold else None,
            "true_angle_last_deg": deg(self.true_at_lift) if lift is not None else deg(self.true_last),
            "mode_switches": self.switches,
            "max_theta_deg": deg(self.max_theta),
            "object_shift_m": self.shift,
        }
