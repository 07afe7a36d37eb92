"""What the controller sees, drawn in the scene from the step's own :class:`StepInfo`: contact
points, normals n_i, the contact line, the angle arcs φ_i (eq. 10), the sensing caps and θ_i
(eq. 5), the sensed forces and the desired velocities; one label per finger and one for
½(φ₁+φ₂), sensed and true, under the fingertips.

Everything here lies at or inside the object (the normals point into it, toward the other
contact), so the app draws the object translucent during a grasp. Labels are screen-space
text placed outside the fingertips, clear of one another.

The mean angle is a label beside the fingers' labels, not a line of the app's readout: viser
draws labels into the WebGL canvas and takes a new text into them one frame after it applied
the message (the text reaches its label renderer in a React effect that runs once that frame
is drawn), while HTML shows it at once; so a readout beside the labels told a later tick than
they did whenever the page drew slower than the server sent. Labels set in one message batch
are redrawn together, in one frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import viser

from reflexviz.app.changes import assign
from reflexviz.app.truth_overlay import angle_known, angle_text
from reflexviz.grasp.geometry import angle
from reflexviz.runtime.session import Frame

NORMAL_LENGTH = 0.03  # m, for unit normals: the arcs close on their tips
FORCE_SCALE = 0.01  # m per N of sensed normal force (MuJoCo's viewer scales its contact forces likewise)
VELOCITY_SCALE = 1.0  # s: a desired velocity v is drawn as the arrow v · this
ARC_RADIUS = 0.03
ARC_POINTS = 16
DASHES = 12
LABEL_OFFSET = 0.03  # m beyond the fingertip, away from the object
MEAN_BELOW = 0.04  # m: the mean angle's label under the fingertips' centre, with no camera to go by
MEAN_GAP_PX = 30  # the mean angle's label this far below the lower finger label on the screen
HIDDEN = np.zeros((1, 2, 3))  # the points of a handle not shown yet

CONTACT = (0, 220, 255)  # not the fingertips' yellow
NORMAL = (255, 220, 0)
FORCE = (235, 70, 20)
LINE = (0, 0, 0)
CAP = (40, 90, 255)
CAP_OUT = (255, 120, 40)
VELOCITY = (230, 60, 230)
SPRING = (20, 160, 220)

NAMES = ("contacts", "normals", "forces", "contact line", "angle arcs", "sensing caps", "desired velocities")


def angle_colour(phi: float, threshold: float) -> tuple[int, int, int]:
    """Green below the threshold, red at and above twice it, blended between."""
    s = float(np.clip((phi - threshold) / max(threshold, 1e-9), 0.0, 1.0)) if math.isfinite(phi) else 1.0
    return (int(40 + 200 * s), int(190 - 150 * s), 60)


def arc_points(centre: np.ndarray, a: np.ndarray, b: np.ndarray, radius: float = ARC_RADIUS, k: int = ARC_POINTS) -> np.ndarray:
    """Points on the arc at ``centre`` from direction a to direction b (slerp), (k, 3)."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    omega = float(angle(a, b))
    if omega < 1e-6:
        return np.repeat(centre[None] + radius * a, k, axis=0)
    t = np.linspace(0.0, 1.0, k)[:, None]
    dirs = (np.sin((1 - t) * omega) * a + np.sin(t * omega) * b) / math.sin(omega)
    return centre + radius * dirs


def turned(a: np.ndarray, toward: np.ndarray, phi: float) -> np.ndarray:
    """The unit direction at angle ``phi`` from ``a`` in the plane of a and ``toward``, on toward's side."""
    a = a / np.linalg.norm(a)
    w = toward - np.dot(toward, a) * a
    if np.linalg.norm(w) < 1e-12:
        return a
    w /= np.linalg.norm(w)
    return math.cos(phi) * a + math.sin(phi) * w


def polyline_segments(points: np.ndarray) -> np.ndarray:
    return np.stack([points[:-1], points[1:]], axis=1)


def dashed_segments(p: np.ndarray, q: np.ndarray, dashes: int = DASHES) -> np.ndarray:
    t = np.linspace(0.0, 1.0, 2 * dashes)
    pts = p + t[:, None] * (q - p)
    return np.stack([pts[0::2], pts[1::2]], axis=1)


def cap_circle(centre: np.ndarray, axis: np.ndarray, radius: float, half_angle: float, k: int = 32) -> np.ndarray:
    """The boundary of the sensing cap θ ≤ δ on the tip sphere, as a closed polyline (k+1, 3)."""
    axis = axis / np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    s = np.linspace(0, 2 * math.pi, k + 1)[:, None]
    return centre + radius * (math.cos(half_angle) * axis + math.sin(half_angle) * (np.cos(s) * u + np.sin(s) * v))


def _segments(server: viser.ViserServer, name: str, rgb: tuple[int, int, int], thickness: float):
    """Line segments with per-vertex colours from the start: a handle created with one colour
    and given per-vertex colours later draws white in the browser (its material keeps the
    shader it was built with)."""
    return server.scene.add_line_segments(name, HIDDEN, segment_colours(HIDDEN, rgb), thickness=thickness,
                                          thickness_units="screen", visible=False)


def _arrows(server: viser.ViserServer, name: str, rgb: tuple[int, int, int], shaft: float, head: float, length: float,
            count: int = 1):
    """``count`` arrows, the number every update sends: a batch whose count changes sends its points
    and its colours apart, and a page that connects between the two logs "Invalid batched_colors
    length" and draws none."""
    hidden = np.zeros((count, 2, 3))
    return server.scene.add_arrows(name, hidden, arrow_colours(hidden, rgb), shaft_radius=shaft, head_radius=head,
                                   head_length=length, visible=False)


def segment_colours(points: np.ndarray, rgb: tuple[int, int, int]) -> np.ndarray:
    """Per-vertex colours of line segments (k, 2, 3), as viser expects them."""
    return np.broadcast_to(np.array(rgb, dtype=np.uint8), points.shape).copy()


def arrow_colours(points: np.ndarray, rgb: tuple[int, int, int]) -> np.ndarray:
    """One colour per arrow (k, 3) for arrows of shape (k, 2, 3), as viser expects them."""
    return np.broadcast_to(np.array(rgb, dtype=np.uint8), (points.shape[0], 3)).copy()


def finger_label(i: int, phi: float, theta: float, force: float) -> str:
    """φ_i (when every finger touches), θ_i (when known) and the sensed force F_i of finger i."""
    parts = [f"F{i + 1} {force:.1f} N"]
    if math.isfinite(phi):
        parts.insert(0, f"φ{i + 1} {math.degrees(phi):.1f}°")
    if math.isfinite(theta):
        parts.append(f"θ{i + 1} {math.degrees(theta):.0f}°")
    return " · ".join(parts)


@dataclass(frozen=True)
class View:
    """A page's camera, as much of it as placing text on its screen needs."""

    eye: np.ndarray
    target: np.ndarray
    up: np.ndarray
    fov: float  # vertical, rad
    height_px: int

    @staticmethod
    def of(server: viser.ViserServer) -> "View | None":
        """The camera of the page connected first (None: no page, or one that has not said yet)."""
        clients = server.get_clients()
        if not clients:
            return None
        camera = clients[min(clients)].camera
        try:
            view = View(np.asarray(camera.position, dtype=float), np.asarray(camera.look_at, dtype=float),
                        np.asarray(camera.up_direction, dtype=float), float(camera.fov), int(camera.image_height))
        except (AttributeError, TypeError, ValueError):  # the page's first camera message has not come
            return None
        forward = view.target - view.eye
        ok = np.all(np.isfinite(forward)) and np.linalg.norm(forward) > 1e-9 and view.height_px > 0 \
            and np.linalg.norm(np.cross(forward, view.up)) > 1e-9 and 0 < view.fov < math.pi
        return view if ok else None


def under_on_screen(points: np.ndarray, base: np.ndarray, view: View, gap_px: float) -> np.ndarray | None:
    """``base`` moved straight down the screen (along the camera's up, at its own depth) to
    ``gap_px`` below the lowest of ``points`` as the camera sees them (perspective); None when
    ``base`` or a point is not in front of the camera."""
    forward = (view.target - view.eye) / np.linalg.norm(view.target - view.eye)
    rel = points - view.eye
    depths, depth = rel @ forward, float((base - view.eye) @ forward)
    if depth <= 0 or not np.all(depths > 0):
        return None
    up = view.up - (view.up @ forward) * forward
    up /= np.linalg.norm(up)
    metres_per_px = 2.0 * depth * math.tan(view.fov / 2) / view.height_px
    lowest = float(np.min(rel @ up / depths)) * depth  # each point's height on the screen, at base's depth
    return base + (lowest - gap_px * metres_per_px - float((base - view.eye) @ up)) * up


class Overlays:
    """Handles created once; every update changes their points, colours and visibility (points
    and positions only where they moved by more than the page shows: :func:`changes.assign`)."""

    def __init__(self, server: viser.ViserServer, num_tips: int, tip_radius: np.ndarray, reference_dirs: np.ndarray):
        self.server = server
        self.m = num_tips
        self.tip_radius = tip_radius
        self.reference_dirs = reference_dirs
        sc = server.scene
        self.enabled = {n: True for n in NAMES}
        self.contact_points = [sc.add_icosphere(f"/overlays/contact{i}", radius=0.004, color=CONTACT, visible=False)
                               for i in range(num_tips)]
        # One arrow handle per finger for what some fingers lack: a batch whose count of arrows
        # changes sends its points and its colours apart, and a page that takes one without the
        # other (a page connecting mid-grasp) logs "Invalid batched_colors length" and draws none.
        self.normals = [_arrows(server, f"/overlays/normal{i}", NORMAL, 0.0008, 0.0025, 0.005) for i in range(num_tips)]
        self.forces = [_arrows(server, f"/overlays/force{i}", FORCE, 0.0018, 0.0035, 0.006) for i in range(num_tips)]
        self.line = _segments(server, "/overlays/contact_line", LINE, 3.0)
        self.arcs = [_segments(server, f"/overlays/arc{i}", (255, 0, 0), 7.0) for i in range(num_tips)]
        self.caps = [_segments(server, f"/overlays/cap{i}", CAP, 2.0) for i in range(num_tips)]
        self.labels = [sc.add_label(f"/overlays/label{i}", "", visible=False, font_screen_scale=1.3,
                                    anchor="center-center") for i in range(num_tips)]
        self.mean_label = sc.add_label("/overlays/mean_angle", "", visible=False, font_screen_scale=1.3,
                                       anchor="center-center")  # as the fingers': drawn in one group with them
        self.velocities = _arrows(server, "/overlays/velocities", VELOCITY, 0.001, 0.0025, 0.005, num_tips)
        self.spring = _segments(server, "/overlays/spring", SPRING, 3.0)

    def set_enabled(self, name: str, on: bool) -> None:
        if name not in self.enabled:
            raise ValueError(f"unknown overlay {name!r}; expected one of {NAMES}")
        self.enabled[name] = bool(on)

    def show_spring(self, start: np.ndarray | None, end: np.ndarray | None) -> None:
        """The drag spring from the object to where it is pulled (None: no pull)."""
        if start is None or end is None or not np.all(np.isfinite(start)):
            self.spring.visible = False
            return
        pts = dashed_segments(np.asarray(start, dtype=float), np.asarray(end, dtype=float), 8)
        assign(self.spring, "points", pts)
        self.spring.colors = segment_colours(pts, SPRING)
        self.spring.visible = True

    def update(self, frame: Frame, threshold_deg: float, delta_deg: float, text: bool = True) -> None:
        """Draw ``frame``'s step; arcs are coloured against ``threshold_deg`` and caps against
        ``delta_deg`` (the parameters the step ran with: the live ones, or a log's). ``text``: the
        labels' text too (the app refreshes it with its readouts; the first step's at once); the
        fingers' and the mean angle's are set together, so that the page draws them from one tick."""
        info = frame.info
        on = self.enabled
        if info is None:
            for h in (*self.contact_points, *self.normals, *self.forces, self.line, *self.arcs, *self.labels,
                      self.mean_label, self.velocities):
                h.visible = False
            self._caps(frame, None, math.radians(delta_deg))
            return
        touch, c, n = info.in_contact, info.contacts, info.normals
        for i, h in enumerate(self.contact_points):
            h.visible = bool(on["contacts"] and touch[i])
            if touch[i]:
                assign(h, "position", c[i])
        force = np.nan_to_num(frame.forces)
        for i in range(self.m):
            self._arrow(self.normals[i], c[i], c[i] + NORMAL_LENGTH * n[i], on["normals"] and touch[i])
            self._arrow(self.forces[i], c[i], c[i] + FORCE_SCALE * force[i] * n[i],
                        on["forces"] and touch[i] and force[i] > 1e-3)
        both = bool(touch.all())
        self.line.visible = bool(on["contact line"] and both)
        if self.line.visible:
            pts = dashed_segments(c[0], c[1]) if self.m == 2 else polyline_segments(np.vstack([c, c[:1]]))
            assign(self.line, "points", pts)
            self.line.colors = segment_colours(pts, LINE)
        threshold = math.radians(threshold_deg)
        for i in range(self.m):
            show = bool(on["angle arcs"] and both and math.isfinite(float(info.angles[i])))
            self.arcs[i].visible = show
            if show:
                phi = float(info.angles[i])
                toward = frame.robot.opposition[i] @ c  # d_i, the side of n_i the arc opens to (eq. 10)
                pts = polyline_segments(arc_points(c[i], n[i], turned(n[i], toward, phi)))
                assign(self.arcs[i], "points", pts)
                self.arcs[i].colors = segment_colours(pts, angle_colour(phi, threshold))
        self._caps(frame, info, math.radians(delta_deg))
        centre = np.mean(frame.tip_x, axis=0)
        for i, label in enumerate(self.labels):
            label.visible = bool(touch[i] and (on["angle arcs"] or on["sensing caps"] or on["forces"]))
            if label.visible:
                out = frame.tip_x[i] - centre
                out = out / max(float(np.linalg.norm(out)), 1e-9)
                assign(label, "position", frame.tip_x[i] + (self.tip_radius[i] + LABEL_OFFSET) * out + np.array([0, 0, 0.012]))
        self.mean_label.visible = bool(on["angle arcs"] and angle_known(frame))
        if self.mean_label.visible:  # under the finger labels on the page's screen, whatever its camera
            shown = [label.position for label in self.labels if label.visible]
            view = View.of(self.server) if shown else None
            placed = under_on_screen(np.array(shown), centre, view, MEAN_GAP_PX) if view is not None else None
            assign(self.mean_label, "position", placed if placed is not None else centre - np.array([0.0, 0.0, MEAN_BELOW]))
        if text or not self.mean_label.text:  # every label, shown or not: one shown later tells the others' tick
            for i, label in enumerate(self.labels):
                label.text = finger_label(i, float(info.angles[i]), float(info.sensing_angles[i]), float(force[i]))
            self.mean_label.text = angle_text(frame)
        start = np.where(touch[:, None], c, frame.tip_x)
        self._arrows(self.velocities, np.stack([start, start + VELOCITY_SCALE * info.linear], axis=1)
                     if on["desired velocities"] and np.any(np.abs(info.linear) > 0) else None, VELOCITY)

    @staticmethod
    def _arrow(handle, start: np.ndarray, end: np.ndarray, show: bool) -> None:
        """One arrow from ``start`` to ``end``, or hidden (its colour is the one it was made with)."""
        handle.visible = bool(show)
        if handle.visible:  # arrows always sent whole, with their colours (a page got them apart: see _arrows)
            handle.points = np.stack([start, end])[None]

    @staticmethod
    def _arrows(handle, points: np.ndarray | None, rgb: tuple[int, int, int]) -> None:
        """Show arrows (k, 2, 3), or hide them (None)."""
        handle.visible = points is not None
        if points is not None:  # points and colours together, every time: with the points skipped when
            handle.points = points  # unchanged, a page opened mid-grasp logged "Invalid batched_colors length"
            handle.colors = arrow_colours(points, rgb)

    def _caps(self, frame: Frame, info, delta: float) -> None:
        """The caps θ ≤ δ on the tip spheres, orange on a finger whose θ_i (the step's) is past δ."""
        for i, cap in enumerate(self.caps):
            cap.visible = bool(self.enabled["sensing caps"])
            if not cap.visible:
                continue
            axis = frame.tip_R[i] @ self.reference_dirs[i]
            pts = polyline_segments(cap_circle(frame.tip_x[i], axis, 1.02 * self.tip_radius[i],
                                               min(delta, math.pi - 1e-3)))
            theta = float(info.sensing_angles[i]) if info is not None else math.nan
            assign(cap, "points", pts)
            cap.colors = segment_colours(pts, CAP_OUT if math.isfinite(theta) and theta > delta else CAP)
