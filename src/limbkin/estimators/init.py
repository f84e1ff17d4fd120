"""Initial distributions p(x_0 | z_0) shared by every estimator.

Two cases:

* **Given an initial state** ``x0`` (e.g. ``--init-from truth.csv``): the prior is
  N(x0, Q) as in §IV-C; the first observation then updates it like any other.
* **No initial state** (the default; uses no ground truth): the prior is *at rest with the
  posture unknown*: angular velocities and accelerations ~ N(0, Q) per link, and both
  angles uniform over their range in C (over ]-pi, pi] for unconstrained methods).  Because
  z_0 pins the forearm's absolute angle theta = phi1 + phi2 sharply (gravity tilt), uniform
  sampling would waste almost every particle, so the particles are drawn by importance
  sampling from a proposal built from z_0:

  - phi1 ~ N(atan2(y, -x) of the upper-arm accelerometers, sigma0^2) if the layout has any,
    else uniform over its range;
  - phi2 = wrap(theta_hat - phi1) + N(0, sigma0^2), theta_hat = atan2(y, -x) of the mean
    forearm accelerometer reading, if the layout has any, else uniform over its range;

  with sigma0 = 0.1 rad, weighted by prior / proposal, then moved by an EKF-linearised step
  (see :func:`initial_particles`).  Kalman filters without ``x0`` take the weighted mean and
  covariance of a fixed-size sample (4096 particles) of this posterior.
"""
from __future__ import annotations

import numpy as np

from ..model import kinematics as kin
from ..model.limb import LimbModel

SIGMA0 = 0.1          # rad, spread of the tilt-based angle proposal
N_KALMAN_INIT = 4096  # particles used to give the Kalman filters their initial moments
LOG2PI = np.log(2.0 * np.pi)


def log_likelihood(model: LimbModel, x, z, mask) -> np.ndarray:
    """Eq. (12) with diagonal R, over the observed channels ``mask`` only: (N,)."""
    r = model.R_diag
    res = (z - model.h(x))[:, mask]
    return -0.5 * np.sum(res**2 / r[mask], axis=1) - 0.5 * np.sum(np.log(r[mask]) + LOG2PI)


def _tilt(model: LimbModel, z, mask, segment: str):
    """Mean gravity tilt atan2(y, -x) of the observed accelerometers on ``segment``."""
    xs, ys = [], []
    for s, sl in zip(model.sensors, model.sensor_slices):
        if s.kind == "accelerometer" and s.segment == segment and mask[sl].all():
            xs.append(z[sl.start])
            ys.append(z[sl.start + 1])
    if not xs:
        return None
    return float(np.arctan2(np.mean(ys), -np.mean(xs)))


def angle_ranges(model: LimbModel, constrained: bool):
    if constrained:
        lo, hi = model.lower_bound, model.upper_bound
        return (max(lo[0], -np.pi), min(hi[0], np.pi)), (max(lo[3], -np.pi), min(hi[3], np.pi))
    return (-np.pi, np.pi), (-np.pi, np.pi)


def initial_particles(model: LimbModel, z0, n: int, rng: np.random.Generator,
                      x0=None, constrained=True):
    """Weighted particles approximating p(x_0 | z_0).

    Stage 1 draws seeds ``s_i``: all equal to ``x0`` when given, else from the tilt proposal
    above with weights prior / proposal (rates 0).  Stage 2 moves each seed with the same
    EKF-linearised importance density as C-ERPF (eqs. 18-19 with F = I and transition
    covariance K = Q, or K = diag(sigma0^2, q_omega, q_alpha) per link without ``x0``), so
    the particles target prior * p(z_0 | x) with prior = N(x0, Q), respectively the at-rest
    prior smoothed by K.  This keeps the effective sample size high although z_0 is very
    informative (sampling the prior blindly would leave a handful of useful particles).

    Returns X (n, 6), normalised log-weights (n,), and log p(z_0) estimated as the log mean
    of the unnormalised weights (0 without ``x0``: that prior's angle density is flat).
    """
    from dataclasses import replace

    from . import reference as ref

    z0 = np.asarray(z0, float)
    mask = np.isfinite(z0)
    q = model.Q_diag
    logw = np.zeros(n)
    if x0 is not None:
        X = np.tile(np.asarray(x0, float), (n, 1))
        K = q
    else:
        X = np.zeros((n, 6))
        K = np.array([SIGMA0**2, q[1], q[2], SIGMA0**2, q[4], q[5]])
        (a1, b1), (a2, b2) = angle_ranges(model, constrained)
        phi1_hat = _tilt(model, z0, mask, "upper")
        theta_hat = _tilt(model, z0, mask, "forearm")
        if phi1_hat is None:
            X[:, 0] = rng.uniform(a1, b1, n)
        else:
            e = rng.standard_normal(n) * SIGMA0
            X[:, 0] = kin.wrap_angle(phi1_hat + e)
            logw -= -0.5 * (e / SIGMA0) ** 2  # minus log proposal (constants cancel)
        if theta_hat is None:
            X[:, 3] = rng.uniform(a2, b2, n)
        else:
            e = rng.standard_normal(n) * SIGMA0
            X[:, 3] = kin.wrap_angle(theta_hat - X[:, 0] + e)
            logw -= -0.5 * (e / SIGMA0) ** 2
        # the prior is uniform on the angle ranges: zero outside them
        inside = (X[:, 0] >= a1) & (X[:, 0] <= b1) & (X[:, 3] >= a2) & (X[:, 3] <= b2)
        logw = np.where(inside, logw, -np.inf)
        if np.isfinite(logw).any():
            logw = logw - np.max(logw)
    R = model.R_diag
    rinv = np.where(mask, 1.0 / R, 0.0)
    lognorm = -0.5 * float(np.sum(np.log(R[mask]) + LOG2PI) + np.sum(np.log(K) + LOG2PI))
    kmodel = replace(model, q=tuple(K))
    eps = rng.standard_normal((n, 6))
    X, logw = ref.propagate_ekf(kmodel, X, logw, np.where(mask, z0, 0.0), rinv, lognorm, 0.0,
                                constrained, eps)
    if not np.isfinite(logw).any():  # nothing consistent: keep the draws, projected, uniform
        X = model.project_circular(X) if constrained else X
        logw = np.zeros(n)
    m = np.max(logw)
    lse = m + np.log(np.sum(np.exp(logw - m)))
    log_evidence = float(lse - np.log(n)) if x0 is not None else 0.0
    return X, logw - lse, log_evidence


def weighted_moments(X, logw):
    """Eqs. (15) and (17): weighted mean (6,) and covariance (6, 6)."""
    w = np.exp(logw - np.max(logw))
    w /= w.sum()
    mean = w @ X
    d = X - mean
    cov = (d * w[:, None]).T @ d
    return mean, 0.5 * (cov + cov.T)
