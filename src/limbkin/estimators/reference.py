"""Vectorised NumPy reference implementation of the particle-filter steps.

A literal transcription of Table 1 with batched ``numpy.linalg`` (Cholesky, solves) over
``(N, d)`` arrays: slow but easy to check, and the yardstick for the compiled kernels of
:mod:`limbkin.estimators.kernels`, which must reproduce it from the same random draws.
Signatures mirror the kernels but work on all particles at once.
"""
from __future__ import annotations

import numpy as np

from ..model import kinematics as kin
from ..model.transition import transition_matrix

LOG2PI = np.log(2.0 * np.pi)


def _predict(X, dt):
    F = transition_matrix(dt)      # the particle filters': constant acceleration
    return kin.wrap_state(X @ F.T)


def _log_transition(x, xp, q, lower, upper, constrained):
    d = x - xp
    d[:, [0, 3]] = kin.wrap_angle(d[:, [0, 3]])
    lf = -0.5 * np.sum(d**2 / q, axis=1)
    if constrained:
        inside = np.all((x >= lower) & (x <= upper), axis=1)
        lf = np.where(inside, lf, -np.inf)
    return lf


def propagate_ekf(model: LimbModel, X, logw, z, rinv, lognorm, dt, constrained, eps, q=None):
    """Eqs. (16)-(19) for all particles; returns (X_new, logw_new).

    ``q``: per-particle transition variances (N, 6) (jump-Markov regimes); then ``lognorm``
    leaves out the transition's log-determinant, which is added per particle.
    """
    lower, upper = model.lower_bound, model.upper_bound
    per_particle = q is not None
    q = model.Q_diag if q is None else q
    xp = _predict(X, dt)
    hp = model.h(xp)
    H = model.jacobian(xp)                         # (N, m, 6)
    HR = H * rinv[None, :, None]
    iq = 1.0 / np.broadcast_to(q, xp.shape)
    Lam = np.einsum("nki,nkj->nij", HR, H) + iq[:, :, None] * np.eye(6)   # eq. (18), precision
    b = np.einsum("nki,nk->ni", HR, z[None, :] - hp)
    C = np.linalg.cholesky(Lam)                    # Lambda = C C^T
    dmu = np.linalg.solve(Lam, b[..., None])[..., 0]
    mu = xp + dmu                                  # eq. (19)
    if constrained:   # angles to the bound nearest along the circle, rates clipped
        mu = model.project_circular(mu)
    CT = np.swapaxes(C, 1, 2)
    x = mu + np.linalg.solve(CT, eps[..., None])[..., 0]   # x ~ N(mu, Lambda^-1)
    x = kin.wrap_state(x)
    logq = -0.5 * np.sum(eps**2, axis=1) + np.sum(np.log(np.diagonal(C, axis1=1, axis2=2)), axis=1) \
        - 3.0 * LOG2PI
    lf = _log_transition(x, xp, q, lower, upper, constrained)
    res = z[None, :] - model.h(x)
    ll = -0.5 * np.sum(res**2 * rinv, axis=1) + lognorm
    if per_particle:
        ll = ll - 0.5 * np.sum(np.log(q), axis=1)
    with np.errstate(invalid="ignore"):
        lw = logw + ll + lf - logq
    return x, np.where(np.isnan(lw), -np.inf, lw)


def propagate_bootstrap(model: LimbModel, X, logw, z, rinv, lognorm, dt, constrained, eps, q=None):
    """Bootstrap: x ~ f(x | x_{t-1}), weight by the likelihood (and the indicator of C).
    ``q``: per-particle variances (N, 6) (regimes)."""
    lower, upper = model.lower_bound, model.upper_bound
    q = model.Q_diag if q is None else q
    xp = _predict(X, dt)
    x = kin.wrap_state(xp + np.sqrt(q) * eps)
    res = z[None, :] - model.h(x)
    ll = -0.5 * np.sum(res**2 * rinv, axis=1) + lognorm
    if constrained:
        ll = np.where(np.all((x >= lower) & (x <= upper), axis=1), ll, -np.inf)
    lw = logw + ll
    return x, np.where(np.isnan(lw), -np.inf, lw)


def normalise_moments(logw):
    """Returns (normalised logw, log-sum of incoming weights, ESS)."""
    mx = np.max(logw)
    if mx == -np.inf:
        return logw, -np.inf, 0.0
    lse = mx + np.log(np.sum(np.exp(logw - mx)))
    logw = logw - lse
    w = np.exp(logw)
    return logw, lse, 1.0 / np.sum(w * w)


def regularise(X, idx, D, bandwidth, eps, lower, upper, constrained, shrink=1.0, mean=None):
    """mean + shrink (X[idx] - mean) + bandwidth * eps D^T; out-of-C jitter reverted to
    X[idx] for constrained filters."""
    base = X[idx]
    centre = base if shrink == 1.0 else mean + shrink * (base - mean)
    out = kin.wrap_state(centre + bandwidth * eps @ D.T)
    if constrained:
        bad = ~np.all((out >= lower) & (out <= upper), axis=1)
        out[bad] = base[bad]
    return out
