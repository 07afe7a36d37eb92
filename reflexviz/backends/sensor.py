"""Fingertip tactile sensor emulation from MuJoCo contacts (the paper's spherical sensor).

A reading is the force-weighted contact location on the tip sphere, with a contact
probability from the normal force, Gaussian location noise, latency, dropouts and a
valid sensing cap outside of which nothing is reported.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence

import mujoco
import numpy as np

from reflexviz.config import SensorParams
from reflexviz.control.signals import TactileReading

PROBABILITY_WIDTH = 0.2  # N: how sharply the probability rises around the minimum force
CAP_AZIMUTH_DEG = 90.0  # either side of the reference direction a_i, about the centre site's z axis
CAP_ELEVATION_DEG = 45.0  # either side of the plane through a_i normal to that axis


def cap_frame(reference_direction: np.ndarray) -> tuple[tuple[float, float, float], ...]:
    """The sensing cap's axes in the tip frame (the centre site's), from the tip's reference
    direction a_i (the unit direction from the centre site to the reference site): e₁ = a_i, the
    cap's centre; e₃ the site's z axis made normal to a_i, the axis the azimuth turns about;
    e₂ = e₃ × e₁. The built-in hand's a_i = (1, −1, 0)/√2 puts the cap at −135°…+45° of azimuth
    from the site's x axis, ±45° of elevation, as the real sensor's. ValueError when a_i lies
    along the site's z axis (the azimuth has no axis then)."""
    a = np.asarray(reference_direction, dtype=float)
    a = a / np.linalg.norm(a)
    e3 = np.array([0.0, 0.0, 1.0]) - a[2] * a
    if np.linalg.norm(e3) < 1e-6:
        raise ValueError("the reference site lies on the centre site's z axis: the sensing cap's azimuth "
                         "turns about that axis, so the reference site must lie off it")
    e3 /= np.linalg.norm(e3)
    return tuple(tuple(float(v) for v in e) for e in (a, np.cross(e3, a), e3))


CAP_FRAME = cap_frame(np.array([1.0, -1.0, 0.0]))  # the built-in hand's (and the real sensor's)
_NO_POINT = np.full(3, np.nan)


def in_sensing_cap(point_tip: Sequence[float] | np.ndarray,
                   frame: tuple[tuple[float, float, float], ...] = CAP_FRAME) -> bool:
    """The sensor's valid area (:func:`cap_frame`): within ±90° of azimuth of the reference
    direction and ±45° of elevation, the real sensor's."""
    x, y, z = (float(v) for v in point_tip)  # scalar math: this runs twice per control tick
    (a1, a2, a3), (b1, b2, b3), (c1, c2, c3) = frame
    u, v, w = a1 * x + a2 * y + a3 * z, b1 * x + b2 * y + b3 * z, c1 * x + c2 * y + c3 * z
    r = math.sqrt(x * x + y * y + z * z)
    azimuth = math.degrees(math.atan2(v, u))
    elevation = math.degrees(math.asin(max(-1.0, min(1.0, w / r))))
    return abs(azimuth) <= CAP_AZIMUTH_DEG and abs(elevation) <= CAP_ELEVATION_DEG


def contact_probability(force: float, min_force: float) -> float:
    e = -(force - min_force) / PROBABILITY_WIDTH
    return 0.0 if e > 700 else 1.0 / (1.0 + math.exp(e))


def tip_contacts(m: mujoco.MjModel, d: mujoco.MjData, tip_geoms: list[int], is_robot: np.ndarray
                 ) -> list[tuple[float, np.ndarray]]:
    """Each tip geom's total normal force from non-robot geoms and its force-weighted contact point
    (NaN without one), in one pass over the contacts. ``is_robot``: (ngeom,) bool, the geoms whose
    contacts with a tip do not count."""
    row = {g: i for i, g in enumerate(tip_geoms)}
    sums = [[0.0, 0.0, 0.0, 0.0] for _ in tip_geoms]  # Σ f·p (x, y, z) and Σ f per tip
    wrench = np.zeros(6)
    c = d.contact
    # Plain floats: every field access on the contacts builds an array, and a grasp has a handful
    # of contacts, fewer than numpy's overhead is worth.
    first, second, pos = c.geom1.tolist(), c.geom2.tolist(), None
    for k in range(d.ncon):
        g1, g2 = first[k], second[k]
        if g1 in row and not is_robot[g2]:
            acc = sums[row[g1]]
        elif g2 in row and not is_robot[g1]:
            acc = sums[row[g2]]
        else:
            continue
        if pos is None:
            pos = c.pos.tolist()
        mujoco.mj_contactForce(m, d, k, wrench)
        fn = abs(float(wrench[0]))
        p = pos[k]
        acc[3] += fn
        acc[0] += fn * p[0]
        acc[1] += fn * p[1]
        acc[2] += fn * p[2]
    return [(f, np.array([x / f, y / f, z / f]) if f > 0 else np.full(3, np.nan)) for x, y, z, f in sums]


class TactileEmulator:
    """One sensor per fingertip, sampled once per control period."""

    def __init__(self, params: SensorParams, num_tips: int, seed: int = 0):
        self.params = params
        self.rng = np.random.default_rng(seed)
        self._queue: deque[tuple[float, tuple[TactileReading, ...]]] = deque()
        self._delivered = tuple(TactileReading.none() for _ in range(num_tips))

    def reading(self, stamp: float, force: float, point_world: np.ndarray, x: np.ndarray, R: np.ndarray, radius: float,
                cap: tuple[tuple[float, float, float], ...] = CAP_FRAME) -> TactileReading:
        """The tip's reading of a contact at ``point_world`` (tip centre x, tip frame R), with the
        sensing ``cap`` of :func:`cap_frame`. On plain floats (it runs for every tip in every tick):
        the same noise draw and the same sums as ``R.T @ (p + noise − x)``."""
        p = self.params
        px, py, pz = point_world.tolist()
        if force < p.min_force or not (math.isfinite(px) and math.isfinite(py) and math.isfinite(pz)):
            return TactileReading(stamp, contact_probability(force, p.min_force) if force > 0 else 0.0, _NO_POINT.copy(), force)
        if p.noise_m > 0:
            ex, ey, ez = self.rng.standard_normal(3).tolist()
            px, py, pz = px + p.noise_m * ex, py + p.noise_m * ey, pz + p.noise_m * ez
        cx, cy, cz = x.tolist()
        dx, dy, dz = px - cx, py - cy, pz - cz
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R.tolist()
        u, v, w = r00 * dx + r10 * dy + r20 * dz, r01 * dx + r11 * dy + r21 * dz, r02 * dx + r12 * dy + r22 * dz
        norm = math.sqrt(u * u + v * v + w * w)
        if norm < 1e-9:
            return TactileReading(stamp, 0.0, _NO_POINT.copy(), force)
        scale = radius / norm  # on the sphere
        local = (scale * u, scale * v, scale * w)
        if p.cap_enabled and not in_sensing_cap(local, cap):
            return TactileReading(stamp, 0.0, _NO_POINT.copy(), force)
        return TactileReading(stamp, contact_probability(force, p.min_force), np.array(local), force)

    def sample(self, stamp: float, readings: tuple[TactileReading, ...]) -> tuple[TactileReading, ...]:
        """Queue this sample; deliver the newest one at least ``latency`` old (dropouts keep the last)."""
        self._queue.append((stamp, readings))
        latency = self.params.latency_ms / 1000.0
        ready = None
        while self._queue and self._queue[0][0] <= stamp - latency + 1e-9:
            ready = self._queue.popleft()[1]
        if ready is not None and not (self.params.dropout > 0 and self.rng.random() < self.params.dropout):
            self._delivered = ready
        return self._delivered
