"""Fingertip tactile sensor emulation from MuJoCo contacts (the paper's spherical sensor).

A reading is the force-weighted contact location on the tip sphere, with a contact
probability from the normal force, Gaussian location noise, latency, dropouts and a
valid sensing cap outside of which nothing is reported.
"""

from __future__ import annotations

import math
from collections import deque

import mujoco
import numpy as np

from reflexviz.config import SensorParams
from reflexviz.control.signals import TactileReading

PROBABILITY_WIDTH = 0.2  # N: how sharply the probability rises around the minimum force
CAP_AZIMUTH_DEG = (-135.0, 45.0)  # about the tip's z axis, from its forward (x) axis
CAP_ELEVATION_DEG = 45.0


def in_sensing_cap(point_tip: np.ndarray) -> bool:
    """The real sensor's valid area: ±45° in elevation and -135°..+45° in azimuth around x."""
    x, y, z = (float(v) for v in point_tip)  # scalar math: this runs twice per control tick
    r = math.sqrt(x * x + y * y + z * z)
    azimuth = math.degrees(math.atan2(y, x))
    elevation = math.degrees(math.asin(max(-1.0, min(1.0, z / r))))
    return CAP_AZIMUTH_DEG[0] <= azimuth <= CAP_AZIMUTH_DEG[1] and abs(elevation) <= CAP_ELEVATION_DEG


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

    def reading(self, stamp: float, force: float, point_world: np.ndarray, x: np.ndarray, R: np.ndarray, radius: float) -> TactileReading:
        p = self.params
        if force < p.min_force or not np.isfinite(point_world).all():
            return TactileReading(stamp, contact_probability(force, p.min_force) if force > 0 else 0.0, np.full(3, np.nan), force)
        local = R.T @ ((point_world + p.noise_m * self.rng.standard_normal(3)) - x if p.noise_m > 0 else point_world - x)
        norm = math.sqrt(float(local @ local))
        if norm < 1e-9:
            return TactileReading(stamp, 0.0, np.full(3, np.nan), force)
        local = (radius / norm) * local  # on the sphere
        if p.cap_enabled and not in_sensing_cap(local):
            return TactileReading(stamp, 0.0, np.full(3, np.nan), force)
        return TactileReading(stamp, contact_probability(force, p.min_force), local, force)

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
