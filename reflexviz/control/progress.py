"""Whether a motion has stopped making progress: the stall test of a reach, a close, a
release and a home (not in the paper, which assumes each one ends).

A motion watches one number that its progress makes smaller (the reach's distance to its
target, the home's joint-space distance) or a set of points that its progress moves (the
closing fingertips). Progress is a gain of at least ``tolerance`` on the best seen so far;
a motion with none for ``window`` seconds has stalled. Clock-free: time comes from the
caller's stamps.
"""

from __future__ import annotations

import math

import numpy as np


class Progress:
    """The stall test of one motion, restarted with :meth:`restart` when the motion begins."""

    __slots__ = ("best", "anchor", "since")

    def __init__(self) -> None:
        self.best = math.inf
        self.anchor: np.ndarray | None = None
        self.since = math.nan

    def restart(self, now: float) -> None:
        self.best, self.anchor, self.since = math.inf, None, float(now)

    def distance_stalled(self, distance: float, now: float, tolerance: float, window: float) -> bool:
        """True once ``distance`` has not fallen ``tolerance`` below its best for ``window`` s."""
        if not math.isfinite(self.since):
            self.since = now
        if distance < self.best - tolerance or not math.isfinite(self.best):
            self.best, self.since = distance, now
        return now - self.since >= window - 1e-9  # stamps carry float error

    def points_stalled(self, points: np.ndarray, now: float, tolerance: float, window: float) -> bool:
        """True once no row of ``points`` (m, 3) has moved ``tolerance`` from where they all were
        ``window`` s ago (the anchor moves on with any point that moves that far)."""
        if self.anchor is None or not math.isfinite(self.since) or \
                float(np.max(np.linalg.norm(points - self.anchor, axis=1))) > tolerance:
            self.anchor, self.since = np.array(points, dtype=float), now
        return now - self.since >= window - 1e-9
