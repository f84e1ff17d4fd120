"""Estimator health: is each answer's uncertainty believable?

Every method's answer is checked the same way, from its output alone, so that a
clinician, a classifier or the hub's store can tell a trustworthy sample from one that is
not:

* **Normalised innovation squared (NIS).**  The previous sample's answer, carried one step
  by the transition (eqs. 7-8, and Q of eq. 9)::

      x- = F x_{t-1},   P- = F P_{t-1} F^T + Q,
      y  = z_t - h(x-),  S = H P- H^T + R,  H = dh/dx at x-,
      nis_t = y^T S^-1 y  over the channels used at t (m_t of them)

  predicts each observation with a covariance S.  If the answers' covariances are right,
  the sum of nis over a window of W samples is chi-square with sum m_t degrees of
  freedom; ``nis`` reports that sum divided by sum m_t (near 1 or below when the bands
  are honest; a smoother's answers, which saw the future, give less), and ``diverged``
  flags a window whose sum exceeds the chi-square ``quantile`` (0.999): the data
  disagree with the answer by more than its sigma allows, so the estimate has lost the
  limb or its band is too narrow.
* **Degenerate particle clouds.**  ``degenerate`` where a particle method's effective
  sample size is below ``degenerate_ess`` particles: its moments come from a handful of
  particles.
* **No teleporting.**  A limb's angle cannot move further in one step than its rate and
  acceleration bounds allow: ``omega_max dt + alpha_max dt^2 / 2`` (the box C of eq. 9).
  A method whose answer moves further (a mixture's weight passing from one split of
  the arm to the other, a window's new fit) is reported moving at that limit towards its
  answer, the remaining difference d added to that angle's variance (``P_kk + d^2``, so
  the band still holds the method's answer), and the sample flagged ``jump``; the report
  catches up within a few samples.  Not applied across a restart.
* **A floor on sigma.**  No answer claims to know a quantity exactly: each standard
  deviation is at least ``sd_floor`` (angle, rate, acceleration; far below what any
  method resolves, so it only ever lifts a collapsed band), and samples where the floor
  was applied are flagged ``floored``.

The window restarts with each segment (after a gap, :mod:`limbkin.health.screening`).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numba import njit
from scipy.stats import chi2

from ..estimators.particle import DEGENERATE_ESS
from ..model import kinematics as kin
from ..model.limb import LimbModel

#: per-sample flag bits of :attr:`Health.flags` (and of the estimate CSV's ``flags`` column)
FLAG_BITS = {"missing": 1, "saturated": 2, "rejected": 4, "restart": 8, "degenerate": 16,
             "diverged": 32, "collapsed": 64, "floored": 128, "jump": 256}


@dataclass(frozen=True)
class HealthSettings:
    """Window and thresholds of the health checks (module doc)."""

    nis_window: int = 100
    quantile: float = 0.999
    degenerate_ess: float = DEGENERATE_ESS
    sd_floor: tuple = (1e-4, 1e-3, 1e-2)      # rad, rad/s, rad/s^2 (both segments)

    @property
    def floor_var(self) -> np.ndarray:
        f = np.asarray(self.sd_floor, float)
        return np.concatenate([f, f]) ** 2


@dataclass(frozen=True)
class Health:
    """Per-sample health (T,) of an estimate (module doc): ``nis`` (window NIS per
    channel), ``diverged``, ``degenerate``, ``floored``, ``jump``; from the screening ``restart``,
    ``saturated`` and ``rejected`` (channel counts); ``flags`` packs them with
    ``missing`` and ``collapsed`` into the bits of :data:`FLAG_BITS`."""

    nis: np.ndarray
    diverged: np.ndarray
    degenerate: np.ndarray
    floored: np.ndarray
    jump: np.ndarray
    restart: np.ndarray
    saturated: np.ndarray
    rejected: np.ndarray
    flags: np.ndarray

    def counts(self) -> dict:
        """Number of samples carrying each flag."""
        return {k: int(np.count_nonzero(self.flags & b)) for k, b in FLAG_BITS.items()}


def floor_cov(cov, floor_var):
    """``cov`` (T, 6, 6) with each variance at least ``floor_var`` (6,): the diagonal is
    lifted, the correlations kept; returns (cov, floored (T,) bool)."""
    d = np.diagonal(cov, axis1=1, axis2=2)
    low = ~(d >= floor_var)                     # NaN variances count as low
    floored = low.any(axis=1)
    if not floored.any():
        return cov, floored
    out = cov.copy()
    rows = np.flatnonzero(floored)
    sub = out[rows]
    dd = np.diagonal(sub, axis1=1, axis2=2)
    new = np.where(low[rows], floor_var, dd)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.sqrt(np.where(dd > 0, new / dd, 1.0))
    sub = sub * s[:, :, None] * s[:, None, :]
    idx = np.arange(6)
    sub[:, idx, idx] = new
    out[rows] = np.where(np.isfinite(sub), sub, np.diag(floor_var)[None])
    return out, floored


def step_limits(model: LimbModel) -> np.ndarray:
    """(omega_max, alpha_max) of each link (4,): the largest magnitudes the box C allows."""
    lo, hi = np.abs(model.lower_bound), np.abs(model.upper_bound)
    m = np.maximum(lo, hi)
    return np.array([m[1], m[2], m[4], m[5]])


@njit(cache=True)
def limit_jumps_inplace(time, mean, cov, restart, lim, jumped):
    """In place: each angle moves at most omega_max dt + alpha_max dt^2 / 2 per step from
    the previous reported one (module doc)."""
    two_pi = 2.0 * np.pi
    for t in range(1, time.shape[0]):
        if restart[t]:
            continue
        dt = time[t] - time[t - 1]
        for j in range(2):
            k = 3 * j
            step = lim[2 * j] * dt + 0.5 * lim[2 * j + 1] * dt * dt
            d = mean[t, k] - mean[t - 1, k]
            d -= two_pi * np.floor((d + np.pi) / two_pi)
            if abs(d) > step:
                new = mean[t - 1, k] + (step if d > 0 else -step)
                new -= two_pi * np.floor((new + np.pi) / two_pi)
                rest = abs(d) - step
                cov[t, k, k] += rest * rest
                mean[t, k] = new
                jumped[t] = True


def limit_jumps(model: LimbModel, time, mean, cov, restart):
    """(mean, cov, jump (T,) bool): the answers with no angle moving further in one step
    than the bounds allow (module doc)."""
    mean = np.array(mean, float)
    cov = np.array(cov, float)
    jumped = np.zeros(len(time), np.bool_)
    limit_jumps_inplace(np.asarray(time, float), mean, cov, np.asarray(restart, np.bool_),
                 step_limits(model), jumped)
    return mean, cov, jumped


def prediction_q(model: LimbModel) -> np.ndarray:
    """The per-step variances (6,) the NIS predicts with: Q of eq. (9), or with jump-Markov
    regimes each link's largest (its moving regime), so that a fast movement the regimes
    expect is not taken for a divergence."""
    if model.regimes is None:
        return model.Q_diag
    r = model.regimes
    return np.concatenate([r.q_table(0).max(axis=0), r.q_table(1).max(axis=0)])


def _solve_one(S, y):
    """S^-1 y for one step; least squares where S is singular."""
    try:
        return np.linalg.solve(S[None], y[None, :, None])[0, :, 0]
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(S, y, rcond=None)[0]


def step_nis(model: LimbModel, time, Z, mean, cov, chunk: int = 65536):
    """(nis_t, m_t) for t >= 1 of one segment (module doc); index 0 gets (0, 0)."""
    T = len(time)
    nis = np.zeros(T)
    used = np.zeros(T, np.int64)
    R = model.R_diag
    Q = np.diag(prediction_q(model))
    for a in range(1, T, chunk):
        b = min(T, a + chunk)
        dt = time[a:b] - time[a - 1:b - 1]
        F = np.stack([model.F(float(d)) for d in dt]) if not np.all(dt == dt[0]) \
            else np.broadcast_to(model.F(float(dt[0])), (b - a, 6, 6))
        xp = kin.wrap_state(np.einsum("tij,tj->ti", F, mean[a - 1:b - 1]))
        Pp = F @ cov[a - 1:b - 1] @ np.swapaxes(F, 1, 2) + Q
        H = model.jacobian(xp)
        y = Z[a:b] - model.h(xp)
        ok = np.isfinite(y)
        S = H @ Pp @ np.swapaxes(H, 1, 2)
        S[:, np.arange(len(R)), np.arange(len(R))] += R
        # drop unused channels: zero residual, unit variance, no correlation
        mask = ok[:, :, None] & ok[:, None, :]
        S = np.where(mask, S, 0.0)
        S[:, np.arange(len(R)), np.arange(len(R))] += ~ok
        y = np.where(ok, y, 0.0)
        good = np.all(np.isfinite(S), axis=(1, 2))
        S[~good] = np.eye(len(R))
        try:
            sol = np.linalg.solve(S, y[..., None])[..., 0]
        except np.linalg.LinAlgError:        # a singular S (a step of hours): row by row
            sol = np.stack([_solve_one(S[i], y[i]) for i in range(len(y))])
        nis[a:b] = np.where(good, np.einsum("ti,ti->t", y, sol), np.inf)
        used[a:b] = ok.sum(1)
    return nis, used


def window_sums(x, w: int):
    """Trailing sums over the last ``w`` entries (fewer at the start), (T,).  Each sum adds
    its own window's entries (not a difference of running sums), so a stream that keeps
    the last ``w - 1`` entries gets the same sums batch by batch."""
    x = np.asarray(x, float)
    padded = np.concatenate([np.zeros(w - 1), x])
    return np.lib.stride_tricks.sliding_window_view(padded, w).sum(axis=1)


@lru_cache(maxsize=4096)
def chi2_limit(quantile: float, dof: float) -> float:
    """The chi-square ``quantile`` with ``dof`` degrees of freedom (a window's channel count:
    few distinct values, so each is computed once for the batch and the stream alike)."""
    return float(chi2.ppf(quantile, dof))


def assess(model: LimbModel, time, Z, result, restart, saturated, rejected,
           settings: HealthSettings | None = None):
    """Limit the answers' jumps, floor their covariances and compute their :class:`Health`
    (module doc).

    ``Z``: the observations the method was given (unused channels NaN); ``restart``,
    ``saturated``, ``rejected``: the screening's (T,) rows.  Returns (mean, cov, Health)."""
    s = settings or HealthSettings()
    time = np.asarray(time, float)
    mean, cov, jumped = limit_jumps(model, time, result.mean, result.cov, restart)
    cov, floored = floor_cov(cov, s.floor_var)
    T = len(time)
    nis_sum = np.zeros(T)
    dof = np.zeros(T)
    starts = list(np.flatnonzero(restart)) + [T]
    if not starts or starts[0] != 0:
        starts = [0] + starts
    for a, b in zip(starts[:-1], starts[1:]):
        if b <= a:
            continue
        n, m = step_nis(model, time[a:b], Z[a:b], mean[a:b], cov[a:b])
        with np.errstate(invalid="ignore"):
            nis_sum[a:b] = window_sums(np.where(np.isfinite(n), n, 1e300), s.nis_window)
        dof[a:b] = window_sums(m.astype(float), s.nis_window)
    with np.errstate(invalid="ignore", divide="ignore"):
        nis = np.where(dof > 0, nis_sum / np.maximum(dof, 1), np.nan)
        uniq, inv = np.unique(np.maximum(dof, 1), return_inverse=True)
        limit = np.where(dof > 0, np.array([chi2_limit(s.quantile, float(d)) for d in uniq])[inv], np.inf)
    diverged = (dof > 0) & (nis_sum > limit)
    ess = np.asarray(result.ess, float)
    degenerate = np.isfinite(ess) & (ess < s.degenerate_ess)
    flags = np.zeros(T, np.int64)
    for name, on in (("missing", np.asarray(result.n_missing) > 0), ("saturated", saturated > 0),
                     ("rejected", rejected > 0), ("restart", restart), ("degenerate", degenerate),
                     ("diverged", diverged), ("collapsed", np.asarray(result.collapsed, bool)),
                     ("floored", floored), ("jump", jumped)):
        flags |= np.where(on, FLAG_BITS[name], 0)
    return mean, cov, Health(nis, diverged, degenerate, floored, jumped, np.asarray(restart, bool),
                             np.asarray(saturated), np.asarray(rejected), flags)
