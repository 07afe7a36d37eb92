"""The plot series of a live session, written by its control thread once per tick and read
whole by any view: ½(φ₁+φ₂) (Fig. 11) as one sample read it and as the stability decision's
average judged it, f = φ₁ + φ₂ (eq. 10), the stable threshold in force and the line the
average must pass to lift (the threshold less its margin), the QP's solve time and its output
(the largest commanded joint speed)."""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np

from reflexviz.backends.truth import ContactTruth
from reflexviz.config import ControllerParams
from reflexviz.control.controller import StepInfo

HISTORY = 2000  # ticks kept (10 s at 200 Hz)


@dataclass(frozen=True)
class PlotSeries:
    """What the plots draw, in time order. NaN where a series has no value (a gap): the angles
    exist only while every fingertip touches."""

    t: np.ndarray  # s
    mean_angle_deg: np.ndarray  # ½ Σ φ_i
    f_deg: np.ndarray  # f = Σ φ_i
    threshold_deg: np.ndarray  # the stable threshold in force at each tick (the mean angle's; f's is twice it)
    qp_us: np.ndarray  # the QP's solve time (NaN where unknown: logs do not keep it)
    qdot_max: np.ndarray  # max_j |q̇_j| commanded (rad/s)
    marks: tuple[float, ...] = ()  # times the controller parameters changed
    true_mean_angle_deg: np.ndarray | None = None  # the simulator's ½ Σ φ_i (NaN: no truth, e.g. a robot)
    estimated_mean_angle_deg: np.ndarray | None = None  # ½ Σ φ̂_i at the averaged contacts (NaN: none)
    lift_below_deg: np.ndarray | None = None  # the threshold less the decision's margin (NaN: the paper's rule)

    def __post_init__(self) -> None:
        n = self.t.shape
        for name in ("true_mean_angle_deg", "estimated_mean_angle_deg", "lift_below_deg"):
            if getattr(self, name) is None:
                object.__setattr__(self, name, np.full(n, np.nan))
        for name in ("mean_angle_deg", "f_deg", "threshold_deg", "qp_us", "qdot_max", "true_mean_angle_deg",
                     "estimated_mean_angle_deg", "lift_below_deg"):
            if getattr(self, name).shape != n:
                raise ValueError(f"PlotSeries.{name} has shape {getattr(self, name).shape}, t has {n}")

    @staticmethod
    def empty() -> "PlotSeries":
        e = np.zeros(0)
        return PlotSeries(e, e, e, e, e, e)


class History:
    """A ring buffer of the last ``size`` ticks (one lock: the control thread writes, views copy)."""

    def __init__(self, size: int = HISTORY):
        self._data = np.full((9, size), np.nan)
        self._n = 0
        self._marks: list[float] = []
        self._params: ControllerParams | None = None
        self._lock = threading.Lock()

    def record(self, t: float, info: StepInfo, params: ControllerParams, qdot: np.ndarray,
               truth: ContactTruth | None = None) -> None:
        """One tick: the angles as the controller saw them, under the parameters it ran with,
        the joint velocities it commanded, and the simulator's true mean angle beside them."""
        both = bool(info.in_contact.all())
        f = float(np.sum(info.angles)) if both else math.nan
        row = (t, math.degrees(f) / len(info.angles), math.degrees(f), params.stable_threshold_deg,
               info.qp_time_s * 1e6, float(np.max(np.abs(qdot))) if len(qdot) else 0.0,
               math.degrees(truth.mean_angle) if truth is not None else math.nan,
               math.degrees(info.estimated_mean_angle) if both else math.nan,
               params.stable_threshold_deg - math.degrees(info.stability_margin))
        with self._lock:
            if self._params is not None and params is not self._params:
                self._marks.append(t)
            self._params = params
            self._data[:, self._n % self._data.shape[1]] = row
            self._n += 1

    @property
    def recorded(self) -> int:
        """Ticks recorded so far (held ticks, with no observation, are not)."""
        return self._n

    def series(self) -> PlotSeries:
        """A copy of the kept ticks, oldest first."""
        with self._lock:
            size = self._data.shape[1]
            if self._n <= size:
                d = self._data[:, :self._n].copy()
            else:
                d = np.roll(self._data, -(self._n % size), axis=1)
            marks = tuple(m for m in self._marks if d.shape[1] and m >= d[0, 0])
        return PlotSeries(d[0], d[1], d[2], d[3], d[4], d[5], marks, d[6], d[7], d[8])
