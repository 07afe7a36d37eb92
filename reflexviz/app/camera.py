"""Camera views that serve the task: framed on the hand and the object, presets, and a camera
that follows the hand (each browser's camera is its own)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import viser

FOLLOW_STEP = 0.002  # m: the hand moving less than this does not move the camera
FOV = math.radians(50.0)  # vertical field of view: less distortion up close than viser's 75°


@dataclass(frozen=True)
class View:
    """A camera placed at ``offset`` from the point it looks at (the centre of hand and object)."""

    offset: tuple[float, float, float]
    hint: str


VIEWS = {
    "Hand": View((0.27, -0.23, 0.2), "the fingertips and the object, close"),
    "Side": View((0.36, 0.0, 0.03), "level with the fingertips, across the closing direction: both fingers close side on"),
    "Overview": View((1.0, -0.9, 0.7), "the robot, the table and any compared runs"),
}
DEFAULT = "Hand"


def focus(tips: np.ndarray, obj: np.ndarray) -> np.ndarray:
    """Where to look: just above the object's centre, where the fingertips meet it (the
    fingertips, when the object is unknown: a robot)."""
    if np.all(np.isfinite(obj)):
        return obj + np.array([0.0, 0.0, 0.02])
    return np.mean(tips, axis=0)


def place(camera, view: View, target: np.ndarray, clear_right_px: float = 0.0,
          canvas_px: tuple[int, int] = (910, 720)) -> None:
    """Put one client's (or the initial) camera at ``view`` around ``target``. With
    ``clear_right_px``, ``target`` shows in the middle of the view left of that many pixels on
    its right (a panel floating there), on the client's canvas, or ``canvas_px`` (width, height)
    for a camera that has not reported one."""
    target = np.asarray(target, dtype=float)
    offset = np.array(view.offset, dtype=float)
    camera.fov = FOV
    if clear_right_px:
        width, height = (getattr(camera, "image_width", 0), getattr(camera, "image_height", 0))
        if not (width > 0 and height > 0):
            width, height = canvas_px
        right = np.cross(-offset, [0.0, 0.0, 1.0])  # the camera's right, looking along −offset with +z up
        half_width = np.linalg.norm(offset) * math.tan(FOV / 2) * width / height  # of the view at the target
        target = target + right / np.linalg.norm(right) * half_width * (clear_right_px / width)
    camera.position = tuple(target + offset)
    camera.look_at = tuple(target)


class Follow:
    """Keeps each following browser's camera at its offset from the moving focus."""

    def __init__(self, server: viser.ViserServer):
        self.server = server
        self.on = False
        self._last: np.ndarray | None = None

    def update(self, target: np.ndarray) -> None:
        if not self.on:
            self._last = None
            return
        if self._last is not None and np.linalg.norm(target - self._last) < FOLLOW_STEP:
            return
        first, shift = self._last is None, target - (self._last if self._last is not None else target)
        self._last = target.copy()
        for client in self.server.get_clients().values():
            cam = client.camera
            try:
                if first:
                    cam.look_at = tuple(target)  # turn to the hand, then keep the offset
                else:
                    cam.position = tuple(np.array(cam.position) + shift)  # moves look_at with it
            except AssertionError:  # a browser that has not reported its camera yet
                continue
