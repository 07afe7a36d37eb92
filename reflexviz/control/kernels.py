"""The control step's per-tick maths, compiled: one tactile sample's m fingertips, one joint box.

On the (m, 3) arrays of one sample each numpy call costs about a microsecond whatever it
computes, and the grasp maths of one adjusting tick made about thirty of them (issue 16's
profile: 35 of its 110 µs). These kernels compute the same equations over one sample in one
call each, compiled by numba when this module is imported (explicit signatures, cached on
disk), so no tick ever waits for a compiler. :mod:`reflexviz.grasp` stays the definition and
the batch form (studies, views, tests); ``tests/test_kernels.py`` holds each kernel to it.
Float arguments and results only; NaN compares False, as in numpy.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numba import types as nt

from reflexviz._compiled import arg, result
from reflexviz.grasp.stability import COINCIDENT

_TINY = 1e-9
"""A contact offset on the tip shorter than this (m) gives no direction: no contact."""


@njit(nt.Tuple((result(1, nt.boolean), result(2), result(2), result(2)))(
    arg(2), arg(1, nt.boolean), arg(3), arg(2), arg(1)), cache=True)
def tip_contacts(points, contact, R, x, radii):
    """For each finger i: whether it touches (its sensor says so and its contact point lies off
    the tip's centre), its unit contact direction in the tip frame, its outward normal
    n_i = R_i · direction and its contact point c_i = x_i + r_i n_i (NaN rows where it does not
    touch). ``points``: the sensed contact points in the tip frames; a NaN point is no contact, an
    infinite one touches with no direction (NaN rows, which the mode update refuses: a fault).
    The direction is taken scaled by the largest coordinate, so that no size of point overflows
    to a zero normal (a point of 1e200 m read as n = 0 and φ = 0: a false stable grasp)."""
    m = points.shape[0]
    touch = np.zeros(m, dtype=np.bool_)
    local, n, c = np.full((m, 3), np.nan), np.full((m, 3), np.nan), np.full((m, 3), np.nan)
    for i in range(m):
        p0, p1, p2 = points[i, 0], points[i, 1], points[i, 2]
        if not contact[i] or p0 != p0 or p1 != p1 or p2 != p2:
            continue
        big = max(abs(p0), abs(p1), abs(p2))
        if big == math.inf:
            touch[i] = True
            continue
        if not big > 0:
            continue
        p0, p1, p2 = p0 / big, p1 / big, p2 / big
        length = math.sqrt(p0 * p0 + p1 * p1 + p2 * p2)  # in [1, √3]
        if not big * length > _TINY:
            continue
        touch[i] = True
        local[i, 0], local[i, 1], local[i, 2] = p0 / length, p1 / length, p2 / length
        for k in range(3):
            n[i, k] = R[i, k, 0] * local[i, 0] + R[i, k, 1] * local[i, 1] + R[i, k, 2] * local[i, 2]
            c[i, k] = x[i, k] + radii[i] * n[i, k]
    return touch, local, n, c


@njit(result(1)(arg(2), arg(2)), cache=True)
def angles(a, b):
    """∠(a_i, b_i) = atan2(‖a_i × b_i‖, a_iᵀb_i) per row (:func:`reflexviz.grasp.geometry.angle`):
    the sensing angles θ_i of eq. 5 from the tips' reference and contact directions."""
    m = a.shape[0]
    out = np.empty(m)
    for i in range(m):
        x0 = a[i, 1] * b[i, 2] - a[i, 2] * b[i, 1]
        x1 = a[i, 2] * b[i, 0] - a[i, 0] * b[i, 2]
        x2 = a[i, 0] * b[i, 1] - a[i, 1] * b[i, 0]
        dot = a[i, 0] * b[i, 0] + a[i, 1] * b[i, 1] + a[i, 2] * b[i, 2]
        out[i] = math.atan2(math.sqrt(x0 * x0 + x1 * x1 + x2 * x2), dot)
    return out


@njit(nt.Tuple((result(1), result(3)))(arg(2), arg(2), arg(2), nt.boolean), cache=True)
def antipodal_angles(c, n, W, gradients):
    """φ_j = ∠(n̄_j, d_j), d_j = Σ_i W[j, i] c_i (eq. 10; W the robot's opposition of its fingers,
    :func:`reflexviz.grasp.stability.opposition`: for two fingers d₁ = c₂ − c₁), n̄_j the unit mean
    of the normals of j's side (the i with W[j, i] < 0; n_j on a side of one), and, if
    ``gradients``, G[j, i] = ∇_{c_i} φ_j = W[j, i] (x_j × d_j) / (‖d_j‖² ‖x_j‖) with x_j = n_j × d_j
    (else G is left empty, (0, 0, 0)):
    :meth:`reflexviz.grasp.stability.AntipodalStability.angles_and_gradients`. Coincident
    contacts give φ = π/2; where the gradient is undefined (sin φ ≤ 1e-9, or coincident contacts) it is zero."""
    m = c.shape[0]
    phi = np.empty(m)
    G = np.zeros((m, m, 3)) if gradients else np.zeros((0, 0, 0))
    nbar = np.empty((m, 3))
    for j in range(m):
        side = 0
        s0 = s1 = s2 = 0.0
        for i in range(m):
            if W[j, i] < 0.0:
                side += 1
                s0 += n[i, 0]
                s1 += n[i, 1]
                s2 += n[i, 2]
        if side == 1:
            nbar[j, 0], nbar[j, 1], nbar[j, 2] = n[j, 0], n[j, 1], n[j, 2]
        else:
            norm = max(math.sqrt(s0 * s0 + s1 * s1 + s2 * s2), 1e-300)
            nbar[j, 0], nbar[j, 1], nbar[j, 2] = s0 / norm, s1 / norm, s2 / norm
    n = nbar
    for j in range(m):
        w = W[j, j]
        d0, d1, d2 = w * c[j, 0], w * c[j, 1], w * c[j, 2]
        for i in range(m):
            if i != j:
                w = W[j, i]
                d0 += w * c[i, 0]
                d1 += w * c[i, 1]
                d2 += w * c[i, 2]
        x0 = n[j, 1] * d2 - n[j, 2] * d1
        x1 = n[j, 2] * d0 - n[j, 0] * d2
        x2 = n[j, 0] * d1 - n[j, 1] * d0
        xx, dd = x0 * x0 + x1 * x1 + x2 * x2, d0 * d0 + d1 * d1 + d2 * d2
        s = math.sqrt(xx)
        apart = dd > COINCIDENT * COINCIDENT
        phi[j] = math.atan2(s, n[j, 0] * d0 + n[j, 1] * d1 + n[j, 2] * d2) if apart else math.pi / 2
        if gradients and apart and xx > 1e-18 * dd:
            k = dd * s
            g0, g1, g2 = (x1 * d2 - x2 * d1) / k, (x2 * d0 - x0 * d2) / k, (x0 * d1 - x1 * d0) / k
            for i in range(m):
                wi = W[j, i]
                G[j, i, 0], G[j, i, 1], G[j, i, 2] = wi * g0, wi * g1, wi * g2
    return phi, G


@njit(result(2)(arg(3), arg(2), nt.float64, arg(1), arg(2)), cache=True)
def adjustment_velocities(G, n, speed, normal_speed, mask):
    """ẋ_i = −V_a (I − n_i n_iᵀ) g_i − V_{n,i} n_i (eq. 14, a V_n per finger:
    :func:`reflexviz.grasp.force_regulated_normal_speeds`), g_i = Σ_j M[j, i] G[j, i] with ``mask`` M
    the cross-finger selection for CFGD (eq. 11, :func:`reflexviz.grasp.stability.cross_finger_mask`:
    the other finger for two) or all ones for PGD, g_i = ∇_{c_i} f (eq. 4):
    :func:`reflexviz.grasp.cfgd_field` / :func:`~reflexviz.grasp.pgd_field`, then
    :func:`~reflexviz.grasp.with_normal_bias`, for unit normals."""
    m = n.shape[0]
    v = np.empty((m, 3))
    for i in range(m):
        g0 = g1 = g2 = 0.0
        for j in range(m):
            if mask[j, i] != 0.0:
                g0 += G[j, i, 0]
                g1 += G[j, i, 1]
                g2 += G[j, i, 2]
        gn = g0 * n[i, 0] + g1 * n[i, 1] + g2 * n[i, 2]
        v[i, 0] = -speed * (g0 - gn * n[i, 0]) - normal_speed[i] * n[i, 0]
        v[i, 1] = -speed * (g1 - gn * n[i, 1]) - normal_speed[i] * n[i, 1]
        v[i, 2] = -speed * (g2 - gn * n[i, 2]) - normal_speed[i] * n[i, 2]
    return v


@njit(nt.void(arg(2), arg(1), nt.float64, arg(1), result(2)), cache=True)
def joint_box(limits, q, horizon, v, out):
    """out[0] ≤ q̇ ≤ out[1] with out[b] = clip((limits[b] − q)/H, −v, v) (NaN stays NaN, as in
    numpy): :class:`reflexviz.control.limits.JointBox`, whose ``limits`` are (q_min, q_max)."""
    for b in range(2):
        for k in range(q.shape[0]):
            out[b, k] = np.maximum(np.minimum((limits[b, k] - q[k]) / horizon, v[k]), -v[k])
