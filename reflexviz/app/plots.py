"""The three plots of the Plots tab — ½(φ₁+φ₂) (Fig. 11), f against its threshold (eq. 10) and
the QP — drawn from a :class:`PlotSeries` (the live session's or a replayed log's).

What the browser's uPlot needs, learnt the hard way: a NaN in a line series draws nothing
useful and an autoscaled axis holding one goes blank, so the series with gaps (the angles
exist only while every fingertip touches) are drawn as dense points, which leave a gap where
there is no value, on y axes of fixed range (values past the top are drawn at the top); and a
chart's scales or series changed in place lose its time axis, and one removed and added again
logs errors, so every chart keeps the series it was built with: one curve slot per compared
method, empty until that method runs as a ghost. Time is in seconds, not a date axis; in
replay a vertical line marks the time shown.
"""

from __future__ import annotations

import io
import math

import numpy as np
import viser
import viser.uplot

from reflexviz.grasp.stability import mean_angle_label, sum_label
from reflexviz.runtime.history import PlotSeries

MAX_POINTS = 600  # per series sent to the browser: two per pixel of a plot 300 px wide
HEIGHT = 112  # px of each plot's canvas: the three fit a 720 px screen
ANGLE_TOP = 60.0  # deg: ½(φ₁+φ₂) axis
F_TOP = 2 * ANGLE_TOP
QP_TOP = 250.0  # µs: the QP's solve time axis (a solve is tens of µs; slower ones are drawn at the top)
OFF = 1e9  # a value far off every axis: the cursor series sits there except at the cursor
ANGLE_COLOUR = "#d63384"
TRUE_COLOUR = "#00a8bc"  # the simulator's truth, as its overlay
AVERAGED_COLOUR = "#6f42c1"  # the stability decision's averaged angle
F_COLOUR = "#0d6efd"
THRESHOLD_COLOUR = "#198754"
QP_COLOUR = "#6f42c1"
QDOT_COLOUR = "#fd7e14"
CURSOR_COLOUR = "#212529"


def _hex(rgb: tuple[int, int, int]) -> str:
    return "#%02x%02x%02x" % rgb


def _dots(label: str, colour: str, size: float = 2.5, scale: str = "y") -> viser.uplot.Series:
    """A series with gaps: points only, so a NaN leaves a gap. (Its line is a hair too thin to
    see: with no width at all the legend would show no colour for it.)"""
    return viser.uplot.Series(label=label, stroke=colour, width=0.01, scale=scale,
                              points={"show": True, "size": size, "fill": colour, "stroke": colour, "width": 0})


def _line(label: str, colour: str, width: float = 1.5, dash: list[float] | None = None,
          scale: str = "y") -> viser.uplot.Series:
    s = viser.uplot.Series(label=label, stroke=colour, width=width, scale=scale, points={"show": False})
    if dash:
        s["dash"] = dash
    return s


def _chart(gui: viser.GuiApi, title: str, series: list, scales: dict, axes: tuple | None = None) -> viser.GuiUplotHandle:
    series = [viser.uplot.Series(label="t (s)"), *series]
    return gui.add_uplot(tuple(np.zeros(2) for _ in series), tuple(series), title=title, height=HEIGHT,
                         scales={"x": {"time": False}, **scales}, axes=axes, padding=(8, 8, 0, 0),
                         legend={"live": False, "markers": {"width": 3}}, cursor={"drag": {"x": True, "y": False}})


class Plots:
    """The angle, f and QP plots (built in the current GUI container), and the CSV of what they show."""

    def __init__(self, gui: viser.GuiApi, ghost_colours: dict[str, tuple[int, int, int]], qdot_top: float,
                 num_fingers: int = 2):
        self.methods = tuple(ghost_colours)
        self.qdot_top, self.num_fingers = qdot_top, num_fingers
        mean = mean_angle_label(num_fingers)
        self.angle = _chart(gui, f"{mean} (deg), Fig. 11", [
            _dots(f"{mean} sensed", ANGLE_COLOUR), _dots("true", TRUE_COLOUR, 1.8),
            _dots("averaged", AVERAGED_COLOUR, 2.2),
            _line("threshold", THRESHOLD_COLOUR, 1.5, [6, 4]), _dots("lift below", THRESHOLD_COLOUR, 1.2),
            _dots("tuning", "#000000", 8.0), _line("now", CURSOR_COLOUR),
            *(_dots(m, _hex(rgb), 2.0) for m, rgb in ghost_colours.items())], {"y": {"range": (0.0, ANGLE_TOP)}})
        self.f = _chart(gui, f"f = {sum_label(num_fingers)} (deg), eq. 10", [
            _dots("f", F_COLOUR), _line(f"{num_fingers}·threshold", THRESHOLD_COLOUR, 1.5, [6, 4]),
            _line("now", CURSOR_COLOUR)],
            {"y": {"range": (0.0, F_TOP)}})
        self.qp = _chart(gui, "QP: solve time (µs, left), output (rad/s, right)", [
            _dots("solve", QP_COLOUR, 2.0, "us"), _line("max|q̇|", QDOT_COLOUR, 1.2, scale="qd"),
            _line("now", CURSOR_COLOUR, scale="qd")],
            {"us": {"range": (0.0, QP_TOP)}, "qd": {"range": (0.0, qdot_top)}},
            axes=({}, {"scale": "us"}, {"scale": "qd", "side": 1, "grid": {"show": False}}))
        self.last: tuple[np.ndarray, ...] = ()
        self.last_labels: tuple[str, ...] = ()

    def show(self, s: PlotSeries, cursor: float | None = None,
             ghosts: tuple[tuple[str, np.ndarray, np.ndarray], ...] = ()) -> None:
        """Draw ``s`` (a vertical line at ``cursor`` seconds, if given) and each ghost's
        (method, t, ½(φ₁+φ₂)) on the angle plot."""
        if s.t.size < 2:
            return
        stride = max(1, math.ceil(s.t.size / MAX_POINTS))
        t = s.t[::stride]
        mean, f, thr = s.mean_angle_deg[::stride], s.f_deg[::stride], s.threshold_deg[::stride]
        true, averaged = s.true_mean_angle_deg[::stride], s.estimated_mean_angle_deg[::stride]
        lift = np.where(np.isfinite(averaged), s.lift_below_deg[::stride], np.nan)  # the margin where it is judged
        qp, qdot = s.qp_us[::stride], s.qdot_max[::stride]
        now = np.full(t.size, -OFF)
        if cursor is not None:
            now[int(np.clip(np.searchsorted(t, cursor), 0, t.size - 1))] = OFF
        tuning = np.full(t.size, np.nan)
        for m in s.marks:
            k = int(np.clip(np.searchsorted(t, m), 0, t.size - 1))
            tuning[k] = min(thr[k], ANGLE_TOP)
        by_method = {m: np.interp(t, gt, gm, left=np.nan, right=np.nan) for m, gt, gm in ghosts}
        curves = [by_method.get(m, np.full(t.size, np.nan)) for m in self.methods]
        top = np.minimum  # past the axis: drawn at its top, not lost
        self.angle.data = (t, top(mean, ANGLE_TOP), top(true, ANGLE_TOP), top(averaged, ANGLE_TOP),
                           top(thr, ANGLE_TOP), top(lift, ANGLE_TOP), tuning, now,
                           *(top(c, ANGLE_TOP) for c in curves))
        self.f.data = (t, top(f, F_TOP), top(self.num_fingers * thr, F_TOP), now)
        self.qp.data = (t, top(qp, QP_TOP), top(qdot, self.qdot_top), now)
        self.last = (t, mean, true, averaged, thr, lift, f, qp, qdot, *by_method.values())
        self.last_labels = ("t_s", "mean_angle_deg_sensed", "mean_angle_deg_true", "mean_angle_deg_averaged",
                            "threshold_deg", "lift_below_deg", "f_deg",
                            "qp_solve_us", "qdot_max_rad_s",
                            *(f"{m}_mean_angle_deg" for m in by_method))

    def csv(self) -> str:
        """The series last drawn, one row per sample (empty cells where a series has no value)."""
        out = io.StringIO()
        out.write(",".join(self.last_labels) + "\n")
        for row in zip(*self.last):
            out.write(",".join("" if not math.isfinite(v) else repr(float(v)) for v in row) + "\n")
        return out.getvalue()
