"""Offline estimators: the Rauch-Tung-Striebel smoother and the iterated extended Kalman
smoother (IEKS), a maximum-a-posteriori fit of the whole trajectory.

Monitoring rarely needs the answer within one sample period, so an offline method may use
the samples *after* t to estimate x_t.  Both methods here work on the model of §II: the
linear transition x_t = F x_{t-1} + v_t, v_t ~ N(0, Q) (eqs. 6-8) and the observation
z_t = h(x_t) + w_t, w_t ~ N(0, R) (eq. 12).

**RTS smoother** (Rauch, Tung & Striebel 1965) on a model whose observation is linearised
about a trajectory xbar_t, h(x) ~ h(xbar_t) + H_t (x - xbar_t) -- exact when h is linear
(a gyroscope-only layout)::

    forward (Kalman filter):  m-_t = F m_{t-1},  P-_t = F P_{t-1} F^T + Q,
                              then one scalar Joseph-form update per observed channel
    backward:                 G_t = P_t F^T (P-_{t+1})^-1
                              ms_t = m_t + G_t (ms_{t+1} - m-_{t+1})
                              Ps_t = P_t + G_t (Ps_{t+1} - P-_{t+1}) G_t^T   (symmetrised)

**IEKS** (Bell 1994: the iterated Kalman smoother is Gauss-Newton on the MAP cost)::

    J(x_0:T) = 1/2 |x_0 - m_0|^2_{P_0^-1} + 1/2 sum_t |x_t - F x_{t-1}|^2_{Q^-1}
             + 1/2 sum_t |z_t - h(x_t)|^2_{R^-1} + 1/2 sum_t |dist(x_t, C)|^2 / s_C
             [+ 1/2 sum_t sum_{k in phi1, phi2} wrap(x_t,k - mu_k)^2 / sd_k^2]

(the last term only for a model with a posture prior, :mod:`limbkin.model.posture`: one
pseudo-observation x_t,k = mu_k of variance sd_k^2 per angle and sample)

Each iteration relinearises h about the current trajectory and runs the RTS smoother; a
Levenberg-Marquardt term (pseudo-observations x_t = xbar_t of variance 1/lambda,
Särkkä & Svensson 2020) keeps steps inside the region where the linearisation holds, and a
step is kept only if it lowers J.  The hard bounds of C (eq. 9) enter as an exterior
penalty (pseudo-observations x_t,i = bound of variance ``s_C = 1e-6`` for the components
outside C at the linearisation point).  The transition variances may vary per step
(``q`` (T, 6)): the RBPF smoother (:mod:`limbkin.estimators.rbpf`) fits each sampled regime
path that way.  The cost surface has local minima (the upper-arm/elbow split of I2A is
weakly observed), so a good start matters: the RBPF's means with a regime path, or the
neutral splits of :func:`neutral_split_start`.  The reported covariance is the Laplace
approximation: the RTS covariance of the last linearisation (no damping terms).

Evidence: docs/negative-results.md ("Transition and noise models for the paper's filters").
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..model import exact
from ..model.limb import LimbModel
from .gaussian import sandwich

BOUND_VARIANCE = 1e-6


@njit(cache=True, inline="always")
def _matvec(A, x, out):
    """out = A x (6 x 6 by 6)."""
    for i in range(6):
        v = 0.0
        for j in range(6):
            v += A[i, j] * x[j]
        out[i] = v


@njit(cache=True, inline="always")
def _chol_solve_t(A, B, out, L, y):
    """out = (A^-1 B)^T for SPD A (6x6) by Cholesky; returns False if A is not SPD.
    L (6, 6) and y (6,) are scratch (L's lower triangle is written before it is read)."""
    n = 6
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            return False
        L[j, j] = math.sqrt(d)
        for i in range(j + 1, n):
            v = A[i, j]
            for k in range(j):
                v -= L[i, k] * L[j, k]
            L[i, j] = v / L[j, j]
    for c in range(n):
        for i in range(n):
            v = B[i, c]
            for k in range(i):
                v -= L[i, k] * y[k]
            y[i] = v / L[i, i]
        for i in range(n - 1, -1, -1):
            v = y[i]
            for k in range(i + 1, n):
                v -= L[k, i] * y[k]
            y[i] = v / L[i, i]
        for i in range(n):
            out[c, i] = y[i]
    return True


@njit(cache=True)
def _rts_pass(F, Qd, Y, H, rv, C, cv, m0, P0, ms, Ps, mf_out, with_cov):
    """Kalman filter + RTS smoother on a linear-Gaussian model with diagonal noises.

    F (T, 6, 6): F[t] maps x_{t-1} to x_t (F[0] unused); Qd (T, 6) the diagonal of the
    transition covariance of step t-1 -> t (Qd[0] unused); Y (T, m) observations
    (NaN = missing), H (T, m, 6), rv (m,) their variances; C (T, 6), cv (T, 6) direct
    pseudo-observations of the state (cv = inf: none).  Writes smoothed means ms (T, 6),
    covariances Ps (T, 6, 6) (only when ``with_cov``: the backward means need the gains
    but not Ps, so an IEKS iteration skips them) and filtered means mf_out (T, 6); returns
    log p(Y) of the observations Y (pseudo-observations excluded).

    The module docstring's equations written out as loops over the 6 x 6 entries into
    preallocated work arrays: one scalar Joseph-form update per observed channel,
    P <- A P A^T + var k k^T with A = I - k h^T computed as M = P - k (h^T P), then
    M - (M h) k^T + var k k^T; the prediction F P F^T and the backward G (Ps - P-) G^T by
    the RBPF's in-place sandwich (:func:`limbkin.estimators.gaussian.sandwich`); the backward
    gain G = P_t F^T (P-_{t+1})^-1 by a Cholesky factorisation of P-_{t+1} (LAPACK's solve
    if it is not numerically positive definite), with F P_t the product the prediction
    formed on the way (kept per sample, not formed again).  Why loops: the same pass
    written with NumPy's small-matrix operations is allocation-bound.

    Evidence: tests/test_smoothing.py (compared with a textbook RTS smoother).
    """
    T, m = Y.shape
    Pp = np.empty((T, 6, 6))
    mp = np.empty((T, 6))
    Pf = np.empty((T, 6, 6))
    FPf = np.empty((T, 6, 6))            # F[t] Pf[t-1], the prediction's first product
    x = m0.copy()
    P = P0.copy()
    xn = np.empty(6)
    W = np.empty((6, 6))                 # scratch of sandwich
    none, no_r = np.empty((6, 0)), np.empty(0)
    Ph = np.empty(6)
    hP = np.empty(6)
    k = np.empty(6)
    M = np.empty((6, 6))
    Mh = np.empty(6)
    h = np.empty(6)
    ll = 0.0
    for t in range(T):
        if t > 0:
            Ft = F[t]
            _matvec(Ft, x, xn)
            x[:] = xn
            sandwich(Ft, P, W, none, no_r)            # P <- F P F^T; W = F P (the old P)
            FPf[t] = W
            for i in range(6):
                P[i, i] += Qd[t, i]
        mp[t] = x
        Pp[t] = P
        for r in range(m + 6):
            c = r - m                  # >= 0: a direct pseudo-observation of component c
            if r < m:
                y = Y[t, r]
                if not np.isfinite(y):
                    continue
                for i in range(6):
                    h[i] = H[t, r, i]
                var = rv[r]
            else:
                var = cv[t, c]
                if not np.isfinite(var):
                    continue
                y = C[t, c]
            s = var
            e = y
            if r < m:
                for i in range(6):
                    v = 0.0
                    w = 0.0
                    for j in range(6):
                        v += P[i, j] * h[j]
                        w += h[j] * P[j, i]
                    Ph[i] = v
                    hP[i] = w
                for i in range(6):
                    s += h[i] * Ph[i]
                    e -= h[i] * x[i]
            else:                      # h = e_c: the same sums without their zero terms
                for i in range(6):
                    Ph[i] = P[i, c]
                    hP[i] = P[c, i]
                s += Ph[c]
                e -= x[c]
            for i in range(6):
                k[i] = Ph[i] / s
                x[i] += k[i] * e
            # Joseph form: P <- A P A^T + var k k^T, A = I - k h^T
            for i in range(6):
                for j in range(6):
                    M[i, j] = P[i, j] - k[i] * hP[j]
            if r < m:
                _matvec(M, h, Mh)
            else:
                for i in range(6):
                    Mh[i] = M[i, c]
            for i in range(6):
                for j in range(6):
                    P[i, j] = M[i, j] - Mh[i] * k[j] + var * k[i] * k[j]
            if r < m:
                ll += -0.5 * (e * e / s + math.log(2.0 * math.pi * s))
        for i in range(6):
            for j in range(i + 1, 6):
                v = 0.5 * (P[i, j] + P[j, i])
                P[i, j] = v
                P[j, i] = v
        Pf[t] = P
        mf_out[t] = x
        ms[t] = x
        if with_cov:
            Ps[t] = P
    G = np.empty((6, 6))
    D = np.empty((6, 6))
    L, yv = np.empty((6, 6)), np.empty(6)     # the Cholesky's scratch
    dm = np.empty(6)
    for t in range(T - 2, -1, -1):
        Pft = Pf[t]
        # G = Pf F^T (P-)^-1 = ((P-)^-1 F Pf)^T, F Pf kept from the forward pass
        if not _chol_solve_t(Pp[t + 1], FPf[t + 1], G, L, yv):
            G[:, :] = np.linalg.solve(Pp[t + 1], FPf[t + 1]).T
        for i in range(6):
            dm[i] = ms[t + 1, i] - mp[t + 1, i]
        _matvec(G, dm, xn)
        for i in range(6):
            ms[t, i] = mf_out[t, i] + xn[i]
        if not with_cov:
            continue
        for i in range(6):
            for j in range(6):
                D[i, j] = Ps[t + 1, i, j] - Pp[t + 1, i, j]
        sandwich(G, D, W, none, no_r)                 # D <- G D G^T, symmetric
        for i in range(6):
            for j in range(6):
                Ps[t, i, j] = Pft[i, j] + D[i, j]      # Pf is symmetric: so is Ps
    return ll


def linearised(model: LimbModel, X):
    """h and its Jacobian along a trajectory X (T, 6): (hv (T, m), H (T, m, 6)), as
    :meth:`LimbModel.h` and :meth:`LimbModel.jacobian` give them, in compiled code
    (:func:`limbkin.model.exact.observe_rows`)."""
    X = np.ascontiguousarray(X, float)
    kind, seg, dist = model.sensor_table()
    hv, H = np.empty((len(X), model.n_obs)), np.empty((len(X), model.n_obs, 6))
    exact.observe_rows(X, kind, seg, dist, float(model.upper_length), float(model.gravity), hv, H)
    return hv, H


def _state_terms(model: LimbModel):
    """(mu (6,), precision (6,)) of the model's posture prior; zero precision without one."""
    return model.posture.state_terms() if model.posture is not None else (np.zeros(6), np.zeros(6))


@njit(cache=True)
def _pseudo_observations(xbar, lo, hi, damping, mu, prec, C, cv):
    """The direct pseudo-observations of the state at a linearisation point ``xbar`` (T, 6)
    (see :func:`rts_smooth`): writes their values C (T, 6) and variances cv (T, 6), inf
    where a component has none.  A component outside [lo, hi] is observed at its bound with
    variance ``BOUND_VARIANCE``; with ``damping`` > 0 every component is also observed at
    xbar with variance 1 / damping, and where ``prec`` > 0 at the posture mean ``mu``
    (wrapped to within pi of xbar) with variance 1 / prec.  Several enter as one, their
    precision-weighted mean."""
    combine = damping > 0.0
    for i in range(6):
        combine = combine or prec[i] > 0.0
    wb = 1.0 / BOUND_VARIANCE
    for t in range(xbar.shape[0]):
        for i in range(6):
            x = xbar[t, i]
            out = x < lo[i] or x > hi[i]
            c = min(max(x, lo[i]), hi[i])
            if not combine:
                C[t, i] = c
                cv[t, i] = BOUND_VARIANCE if out else np.inf
                continue
            acc, W = (wb * c, wb) if out else (0.0, 0.0)
            if damping > 0.0:
                acc += damping * x
                W += damping
            if prec[i] > 0.0:
                acc += prec[i] * (x + exact.wrap(mu[i] - x))
                W += prec[i]
            C[t, i] = acc / W if W > 0.0 else x
            cv[t, i] = 1.0 / W if W > 0.0 else np.inf


def rts_smooth(model: LimbModel, time, Z, m0, P0, xbar=None, damping: float = 0.0, q=None,
               F=None, covariances: bool = True, lin=None):
    """RTS smoother of ``model`` linearised about ``xbar`` (T, 6) (exact for linear h).

    Returns (means (T, 6), covariances (T, 6, 6) or None without ``covariances``, log p(Z)
    of the linearised model).
    ``damping`` > 0 adds the Levenberg-Marquardt pseudo-observations x_t = xbar_t of
    variance 1 / damping; components of xbar outside C add the bound penalty; a model's
    posture prior adds phi_t = mu (wrapped to within pi of xbar) of variance sd^2.  Several
    pseudo-observations of one component enter as one, their precision-weighted mean
    (:func:`_pseudo_observations`; h and its Jacobian by :func:`linearised`).
    ``F``: the steps' transition matrices (:meth:`LimbModel.F_steps`), if already at hand;
    ``lin``: :func:`linearised` at ``xbar``, likewise.
    """
    time, Z = np.asarray(time, float), np.ascontiguousarray(Z, float)
    T, m = Z.shape
    if xbar is None:
        xbar = np.tile(np.asarray(m0, float), (T, 1))
    xbar = np.ascontiguousarray(xbar, float)
    hb, H = linearised(model, xbar) if lin is None else lin
    Y = Z - hb + np.einsum("tij,tj->ti", H, xbar)
    C, cv = np.empty((T, 6)), np.empty((T, 6))
    _pseudo_observations(xbar, model.lower_bound, model.upper_bound, float(damping),
                         *_state_terms(model), C, cv)
    ms, mf = np.empty((T, 6)), np.empty((T, 6))
    Ps = np.empty((T if covariances else 0, 6, 6))
    Qd = np.broadcast_to(model.Q_diag if q is None else q, (T, 6)).copy()
    F = model.F_steps(time) if F is None else F
    ll = _rts_pass(F, Qd, Y, H, model.R_diag, C, cv,
                   np.asarray(m0, float), np.asarray(P0, float), ms, Ps, mf, bool(covariances))
    return ms, (Ps if covariances else None), float(ll)


def map_cost(model: LimbModel, time, Z, X, m0, P0, q=None, F=None, hv=None) -> float:
    """The IEKS objective J (module docstring) of a trajectory X (T, 6); ``hv``: h along X
    (:func:`linearised`), if already at hand."""
    F = model.F_steps(time) if F is None else F
    r = np.asarray(Z, float) - (linearised(model, X)[0] if hv is None else hv)
    J = 0.5 * float(np.sum(np.where(np.isfinite(r), r, 0.0) ** 2 / model.R_diag))
    d = X[1:] - np.einsum("tij,tj->ti", F[1:], X[:-1])
    qd = model.Q_diag if q is None else np.broadcast_to(q, (len(X), 6))[1:]
    J += 0.5 * float(np.sum(d**2 / qd))
    e = X[0] - m0
    J += 0.5 * float(e @ np.linalg.solve(P0, e))
    v = np.maximum(model.lower_bound - X, 0.0) + np.maximum(X - model.upper_bound, 0.0)
    if model.posture is not None:
        J += model.posture.cost(X)
    return J + 0.5 * float(np.sum(v**2)) / BOUND_VARIANCE


def smoother_prior(model: LimbModel, x0, first_mean, first_cov):
    """(m0, P0) of a smoother's MAP cost: N(x0 projected into C, Q) when the initial state
    is given (the simulation study's prior), else the forward pass's first estimate."""
    if x0 is not None:
        return model.project(np.asarray(x0, float)), model.Q
    return first_mean, first_cov + 1e-12 * np.eye(6)


def ieks(model: LimbModel, time, Z, X_init, m0, P0, iterations: int = 8,
         damping: float = 1.0, q=None, F=None, covariance: bool = True, tol: float = 0.0):
    """Levenberg-Marquardt IEKS from ``X_init``: returns (X, P (T, 6, 6), J).

    ``q``: per-step transition variances (T, 6) (row t: step t-1 -> t), else the model's.
    ``F``: the steps' transition matrices (:meth:`LimbModel.F_steps`), if already at hand
    (callers fitting several starts or paths on one recording compute them once).
    ``covariance=False``: P is None and its pass is not run (a caller that keeps only some
    of its fits computes theirs later, :func:`laplace_steps`).
    ``tol`` > 0: stop before ``iterations`` once an accepted step lowers J by less than
    ``tol``.  Why a decrease of J: a fit's weight among the minima is exp(-J), so steps that
    move J by less than ``tol`` move that weight by a factor within exp(tol); Gauss-Newton
    converges fast near a minimum, so the steps after such a one change J less still.
    """
    return drain(ieks_steps(model, time, Z, X_init, m0, P0, iterations, damping, q, F,
                            covariance, tol))


def ieks_steps(model: LimbModel, time, Z, X_init, m0, P0, iterations: int = 8,
               damping: float = 1.0, q=None, F=None, covariance: bool = True, tol: float = 0.0):
    """:func:`ieks` as a generator that yields after each RTS pass (``iterations`` at most,
    and one more for the covariance) and returns its (X, P, J): a caller can spread one fit
    over several calls (:func:`drain` runs it at once)."""
    X = np.array(X_init, float)
    F = model.F_steps(time) if F is None else F
    lin = linearised(model, X)            # h and H along X: the cost's and the next pass's
    J = map_cost(model, time, Z, X, m0, P0, q, F, lin[0])
    lam = damping
    for _ in range(iterations):
        Xn, _, _ = rts_smooth(model, time, Z, m0, P0, X, lam, q, F, covariances=False, lin=lin)
        yield
        lin_n = linearised(model, Xn)
        Jn = map_cost(model, time, Z, Xn, m0, P0, q, F, lin_n[0])
        if Jn < J:
            converged = J - Jn < tol
            X, J, lam, lin = Xn, Jn, lam / 3.0, lin_n
            if converged:
                break
        else:
            lam *= 5.0
    P = (yield from laplace_steps(model, time, Z, X, m0, P0, q, F, lin)) if covariance else None
    return X, P, J


def laplace_steps(model: LimbModel, time, Z, X, m0, P0, q=None, F=None, lin=None):
    """The Laplace covariance of a fitted trajectory X (T, 6) -- the RTS covariances of the
    model linearised about X (``lin``: :func:`linearised` at X, if at hand), without
    damping -- as a generator of its one RTS pass; returns P (T, 6, 6)."""
    _, P, _ = rts_smooth(model, time, Z, m0, P0, X, 0.0, q, F, lin=lin)
    yield
    return P


def drain(steps):
    """Run a generator of steps (:func:`ieks_steps` and the fits built on it) to its end;
    returns its return value."""
    while True:
        try:
            next(steps)
        except StopIteration as done:
            return done.value


def neutral_split_start(model: LimbModel, X, phi1: float):
    """A start for the IEKS that keeps X's forearm (absolute angle phi1 + phi2, its rate and
    acceleration) and puts the upper arm still at ``phi1``: phi1 = const, omega1 = alpha1 = 0,
    phi2 = (phi1 + phi2 of X) - phi1 (clipped into the elbow's bounds; phi1 then takes the
    rest, so the forearm's absolute angle is kept exactly), omega2, alpha2 the forearm's
    absolute rates.

    Why: under I2A the forearm's own motion is well observed, its split into upper arm and
    elbow is not, and the MAP cost has a local minimum per split.  A start that keeps the
    observed part and guesses the split lets the Gauss-Newton iterations reach a basin the
    filter's own means never visit.  See docs/methods.md ("The shared core: the iterated
    extended Kalman smoother (IEKS)").
    """
    X = np.asarray(X, float)
    psi = X[:, 0] + X[:, 3]
    lo, hi = model.lower_bound, model.upper_bound
    out = np.zeros_like(X)
    out[:, 3] = np.clip(psi - phi1, lo[3], hi[3])
    out[:, 0] = np.clip(psi - out[:, 3], lo[0], hi[0])
    out[:, 4] = X[:, 1] + X[:, 4]
    out[:, 5] = X[:, 2] + X[:, 5]
    return out

