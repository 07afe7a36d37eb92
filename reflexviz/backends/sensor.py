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


def tip_contact(m: mujoco.MjModel, d: mujoco.MjData, tip_geom: int, is_robot: np.ndarray) -> tuple[float, np.ndarray]:
    """Total normal force on a tip geom from non-robot geoms and its force-weighted contact point.
    ``is_robot``: (ngeom,) bool, the geoms whose contacts with the tip do not count."""
    total, point = 0.0, np.zeros(3)
    wrench = np.zeros(6)
    contacts = d.contact
    for k in range(d.ncon):  # a Python loop: a grasp has a handful of contacts, fewer than numpy's overhead
        g1, g2 = contacts.geom1[k], contacts.geom2[k]
        if g1 == tip_geom:
            other = g2
        elif g2 == tip_geom:
            other = g1
        else:
            continue
        if is_robot[other]:
            continue
        mujoco.mj_contactForce(m, d, k, wrench)
        fn = abs(wrench[0])
        total += fn
        point += fn * contacts.pos[k]
    return total, (point / total if total > 0 else np.full(3, np.nan))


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
