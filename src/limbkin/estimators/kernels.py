"""Compiled (numba, nopython) per-particle kernels: the default fast path.

They compute exactly what :mod:`limbkin.estimators.reference` computes with batched NumPy
linear algebra, from the same pre-drawn standard normals, so the two agree to round-off
(tests check 1e-9).  Each kernel processes particles ``[start, stop)`` and releases the GIL,
so a thread pool can split one filter's particles, or run many wearers' filters at once.

Per particle (C-ERPF / ERPF, paper Table 1, eqs. 16-19), with ``xp = F x_{t-1}``::

    Lambda = Q^-1 + H^T R^-1 H          (eq. 18, H = dh/dx at xp; 6x6, Cholesky C C^T)
    mu     = xp + Lambda^-1 H^T R^-1 (z - h(xp))   (eq. 19 rearranged)
    mu     <- clip(mu, b, c)            (constrained: projection into C, §III-C5)
    x      = mu + C^-T eps,  eps ~ N(0, I6)        (so x ~ N(mu, Lambda^-1))
    log w += log p(z|x) + log f(x|x_{t-1}) - log q(x)   (eq. 16, f includes 1_C (eq. 9))

Missing channels enter with ``rinv = 0`` (infinite variance): they drop out of H^T R^-1 H,
of the mean shift and of the likelihood.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

PI = math.pi
TWO_PI = 2.0 * math.pi
LOG2PI = math.log(2.0 * math.pi)


@njit(cache=True, inline="always")
def _wrap(a):
    w = (a + PI) % TWO_PI - PI
    if w == -PI:
        w = PI
    return w


@njit(cache=True)
def _observe(x, kind, seg, dist, L, g, h, H, jac):
    """h(x) into ``h`` (m,), and if ``jac`` its Jacobian into ``H`` (m, 6) (eqs. 3-5, 11)."""
    i = 0
    for s in range(kind.shape[0]):
        if kind[s] == 1:  # gyroscope, eq. (11)
            h[i] = x[1] + (x[4] if seg[s] == 2 else 0.0)
            if jac:
                for k in range(6):
                    H[i, k] = 0.0
                H[i, 1] = 1.0
                if seg[s] == 2:
                    H[i, 4] = 1.0
            i += 1
        elif seg[s] == 1:  # accelerometer on segment 1, eq. (3)
            l = dist[s]
            c1 = math.cos(x[0])
            s1 = math.sin(x[0])
            h[i] = -l * x[1] * x[1] - g * c1
            h[i + 1] = l * x[2] + g * s1
            if jac:
                for k in range(6):
                    H[i, k] = 0.0
                    H[i + 1, k] = 0.0
                H[i, 0] = g * s1
                H[i, 1] = -2.0 * l * x[1]
                H[i + 1, 0] = g * c1
                H[i + 1, 2] = l
            i += 2
        else:  # accelerometer on segment 2, eqs. (4)-(5)
            l = dist[s]
            om1 = x[1]
            al1 = x[2]
            c2 = math.cos(x[3])
            s2 = math.sin(x[3])
            th = x[0] + x[3]
            ct = math.cos(th)
            st = math.sin(th)
            om = om1 + x[4]
            al = al1 + x[5]
            w2 = om1 * om1
            h[i] = -L * w2 * c2 + L * al1 * s2 - l * om * om - g * ct
            h[i + 1] = L * w2 * s2 + L * al1 * c2 + l * al + g * st
            if jac:
                H[i, 0] = g * st
                H[i, 1] = -2.0 * L * om1 * c2 - 2.0 * l * om
                H[i, 2] = L * s2
                H[i, 3] = L * w2 * s2 + L * al1 * c2 + g * st
                H[i, 4] = -2.0 * l * om
                H[i, 5] = 0.0
                H[i + 1, 0] = g * ct
                H[i + 1, 1] = 2.0 * L * om1 * s2
                H[i + 1, 2] = L * c2 + l
                H[i + 1, 3] = L * w2 * c2 - L * al1 * s2 + g * ct
                H[i + 1, 4] = 0.0
                H[i + 1, 5] = l
            i += 2


@njit(cache=True, inline="always")
def _predict(X, p, dt, xp):
    """xp = F(dt) x for particle p (eqs. 7-8), angles wrapped."""
    half = 0.5 * dt * dt
    for k in (0, 3):
        xp[k] = _wrap(X[p, k] + dt * X[p, k + 1] + half * X[p, k + 2])
        xp[k + 1] = X[p, k + 1] + dt * X[p, k + 2]
        xp[k + 2] = X[p, k + 2]


@njit(cache=True, inline="always")
def _log_transition(x, xp, q, lower, upper, constrained):
    """log f(x | x_{t-1}) of eq. (9) up to the constant -0.5 sum log(2 pi q)."""
    s = 0.0
    for k in range(6):
        d = x[k] - xp[k]
        if k == 0 or k == 3:
            d = _wrap(d)
        s += d * d / q[k]
        if constrained and (x[k] < lower[k] or x[k] > upper[k]):
            return -np.inf
    return -0.5 * s


@njit(cache=True, inline="always")
def _log_lik(h, z, rinv):
    s = 0.0
    for i in range(h.shape[0]):
        r = z[i] - h[i]
        s += r * r * rinv[i]
    return -0.5 * s


@njit(cache=True, nogil=True)
def propagate_ekf(X, logw, z, rinv, lognorm, dt, q, lower, upper, constrained,
                  kind, seg, dist, L, g, eps, Xout, logw_out, start, stop):
    """C-ERPF / ERPF propagation and weight update for particles [start, stop)."""
    m = z.shape[0]
    h = np.empty(m)
    H = np.empty((m, 6))
    C = np.empty((6, 6))
    b = np.empty(6)
    xp = np.empty(6)
    x = np.empty(6)
    for p in range(start, stop):
        _predict(X, p, dt, xp)
        _observe(xp, kind, seg, dist, L, g, h, H, True)
        # Lambda = Q^-1 + H^T R^-1 H (lower triangle), b = H^T R^-1 (z - h)
        for i in range(6):
            bi = 0.0
            for k in range(m):
                bi += H[k, i] * rinv[k] * (z[k] - h[k])
            b[i] = bi
            for j in range(i + 1):
                s = 0.0
                for k in range(m):
                    s += H[k, i] * rinv[k] * H[k, j]
                C[i, j] = s
            C[i, i] += 1.0 / q[i]
        # Cholesky, in place (lower)
        logdet_half = 0.0
        for j in range(6):
            s = C[j, j]
            for k in range(j):
                s -= C[j, k] * C[j, k]
            d = math.sqrt(s)
            C[j, j] = d
            logdet_half += math.log(d)
            for i in range(j + 1, 6):
                s = C[i, j]
                for k in range(j):
                    s -= C[i, k] * C[j, k]
                C[i, j] = s / d
        # solve C y = b (forward), then C^T dmu = y (backward): dmu in b
        for i in range(6):
            s = b[i]
            for k in range(i):
                s -= C[i, k] * b[k]
            b[i] = s / C[i, i]
        for i in range(5, -1, -1):
            s = b[i]
            for k in range(i + 1, 6):
                s -= C[k, i] * b[k]
            b[i] = s / C[i, i]
        # mu (projected if constrained), then x = mu + C^-T eps (backward substitution)
        e2 = 0.0
        for i in range(5, -1, -1):
            s = eps[p, i]
            e2 += s * s
            for k in range(i + 1, 6):
                s -= C[k, i] * x[k]
            x[i] = s / C[i, i]
        for i in range(6):
            mu = xp[i] + b[i]
            if constrained:
                if mu < lower[i]:
                    mu = lower[i]
                elif mu > upper[i]:
                    mu = upper[i]
            x[i] += mu
        x[0] = _wrap(x[0])
        x[3] = _wrap(x[3])
        logq = -0.5 * e2 + logdet_half - 3.0 * LOG2PI
        lf = _log_transition(x, xp, q, lower, upper, constrained)
        for i in range(6):
            Xout[p, i] = x[i]
        if lf == -np.inf:
            logw_out[p] = -np.inf
            continue
        _observe(x, kind, seg, dist, L, g, h, H, False)
        lw = logw[p] + _log_lik(h, z, rinv) + lognorm + lf - logq
        logw_out[p] = lw if lw == lw else -np.inf  # NaN -> -inf


@njit(cache=True, nogil=True)
def propagate_bootstrap(X, logw, z, rinv, lognorm, dt, q, lower, upper, constrained,
                        kind, seg, dist, L, g, eps, Xout, logw_out, start, stop):
    """Bootstrap filter: x ~ f(x | x_{t-1}) (eq. 9), log w += log p(z | x) (and 1_C)."""
    m = z.shape[0]
    h = np.empty(m)
    H = np.empty((m, 6))
    xp = np.empty(6)
    x = np.empty(6)
    for p in range(start, stop):
        _predict(X, p, dt, xp)
        inside = True
        for i in range(6):
            v = xp[i] + math.sqrt(q[i]) * eps[p, i]
            if i == 0 or i == 3:
                v = _wrap(v)
            x[i] = v
            Xout[p, i] = v
            if constrained and (v < lower[i] or v > upper[i]):
                inside = False
        if not inside:
            logw_out[p] = -np.inf
            continue
        _observe(x, kind, seg, dist, L, g, h, H, False)
        lw = logw[p] + _log_lik(h, z, rinv) + lognorm
        logw_out[p] = lw if lw == lw else -np.inf


@njit(cache=True, nogil=True)
def normalise_moments(logw, X, mean, cov):
    """Normalise log-weights in place; fill mean (eq. 15) and cov (eq. 17).

    Returns (log of the sum of the incoming weights, ESS).  All -inf: returns -inf, 0.
    """
    n = logw.shape[0]
    mx = -np.inf
    for p in range(n):
        if logw[p] > mx:
            mx = logw[p]
    if mx == -np.inf:
        return -np.inf, 0.0
    s = 0.0
    for p in range(n):
        s += math.exp(logw[p] - mx)
    lse = mx + math.log(s)
    s2 = 0.0
    for k in range(6):
        mean[k] = 0.0
    for p in range(n):
        logw[p] -= lse
        w = math.exp(logw[p])
        s2 += w * w
        for k in range(6):
            mean[k] += w * X[p, k]
    for i in range(6):
        for j in range(6):
            cov[i, j] = 0.0
    for p in range(n):
        w = math.exp(logw[p])
        if w == 0.0:
            continue
        for i in range(6):
            di = X[p, i] - mean[i]
            for j in range(i + 1):
                cov[i, j] += w * di * (X[p, j] - mean[j])
    for i in range(6):
        for j in range(i):
            cov[j, i] = cov[i, j]
    return lse, 1.0 / s2


@njit(cache=True, nogil=True)
def regularise(X, idx, D, bandwidth, eps, lower, upper, constrained, Xout):
    """Post-regularisation (Musso et al. 2001): Xout = X[idx] + bandwidth * D eps.

    ``D`` is a lower Cholesky factor of the pre-resampling covariance.  A jittered particle
    that leaves C (constrained filters) keeps its un-jittered value.
    """
    n = idx.shape[0]
    for p in range(n):
        a = idx[p]
        inside = True
        for i in range(6):
            s = 0.0
            for k in range(i + 1):
                s += D[i, k] * eps[p, k]
            v = X[a, i] + bandwidth * s
            if i == 0 or i == 3:
                v = _wrap(v)
            Xout[p, i] = v
            if constrained and (v < lower[i] or v > upper[i]):
                inside = False
        if not inside:
            for i in range(6):
                Xout[p, i] = X[a, i]
