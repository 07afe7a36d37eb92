"""The simulated joint servos' position targets, advanced once per physics step (compiled: five
steps a control period, each of a handful of numpy calls on 15 joints, were a tenth of an
episode's wall time beside MuJoCo's own stepping)."""

from __future__ import annotations

import math

from numba import njit
from numba import types as nt

from reflexviz._compiled import arg, result


@njit(nt.float64(nt.float64, nt.float64), cache=True, inline="always")
def _lower(a, b):
    """numpy's minimum: NaN if either is."""
    return math.nan if math.isnan(a) or math.isnan(b) else (a if a <= b else b)


@njit(nt.float64(nt.float64, nt.float64), cache=True, inline="always")
def _upper(a, b):
    """numpy's maximum: NaN if either is."""
    return math.nan if math.isnan(a) or math.isnan(b) else (a if a >= b else b)


@njit(nt.void(result(1), arg(1), arg(1), arg(1), arg(1), arg(1)), cache=True)
def follow(target, step, q, windup, q_min, q_max):
    """``target`` += ``step`` in place, then kept within ``windup`` of the joints ``q`` (a servo's
    target runs at most that far ahead of its joint) and inside [q_min, q_max], in that order."""
    for j in range(target.shape[0]):
        t = target[j] + step[j]
        t = _lower(t, q[j] + windup[j])
        t = _upper(t, q[j] - windup[j])
        t = _lower(t, q_max[j])
        target[j] = _upper(t, q_min[j])
