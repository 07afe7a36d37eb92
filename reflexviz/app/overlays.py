"""What the controller sees, drawn in the scene: contact points, normals, the contact line,
the angle arcs φ_i (eq. 10), the sensing caps and θ_i (eq. 5), the desired velocities."""

from __future__ import annotations

import math

import numpy as np
import viser

from reflexviz.runtime.session import Frame
from reflexviz.grasp.geometry import angle

ARROW_LENGTH = 0.03  # m, for unit normals
VELOCITY_SCALE = 1.0  # s: a desired velocity v is drawn as the arrow v · this
ARC_RADIUS = 0.02
ARC_POINTS = 16
DASHES = 12
HIDDEN = np.zeros((1, 2, 3))

NAMES = ("contacts", "normals", "contact line", "angle arcs", "sensing caps", "desired velocities")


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


def _coloured(points: np.ndarray, rgb: tuple[int, int, int]) -> np.ndarray:
    """Per-vertex colours for segments or arrows of shape (k, 2, 3)."""
    return np.broadcast_to(np.array(rgb, dtype=np.uint8), points.shape).copy()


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


class Overlays:
    """Handles created once; every update changes their points, colours and visibility."""

    def __init__(self, server: viser.ViserServer, num_tips: int, tip_radius: np.ndarray, reference_dirs: np.ndarray):
        self.server = server
        self.m = num_tips
        self.tip_radius = tip_radius
        self.reference_dirs = reference_dirs
        sc = server.scene
        self.enabled = {n: True for n in NAMES}
        self.contact_points = [sc.add_icosphere(f"/overlays/contact{i}", radius=0.004, color=(255, 220, 0), visible=False)
                               for i in range(num_tips)]
        self.normals = sc.add_arrows("/overlays/normals", HIDDEN, (255, 220, 0), shaft_radius=0.0012,
                                     head_radius=0.003, head_length=0.006, visible=False)
        self.line = sc.add_line_segments("/overlays/contact_line", HIDDEN, (240, 240, 240), thickness=2.0,
                                         thickness_units="screen", visible=False)
        self.arcs = [sc.add_line_segments(f"/overlays/arc{i}", HIDDEN, (255, 0, 0), thickness=4.0,
                                          thickness_units="screen", visible=False) for i in range(num_tips)]
        self.arc_labels = [sc.add_label(f"/overlays/arc_label{i}", "", visible=False, font_screen_scale=0.8)
                           for i in range(num_tips)]
        self.caps = [sc.add_line_segments(f"/overlays/cap{i}", HIDDEN, (80, 170, 255), thickness=2.0,
                                          thickness_units="screen", visible=False) for i in range(num_tips)]
        self.cap_labels = [sc.add_label(f"/overlays/cap_label{i}", "", visible=False, font_screen_scale=0.7)
                           for i in range(num_tips)]
        self.velocities = sc.add_arrows("/overlays/velocities", HIDDEN, (230, 60, 230), shaft_radius=0.001,
                                        head_radius=0.0025, head_length=0.005, visible=False)

    def set_enabled(self, name: str, on: bool) -> None:
        if name not in self.enabled:
            raise ValueError(f"unknown overlay {name!r}; expected one of {NAMES}")
        self.enabled[name] = bool(on)

    def update(self, frame: Frame, threshold_deg: float, delta_deg: float) -> None:
        info = frame.info
        touch = info.in_contact if info is not None else np.zeros(self.m, dtype=bool)
        c = info.contacts if info is not None else np.full((self.m, 3), np.nan)
        n = info.normals if info is not None else np.full((self.m, 3), np.nan)
        on = self.enabled
        for i, h in enumerate(self.contact_points):
            h.visible = bool(on["contacts"] and touch[i])
            if touch[i]:
                h.position = c[i]
        if on["normals"] and touch.any():
            # n_i, the tip's outward normal, points into the object: at an antipodal grasp
            # the arrows lie on the contact line, pointing at each other.
            k = np.flatnonzero(touch)
            pts = np.stack([c[k], c[k] + ARROW_LENGTH * n[k]], axis=1)
            self.normals.points = pts
            self.normals.colors = _coloured(pts, (255, 220, 0))
            self.normals.visible = True
        else:
            self.normals.visible = False
        both = bool(touch.all()) and info is not None
        self.line.visible = bool(on["contact line"] and both)
        if self.line.visible:
            pts = dashed_segments(c[0], c[1]) if self.m == 2 else polyline_segments(np.vstack([c, c[:1]]))
            self.line.points = pts
            self.line.colors = _coloured(pts, (240, 240, 240))
        threshold = math.radians(threshold_deg)
        for i in range(self.m):
            show = bool(on["angle arcs"] and both)
            self.arcs[i].visible = self.arc_labels[i].visible = show
            if show:
                others = (np.sum(c, axis=0) - c[i]) / (self.m - 1)
                d = others - c[i]
                if np.linalg.norm(d) > 1e-9:
                    phi = float(info.angles[i])
                    pts = polyline_segments(arc_points(c[i], n[i], d))
                    self.arcs[i].points = pts
                    self.arcs[i].colors = _coloured(pts, angle_colour(phi, threshold))
                    self.arc_labels[i].text = f"φ{i + 1} {math.degrees(phi):.1f}°"
                    self.arc_labels[i].position = c[i] + 1.3 * ARC_RADIUS * (n[i] + d / np.linalg.norm(d)) / 2
        delta = math.radians(delta_deg)
        for i in range(self.m):
            show = bool(on["sensing caps"])
            self.caps[i].visible = show
            self.cap_labels[i].visible = bool(show and touch[i] and info is not None)
            if show:
                axis = frame.tip_R[i] @ self.reference_dirs[i]
                r = 1.02 * self.tip_radius[i]
                pts = polyline_segments(cap_circle(frame.tip_x[i], axis, r, min(delta, math.pi - 1e-3)))
                self.caps[i].points = pts
                if self.cap_labels[i].visible:
                    theta = float(info.sensing_angles[i]) if math.isfinite(float(info.sensing_angles[i])) else \
                        float(angle(axis, c[i] - frame.tip_x[i]))
                    self.cap_labels[i].text = f"θ{i + 1} {math.degrees(theta):.0f}°"
                    self.cap_labels[i].position = frame.tip_x[i] + 1.6 * self.tip_radius[i] * axis
                    self.caps[i].colors = _coloured(pts, (80, 170, 255) if theta <= delta else (255, 120, 40))
        if on["desired velocities"] and info is not None and np.any(np.abs(info.linear) > 0):
            start = np.where(touch[:, None], c, frame.tip_x)
            pts = np.stack([start, start + VELOCITY_SCALE * info.linear], axis=1)
            self.velocities.points = pts
            self.velocities.colors = _coloured(pts, (230, 60, 230))
            self.velocities.visible = True
        else:
            self.velocities.visible = False
