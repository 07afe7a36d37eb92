"""What the page is sent, and when: only what moved by more than the page can show, at the view
rate while something moves and at the still rate while nothing does.

A browser that renders on its CPU draws the 3D view in hundreds of milliseconds, and it draws a
frame for every batch of scene updates it gets (viser renders on demand, then for 250 ms more):
updates that move nothing visibly keep it drawing, and a banner sent with them waits for that
frame. So a pose or a point moved by less than a quarter of a pixel is not sent, and while no
body moves and the shown state (the banner, the safety state, a pause, a message) stands, the
render thread draws at the still rate only; a change of state is drawn at once.
"""

from __future__ import annotations

import time
from collections.abc import Hashable

import numpy as np

from reflexviz.config import ViewSettings

POSITION_EPS_M = 1e-4  # m: a quarter of a pixel at the hand camera (0.3 m off, 720 px over a 50° field of view)
QUAT_EPS = 1e-4  # of a unit quaternion's components: 0.01° of turn


def moved(shown: np.ndarray | None, new: np.ndarray, eps: float) -> bool:
    """Whether ``new`` differs from ``shown`` by more than ``eps`` in any component (or in shape,
    or where one is NaN and the other is not)."""
    if shown is None:
        return True
    a, b = np.asarray(shown, dtype=float), np.asarray(new, dtype=float)
    if a.shape != b.shape:
        return True
    if a.size == 0:
        return False
    nan_a, nan_b = np.isnan(a), np.isnan(b)
    if not np.array_equal(nan_a, nan_b):
        return True
    return bool(np.max(np.abs(np.where(nan_a, 0.0, a - b))) > eps)


def assign(handle, name: str, value, eps: float = POSITION_EPS_M) -> bool:
    """Set ``handle.<name>`` (a pose or points of a viser handle, which holds what was sent) to
    ``value`` unless that moves it by ``eps`` or less; whether it was sent."""
    if not moved(getattr(handle, name), value, eps):
        return False
    setattr(handle, name, value)
    return True


class ViewRate:
    """When the render thread draws: at once when the shown state (a hashable summary: the
    banner, the safety state, ...) changed or a body moved, else once per still period."""

    def __init__(self, settings: ViewSettings):
        self.settings = settings
        self._state: Hashable = None
        self._poses: tuple[np.ndarray, np.ndarray] | None = None
        self._drawn_at = -np.inf
        self._poked = False

    @property
    def period_s(self) -> float:
        """The render thread's loop period: the view rate while something moves."""
        return 1.0 / self.settings.moving_hz

    def poke(self) -> None:
        """Draw at the next loop (a GUI change the frame does not carry: an overlay toggled)."""
        self._poked = True

    def still_due(self, now: float | None = None) -> bool:
        """Whether the still period has passed since the last draw."""
        now = time.perf_counter() if now is None else now
        return now - self._drawn_at >= 1.0 / self.settings.still_hz

    def changed(self, state: Hashable, xpos: np.ndarray, xquat: np.ndarray) -> bool:
        """Whether the state differs from the one last drawn, a body moved by more than the page
        shows, or a GUI change asked for a draw."""
        if self._poked or state != self._state or self._poses is None:
            return True
        return moved(self._poses[0], xpos, POSITION_EPS_M) or moved(self._poses[1], xquat, QUAT_EPS)

    def drawn(self, state: Hashable, xpos: np.ndarray, xquat: np.ndarray, now: float | None = None) -> None:
        self._state, self._poses, self._poked = state, (np.array(xpos), np.array(xquat)), False
        self._drawn_at = time.perf_counter() if now is None else now
