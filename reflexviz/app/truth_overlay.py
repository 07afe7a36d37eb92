"""What the simulator knows, drawn beside what the controller sees: each tip's true contact as a
hollow marker and its true normal as a thin line, in their own colour, toggleable. Frames carry
a truth only in simulation and in replays of simulated logs; on a robot there is none and the
overlay and its toggle stay hidden."""

from __future__ import annotations

import math

import numpy as np
import viser

from reflexviz.app.changes import assign
from reflexviz.backends.truth import ContactTruth
from reflexviz.grasp.stability import mean_angle_label
from reflexviz.runtime.session import Frame

COLOUR = (0, 200, 220)  # cyan: the sensed overlays are yellow
LABEL = "true contacts"
NORMAL_LENGTH = 0.03  # m, as the sensed normals' arrows
HIDDEN = np.zeros((1, 2, 3))


def _sensed_angle(frame: Frame) -> bool:
    return frame.info is not None and bool(np.isfinite(frame.info.angles).all())


def _true_angle(frame: Frame) -> bool:
    return frame.truth is not None and bool(np.isfinite(frame.truth.angles).all())


def angle_known(frame: Frame) -> bool:
    """Whether ½(φ₁+φ₂) is known, sensed or true (every tip touches, as sensed or truly)."""
    return _sensed_angle(frame) or _true_angle(frame)


def angle_text(frame: Frame) -> str:
    """½(φ₁+φ₂) sensed (one sample), averaged (the stability decision's, when it averages) and
    true side by side, for its label ("–" where not every tip touches)."""
    sensed = f"{math.degrees(frame.info.mean_angle):.1f}°" if _sensed_angle(frame) else "–"
    text = f"{mean_angle_label(frame.robot.num_fingers)} = {sensed} sensed"
    if frame.info is not None and frame.info.estimated_angles is not None:
        averaged = frame.info.estimated_mean_angle
        text += f" · {math.degrees(averaged):.1f}° averaged" if _sensed_angle(frame) and math.isfinite(averaged) \
            else " · – averaged"
    if frame.truth is None:
        return text
    true = f"{math.degrees(frame.truth.mean_angle):.1f}°" if _true_angle(frame) else "–"
    return f"{text} · {true} true"


class TruthOverlay:
    """Hollow markers at the true contacts, thin lines along the true normals, and the toggle
    (made in the GUI folder open when it is built)."""

    def __init__(self, server: viser.ViserServer, num_tips: int):
        sc = server.scene
        self.markers = [sc.add_icosphere(f"/overlays/true_contact{i}", radius=0.0045, color=COLOUR, subdivisions=1,
                                         wireframe=True, visible=False) for i in range(num_tips)]
        # One handle per finger: a batch of changing count sends its points and colours apart.
        self.normals = [sc.add_line_segments(f"/overlays/true_normal{i}", HIDDEN, COLOUR, thickness=1.0,
                                             thickness_units="screen", visible=False) for i in range(num_tips)]
        self.toggle = server.gui.add_checkbox(LABEL, True, visible=False,
                                              hint="The simulator's contacts and normals (hollow, cyan); "
                                                   "the controller never sees them")

    @property
    def enabled(self) -> bool:
        return bool(self.toggle.value)

    def update(self, truth: ContactTruth | None) -> None:
        self.toggle.visible = truth is not None
        touching = truth.touching if truth is not None else np.zeros(len(self.markers), dtype=bool)
        show = self.enabled and truth is not None
        for i, (marker, normal) in enumerate(zip(self.markers, self.normals)):
            marker.visible = normal.visible = bool(show and touching[i])
            if marker.visible:
                c = truth.contacts[i]
                assign(marker, "position", c)
                assign(normal, "points", np.stack([c, c + NORMAL_LENGTH * truth.normals[i]])[None])
