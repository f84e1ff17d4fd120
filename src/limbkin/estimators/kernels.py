"""Compiled (numba) kernels shared by the particle filters' fast path.

The per-particle propagation and weighting of eqs. (16)-(19), and the weighted moments of
eqs. (15) and (17), are generated as straight-line code by :mod:`limbkin.estimators.codegen`;
this module holds the other layout-independent parts: resampling weights, systematic
resampling, the kernel's Cholesky factor and the post-regularisation jitter.  All take particles structure-of-arrays, ``XT`` of shape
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
def regularise(XT, idx, D, bandwidth, shrink, mean, epsT, lower, upper, constrained, XoutT):
    """Post-regularisation: x_p = mean + shrink * (X[idx_p] - mean) + bandwidth * D eps_p.

    ``shrink = 1``: Musso et al. (2001), the cloud's covariance grows by (1 + h^2);
    ``shrink = sqrt(1 - h^2)``: Liu & West (2001), mean and covariance kept.
    ``D`` is a lower Cholesky factor of the kernel covariance (the pre-resampling
    covariance; in a degenerate step the last healthy one plus q, see
    :mod:`limbkin.estimators.particle`), ``mean`` the pre-resampling mean.
    A jittered particle that leaves C (constrained filters) keeps its un-jittered value
    X[idx_p].  SoA arrays (6, N).
    """
    lower, upper = _effective_bounds(lower, upper, constrained)
    n = idx.shape[0]
    ok = np.ones(n, np.bool_)
    for i in range(6):
        lo = lower[i]
        hi = upper[i]
        src = XT[i]
        dst = XoutT[i]
        mi = mean[i]
        if shrink == 1.0:
            for p in range(n):
                dst[p] = src[idx[p]]
        else:
            for p in range(n):
                dst[p] = mi + shrink * (src[idx[p]] - mi)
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
