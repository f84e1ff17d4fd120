"""Compiled twins of :mod:`limbkin.model.kinematics`, equal to it to the last bit.

The measurement model (eqs. 3-5, 11), its Jacobian, the angle wrap of §II-A and the box
projection (eq. 9) for one state at a time, written as scalar numba code with the same
expressions in the same order as the NumPy functions (``math.sin`` and ``math.cos`` are
the C library's, as NumPy's float64 ones; the wrap is ``np.mod``'s floating-point
remainder, Python's ``%``; no ``fastmath``, so no contraction into fused
multiply-adds).  Why: the estimators that evaluate h at every particle or every sample of a
trajectory (the RBPF, the IEKS) spend most of their time in NumPy's per-call overhead on
small arrays; these twins move that work into compiled loops without changing any output.
The layout-specialised kernels of :mod:`limbkin.estimators.codegen` are faster still but
round differently (a polynomial sine, the forearm angle's cosine from the sum formula).

The sensor table is :meth:`limbkin.model.LimbModel.sensor_table`: kind (0 accelerometer,
1 gyroscope), segment (1, 2) and distance per sensor, in the layout's channel order.

Evidence: tests/model/test_exact.py (every layout preset, states across the circle).
"""
from __future__ import annotations

import math

from numba import njit

PI = math.pi
TWO_PI = 2.0 * math.pi


@njit(cache=True, inline="always")
def wrap(a):
    """:func:`limbkin.model.kinematics.wrap_angle` of one angle: to ]-pi, pi]."""
    w = (a + PI) % TWO_PI - PI        # Python's float %: np.mod's fmod and sign fix-up
    return PI if w == -PI else w


@njit(cache=True)
def observe(x, kind, seg, dist, L, g, hv, H):
    """h(x) into ``hv`` (m,) and its Jacobian into ``H`` (m, 6) for one state ``x`` (6,):
    :meth:`LimbModel.h` and :meth:`LimbModel.jacobian` of the sensor table (kind, seg, dist)
    with upper-arm length ``L`` and gravity ``g``."""
    r = 0
    for s in range(kind.shape[0]):
        d = dist[s]
        if kind[s] == 1:                               # gyroscope, eq. (11)
            for i in range(6):
                H[r, i] = 0.0
            H[r, 1] = 1.0
            if seg[s] == 2:
                hv[r] = x[1] + x[4]
                H[r, 4] = 1.0
            else:
                hv[r] = x[1] + 0.0
            r += 1
            continue
        for i in range(6):
            H[r, i] = 0.0
            H[r + 1, i] = 0.0
        if seg[s] == 1:                                # eq. (3)
            phi, om, al = x[0], x[1], x[2]
            hv[r] = -d * om**2 - g * math.cos(phi)
            hv[r + 1] = d * al + g * math.sin(phi)
            H[r, 0] = g * math.sin(phi)
            H[r, 1] = -2.0 * d * om
            H[r + 1, 0] = g * math.cos(phi)
            H[r + 1, 2] = d
        else:                                          # eqs. (4)-(5)
            om1, al1, phi2 = x[1], x[2], x[3]
            theta = x[0] + phi2
            om = om1 + x[4]
            al = al1 + x[5]
            c2, s2 = math.cos(phi2), math.sin(phi2)
            st, ct = math.sin(theta), math.cos(theta)
            hv[r] = -L * om1**2 * c2 + L * al1 * s2 - d * om**2 - g * ct
            hv[r + 1] = L * om1**2 * s2 + L * al1 * c2 + d * al + g * st
            H[r, 0] = g * st
            H[r, 3] = L * om1**2 * s2 + L * al1 * c2 + g * st
            H[r, 1] = -2.0 * L * om1 * c2 - 2.0 * d * om
            H[r, 4] = -2.0 * d * om
            H[r, 2] = L * s2
            H[r + 1, 0] = g * ct
            H[r + 1, 3] = L * om1**2 * c2 - L * al1 * s2 + g * ct
            H[r + 1, 1] = 2.0 * L * om1 * s2
            H[r + 1, 2] = L * c2 + d
            H[r + 1, 5] = d
        r += 2


@njit(cache=True, inline="always")
def project_into(x, lo, hi):
    """In place, :meth:`LimbModel.project` of one state: plain clipping into [lo, hi]."""
    for i in range(6):
        v = x[i]
        if v < lo[i]:
            v = lo[i]
        if v > hi[i]:
            v = hi[i]
        x[i] = v


@njit(cache=True)
def observe_rows(X, kind, seg, dist, L, g, hv, H):
    """:func:`observe` at every row of ``X`` (T, 6): h into ``hv`` (T, m), the Jacobians
    into ``H`` (T, m, 6)."""
    for t in range(X.shape[0]):
        observe(X[t], kind, seg, dist, L, g, hv[t], H[t])
