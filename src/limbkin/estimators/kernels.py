"""Compiled (numba) kernels shared by the particle filters' fast path.

The per-particle propagation and weighting of eqs. (16)-(19) is generated per sensor
layout by :mod:`limbkin.estimators.codegen`; this module holds the layout-independent
parts: weight normalisation with the moments of eqs. (15) and (17), systematic resampling
and the post-regularisation jitter.  All take particles structure-of-arrays, ``XT`` of shape
``(6, N)`` (the transpose of the filter's ``(N, 6)`` array, stored in Fortran order so that
``X.T`` is C-contiguous), compile with NumPy's error model, release the GIL, and reproduce
:mod:`limbkin.estimators.reference` to round-off.
"""
from __future__ import annotations

import math

import numpy as np

from .fastmath import exp_array, njit

PI = math.pi
TWO_PI = 2.0 * math.pi
INV_TWO_PI = 1.0 / TWO_PI
LOG2PI = math.log(2.0 * math.pi)
NEG_INF = -np.inf


@njit(inline="always")
def _wrap(a):
    """Angle to ]-pi, pi], branch-free; exact (a returned unchanged) inside that interval."""
    w = a - TWO_PI * math.floor((a + PI) * INV_TWO_PI)
    return PI if w == -PI else w


@njit(inline="always")
def _effective_bounds(lower, upper, constrained):
    """The box a kernel applies: C itself, or (-inf, inf) for unconstrained filters, so that
    every comparison can stay branch-free."""
    lo = np.empty(6)
    hi = np.empty(6)
    for k in range(6):
        lo[k] = lower[k] if constrained else NEG_INF
        hi[k] = upper[k] if constrained else np.inf
    return lo, hi


@njit(nogil=True, fastmath={"contract", "reassoc"})
def normalise_moments(logw, XT, mean, cov):
    """Normalise log-weights in place; fill mean (eq. 15) and cov (eq. 17) of XT (6, N).

    Returns (log of the sum of the incoming weights, ESS).  All -inf: returns -inf, 0.
    (Sums are vectorised, so their rounding differs from a sequential sum at 1e-16.)
    """
    n = logw.shape[0]
    mx = NEG_INF
    for p in range(n):
        mx = max(mx, logw[p])
    if mx == NEG_INF:
        return NEG_INF, 0.0
    sh = np.empty(n)
    w = np.empty(n)
    for p in range(n):
        sh[p] = logw[p] - mx
    exp_array(sh, w, n)
    s = 0.0
    for p in range(n):
        s += w[p]
    lse_off = math.log(s)
    inv_s = 1.0 / s
    s2 = 0.0
    for p in range(n):
        logw[p] = sh[p] - lse_off
        w[p] *= inv_s
        s2 += w[p] * w[p]
    for k in range(6):
        row = XT[k]
        a = 0.0
        for p in range(n):
            a += w[p] * row[p]
        mean[k] = a
    x0, x1, x2, x3, x4, x5 = XT[0], XT[1], XT[2], XT[3], XT[4], XT[5]
    m0, m1, m2, m3, m4, m5 = mean[0], mean[1], mean[2], mean[3], mean[4], mean[5]
    # one pass per covariance row (i + 1 vectorised sums each)
    a0 = 0.0
    for p in range(n):
        g = w[p] * (x0[p] - m0)
        a0 += g * (x0[p] - m0)
    cov[0, 0] = a0
    a0 = a1 = 0.0
    for p in range(n):
        g = w[p] * (x1[p] - m1)
        a0 += g * (x0[p] - m0)
        a1 += g * (x1[p] - m1)
    cov[1, 0] = a0
    cov[0, 1] = a0
    cov[1, 1] = a1
    a0 = a1 = a2 = 0.0
    for p in range(n):
        g = w[p] * (x2[p] - m2)
        a0 += g * (x0[p] - m0)
        a1 += g * (x1[p] - m1)
        a2 += g * (x2[p] - m2)
    cov[2, 0] = a0
    cov[0, 2] = a0
    cov[2, 1] = a1
    cov[1, 2] = a1
    cov[2, 2] = a2
    a0 = a1 = a2 = a3 = 0.0
    for p in range(n):
        g = w[p] * (x3[p] - m3)
        a0 += g * (x0[p] - m0)
        a1 += g * (x1[p] - m1)
        a2 += g * (x2[p] - m2)
        a3 += g * (x3[p] - m3)
    cov[3, 0] = a0
    cov[0, 3] = a0
    cov[3, 1] = a1
    cov[1, 3] = a1
    cov[3, 2] = a2
    cov[2, 3] = a2
    cov[3, 3] = a3
    a0 = a1 = a2 = a3 = a4 = 0.0
    for p in range(n):
        g = w[p] * (x4[p] - m4)
        a0 += g * (x0[p] - m0)
        a1 += g * (x1[p] - m1)
        a2 += g * (x2[p] - m2)
        a3 += g * (x3[p] - m3)
        a4 += g * (x4[p] - m4)
    cov[4, 0] = a0
    cov[0, 4] = a0
    cov[4, 1] = a1
    cov[1, 4] = a1
    cov[4, 2] = a2
    cov[2, 4] = a2
    cov[4, 3] = a3
    cov[3, 4] = a3
    cov[4, 4] = a4
    a0 = a1 = a2 = a3 = a4 = a5 = 0.0
    for p in range(n):
        g = w[p] * (x5[p] - m5)
        a0 += g * (x0[p] - m0)
        a1 += g * (x1[p] - m1)
        a2 += g * (x2[p] - m2)
        a3 += g * (x3[p] - m3)
        a4 += g * (x4[p] - m4)
        a5 += g * (x5[p] - m5)
    cov[5, 0] = a0
    cov[0, 5] = a0
    cov[5, 1] = a1
    cov[1, 5] = a1
    cov[5, 2] = a2
    cov[2, 5] = a2
    cov[5, 3] = a3
    cov[3, 5] = a3
    cov[5, 4] = a4
    cov[4, 5] = a4
    cov[5, 5] = a5
    return mx + lse_off, 1.0 / s2


@njit(nogil=True)
def normalised_weights(logw, w):
    """w = exp(logw) / sum (the resampling weights; the fused step computes the same)."""
    n = logw.shape[0]
    exp_array(logw, w, n)
    s = 0.0
    for p in range(n):
        s += w[p]
    for p in range(n):
        w[p] /= s


@njit(nogil=True)
def kernel_factor(cov, D):
    """Lower Cholesky factor D of cov + jitter I (jitter = 1e-12 x mean variance); falls
    back to the square roots of the diagonal if cov is not positive definite.  6 x 6."""
    jit = 1e-12 * max((cov[0, 0] + cov[1, 1] + cov[2, 2] + cov[3, 3] + cov[4, 4] + cov[5, 5]) / 6.0,
                      1e-300)
    for i in range(6):
        for j in range(6):
            D[i, j] = 0.0
    for c in range(6):
        s = cov[c, c] + jit
        for k in range(c):
            s -= D[c, k] * D[c, k]
        if not s > 0.0:
            for i in range(6):
                for j in range(6):
                    D[i, j] = math.sqrt(max(cov[i, i], 0.0)) if i == j else 0.0
            return False
        d = math.sqrt(s)
        D[c, c] = d
        for i in range(c + 1, 6):
            s = cov[i, c]
            for k in range(c):
                s -= D[i, k] * D[c, k]
            D[i, c] = s / d
    return True


@njit(nogil=True)
def systematic_indices(w, u, idx):
    """Systematic resampling by one merge pass: idx[k] = first i with cumsum(w)[i] > (k+u)/N
    (the same rule as ``numpy.searchsorted(cumsum, points, side="right")``)."""
    n = w.shape[0]
    c = w[0]
    i = 0
    for k in range(n):
        pt = (k + u) / n
        while c <= pt and i < n - 1:
            i += 1
            c += w[i]
        idx[k] = i


@njit(nogil=True)
def regularise(XT, idx, D, bandwidth, epsT, lower, upper, constrained, XoutT):
    """Post-regularisation (Musso et al. 2001): x_p = X[idx_p] + bandwidth * D eps_p.

    ``D`` is a lower Cholesky factor of the pre-resampling covariance.  A jittered particle
    that leaves C (constrained filters) keeps its un-jittered value.  SoA arrays (6, N).
    """
    lower, upper = _effective_bounds(lower, upper, constrained)
    n = idx.shape[0]
    ok = np.ones(n, np.bool_)
    for i in range(6):
        lo = lower[i]
        hi = upper[i]
        src = XT[i]
        dst = XoutT[i]
        for p in range(n):
            dst[p] = src[idx[p]]
        for k in range(i + 1):
            c = bandwidth * D[i, k]
            ek = epsT[k]
            for p in range(n):
                dst[p] += c * ek[p]
        if i == 0 or i == 3:
            for p in range(n):
                dst[p] = _wrap(dst[p])
        for p in range(n):
            v = dst[p]
            ok[p] = ok[p] & (v >= lo) & (v <= hi)
    for p in range(n):
        if not ok[p]:
            for i in range(6):
                XoutT[i, p] = XT[i, idx[p]]


#: the angle wrap, for the layout-specialised kernels of :mod:`limbkin.estimators.codegen`
wrap_scalar = _wrap
