"""Rao-Blackwellised particle filter (RBPF) over transition regimes, and its offline smoother.

For a model with jump-Markov transition noise (:mod:`limbkin.model.regimes`), the state is
(regime path, continuous state x).  Given a regime path the continuous model is the
paper's (linear transition, nonlinear observation), which an extended Kalman filter tracks
with a mean *and a covariance*.  The RBPF therefore samples only the regimes and keeps one
EKF per particle (Doucet, Gordon & Krishnamurthy 2001, "Particle filters for state
estimation of jump Markov linear systems", with the EKF for the nonlinear observation):

    for each particle i (an EKF (m_i, P_i) and regimes r_i = (r^1_i, r^2_i)):
        r_i   ~ S(r_i, .)                                    regime switch, per link
        m-_i  = proj_C(F m_i),  P-_i = F P_i F^T + diag(q^1_{r^1_i}, q^2_{r^2_i})
        S_i   = H_i P-_i H_i^T + R,  K_i = P-_i H_i^T S_i^-1  (H_i = dh/dx at m-_i)
        m_i   = proj_C(m-_i + K_i (z - h(m-_i))),  P_i Joseph form
        w_i  <- w_i N(z; h(m-_i), S_i)                       (the EKF's predictive density)
    resample (systematic) when ESS < threshold * N; estimate = moments of the mixture
        mean = sum_i w_i m_i,  cov = sum_i w_i (P_i + (m_i - mean)(m_i - mean)^T)

Why it helps on I2A: the weakly observed upper-arm/elbow split is carried by each EKF's
covariance, not by the spread of point particles, so it neither collapses by resampling
nor needs jitter; the regimes let the transition be tight while a limb holds still (no
drift of the split) and loose while it moves.  With one regime (a model without regimes)
every particle is the same C-EKF.

**Several modes**: each estimate carries ``minor_mode``, the probability mass of a second,
separate group of upper-arm angles among the particles (:func:`minor_mode_mass`; 0 when
the particles agree): the mixture mean then lies between two arms, and the band covers
both.

**Offline smoother** (:class:`RBPFSmoother`): after the forward pass, the lineages of the
``lineages`` heaviest final particles are traced back (their regime paths); along each, the
iterated extended Kalman smoother (:func:`limbkin.estimators.smoothing.ieks`) fits the MAP
trajectory with that path's per-step variances, started from the RBPF's filtered means;
the answer is the mixture of these smoothed trajectories (Laplace covariances) weighted by
the final weights.

**Calibrated sd**: the mixture's covariance is only as honest as the motion model; where
there are sd factors for the model's regimes and the method
(:mod:`limbkin.calibration.sd_factors`; the built-in ``HUMAN`` has them), the reported
covariance is diag(s) P diag(s) (``calibrated_sd=False``: the raw mixture).  The factors
are fitted by :func:`limbkin.metrics.fit_sd_scale` on training runs so that the +-1 sd and
+-2 sd bands hold the truth 68 % and 95 % of the time on average; the means, weights and
``minor_mode`` are unchanged.

Backends: ``numba`` (default; the per-particle covariance prediction and EKF update
written out in compiled loops) and ``numpy`` (batched ``numpy.linalg``, the reference):
same draws, same results to round-off (tested).

Randomness: a counter-based stream per filter (2 N uniforms per step for the regimes, one
for systematic resampling); same seed, same output.  Missing channels (NaN) are skipped in
the update; a fully missing sample is a prediction only.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..calibration.sd_factors import for_method as sd_factors_for
from ..errors import InputError
from ..model import exact, kinematics as kin
from ..model.limb import LimbModel
from ..registry import register
from .base import OnlineFilter, filter
from .gaussian import joseph_update, minor_mode_mass, mixture_moments, sandwich, scale_cov
from .init import N_KALMAN_INIT, initial_particles, weighted_moments
from . import resampling
from .particle import optimal_bandwidth
from .random import CounterRNG
from .results import Estimate, FilterResult
from .smoothing import ieks, smoother_prior
from .switching import RegimeSampler

LOG2PI = math.log(2.0 * math.pi)
BACKENDS = ("numba", "numpy")


@njit(cache=True, nogil=True)
def _predict_cov_kernel(P, F, qd):
    """In place, per particle: P <- F P F^T + diag(qd)."""
    T = np.empty((6, 6))
    none, no_r = np.empty((6, 0)), np.empty(0)
    for p in range(P.shape[0]):
        sandwich(F, P[p], T, none, no_r)
        for i in range(6):
            P[p, i, i] += qd[p, i]


@njit(cache=True, nogil=True)
def _update_kernel(P, H, y, Rk, dm, ll):
    """Per particle, the Joseph-form EKF update (:func:`joseph_update`, the NumPy path's
    algebra): P[p] in place, dm[p] = K y[p], ll[p] = log N(y[p]; 0, S) (-inf where S is not
    positive definite)."""
    n, m = y.shape
    PHt = np.empty((6, m))
    S = np.empty((m, m))
    C = np.empty((m, m))
    K = np.empty((6, m))
    A = np.empty((6, 6))
    T = np.empty((6, 6))
    vv = np.empty(m)
    for p in range(n):
        ll[p] = joseph_update(P[p], H[p], y[p], Rk, dm[p], PHt, S, C, K, A, T, vv)


@njit(cache=True, nogil=True)
def _observe_update_kernel(m, P, z, ok, Rk, kind, seg, dist, L, g, lo, hi, ll):
    """Per particle, the EKF update by the data: h and H at the particle's mean
    (:func:`limbkin.model.exact.observe`), the innovation z - h over the channels ``ok``
    (indices of the finite entries of z), then :func:`_update_particle` (ll[p] the
    innovation's log N(y; 0, S)) -- :meth:`RBPF._ekf_update`'s NumPy sequence, the same
    operations on the same numbers."""
    hv_len = 0
    for s in range(kind.shape[0]):
        hv_len += 1 if kind[s] == 1 else 2
    mm = ok.shape[0]
    hv = np.empty(hv_len)
    Hf = np.empty((hv_len, 6))
    Hk = np.empty((mm, 6))
    y = np.empty(mm)
    work = _update_scratch(mm)
    for p in range(m.shape[0]):
        exact.observe(m[p], kind, seg, dist, L, g, hv, Hf)
        for r in range(mm):
            y[r] = z[ok[r]] - hv[ok[r]]
            for i in range(6):
                Hk[r, i] = Hf[ok[r], i]
        ll[p] = _update_particle(m[p], P[p], Hk, y, Rk, lo, hi, work)


@njit(cache=True, nogil=True)
def _posture_update_kernel(m, P, ang, mu, var, lo, hi, ll):
    """Per particle, the EKF update by the posture prior's pseudo-observations
    phi_k = mu_k (variances ``var``, residuals wrapped): :func:`_update_particle` with H
    picking the angles ``ang``."""
    k = ang.shape[0]
    H = np.zeros((k, 6))
    for r in range(k):
        H[r, ang[r]] = 1.0
    y = np.empty(k)
    work = _update_scratch(k)
    for p in range(m.shape[0]):
        for r in range(k):
            y[r] = exact.wrap(mu[r] - m[p, ang[r]])
        ll[p] = _update_particle(m[p], P[p], H, y, var, lo, hi, work)


@njit(cache=True, nogil=True)
def _update_scratch(m):
    """The work arrays of :func:`_update_particle` for m channels."""
    return (np.empty(6), np.empty((6, m)), np.empty((m, m)), np.empty((m, m)), np.empty((6, m)),
            np.empty((6, 6)), np.empty((6, 6)), np.empty(m))


@njit(cache=True, nogil=True, inline="always")
def _update_particle(x, P, H, y, Rk, lo, hi, work):
    """One particle's Joseph-form update (:func:`joseph_update`, P in place) and its mean
    moved in place, x <- project(wrap_state(x + K y)) (the NumPy path's order); returns
    log N(y; 0, S)."""
    dm, PHt, S, C, K, A, T, vv = work
    ll = joseph_update(P, H, y, Rk, dm, PHt, S, C, K, A, T, vv)
    for i in range(6):
        x[i] = x[i] + dm[i]
    x[0] = exact.wrap(x[0])
    x[3] = exact.wrap(x[3])
    exact.project_into(x, lo, hi)
    return ll


def mixture_result(method: str, time, w, means, covs, fwd: FilterResult, sd_scale,
                   n_particles: int) -> FilterResult:
    """A smoother's answer from L smoothed trajectories: the mixture with weights ``w``
    (L,) of ``means`` (L, T, 6) and Laplace covariances ``covs`` (L, T, 6, 6) -- mean
    sum w_l m_l, covariance sum w_l (P_l + d_l d_l^T) -- ``minor_mode`` from their upper-arm
    angles (:func:`minor_mode_mass`), the covariance scaled by the sd factors ``sd_scale``
    (or None) as diag(s) P diag(s), and the forward pass ``fwd``'s per-sample diagnostics."""
    mean, cov, minor = mixture_moments(w, means, covs, sd_scale)
    return FilterResult(method=method, time=time, mean=mean, cov=cov,
                        ess=fwd.ess, resampled=fwd.resampled,
                        loglik_increments=fwd.loglik_increments, n_missing=fwd.n_missing,
                        collapsed=fwd.collapsed, n_particles=n_particles,
                        regime_probs=fwd.regime_probs, minor_mode=minor)


@dataclass(frozen=True)
class RBPFSettings:
    """The RBPF's options: resample when ESS < ``ess_threshold`` N; ``backend`` numba
    (compiled) or numpy (the reference); ``calibrated_sd`` applies the fitted sd factors
    (:mod:`limbkin.calibration.sd_factors`), or ``sd_factors`` given explicitly."""

    ess_threshold: float = 0.5
    backend: str = "numba"
    calibrated_sd: bool = True
    sd_factors: tuple | None = None


@dataclass(frozen=True)
class RBPFSmootherSettings(RBPFSettings):
    """The RBPF smoother's options: the RBPF's, the number of heaviest ``lineages`` smoothed
    and the IEKS ``iterations`` along each."""

    lineages: int = 4
    iterations: int = 8


@register("rbpf", kind="online", settings=RBPFSettings, particles=1024, posture=True,
          summary="Rao-Blackwellised PF over hold/move regimes (each particle an EKF); use with human")
class RBPF(OnlineFilter):
    """Regime-sampling particle filter with one (constrained) EKF per particle (module doc)."""

    method = "rbpf"

    def __init__(self, model: LimbModel, n_particles: int = 1024, *, seed: int = 0, x0=None,
                 ess_threshold: float = RBPFSettings.ess_threshold, history: bool = False,
                 backend: str = RBPFSettings.backend, calibrated_sd: bool = RBPFSettings.calibrated_sd,
                 sd_factors=RBPFSettings.sd_factors):
        super().__init__(model, x0)
        if backend not in BACKENDS:
            raise InputError(f"backend: expected one of {', '.join(BACKENDS)}, got {backend!r}")
        self.backend = backend
        if int(n_particles) < 1:
            raise InputError(f"particles: expected at least 1, got {n_particles}")
        if not 0.0 <= ess_threshold <= 1.0:
            raise InputError(f"ess threshold: expected a fraction in [0, 1], got {ess_threshold}")
        self.N = int(n_particles)
        self.seed = seed
        self.ess_threshold = ess_threshold
        self.rng = CounterRNG(seed, "numpy")
        self._reg = RegimeSampler(model)
        # the regime model's sd calibration for this method (None: the mixture's own sd)
        self.sd_scale = sd_factors_for(model, "rbpf", calibrated_sd, sd_factors)
        self.history = history
        self.ancestors, self.regime_paths = [], []   # per step, when history is on
        self._posture = None   # the posture prior's update: (H (N, 2, 6), angle indices, mu, sd^2)
        if model.posture is not None:
            from ..model.posture import ANGLES

            H, mu, var = model.posture.update_rows()
            self._posture = (np.repeat(H[None], self.N, axis=0), ANGLES, mu, var)
        self.m = self.P = self.logw = self.R = None

    @property
    def n_particles(self) -> int:
        return self.N

    # ---- steps ---------------------------------------------------------------------
    def _initialise(self, z, time):
        md = self.model
        if self.x0 is not None:
            self.m = np.tile(md.project(self.x0), (self.N, 1))
            self.P = np.tile(md.Q, (self.N, 1, 1))
        else:
            # the at-rest, posture-unknown prior of limbkin.estimators.init, which z_0 can
            # leave multimodal (the upper-arm/elbow split): particles drawn from p(x_0 | z_0),
            # resampled to equal weights, each the centre of a Gaussian kernel of covariance
            # h^2 * (their covariance), h the Musso bandwidth for N -- a kernel mixture
            X, lw, _ = initial_particles(md, z, max(self.N, N_KALMAN_INIT), self.rng, None, True)
            _, cov = weighted_moments(X, lw)
            w = np.exp(lw - np.max(lw))
            idx = resampling.systematic(w / w.sum(), self.rng, self.N)
            h = optimal_bandwidth(self.N)
            self.m = X[idx].copy()
            self.P = np.tile(h * h * cov + 1e-12 * np.eye(6), (self.N, 1, 1))
        self.R = self._reg.initial(self.rng.random((2, self.N)))
        self.logw = np.full(self.N, -math.log(self.N))
        # without x0 the kernel mixture already holds z_0 (p(x_0 | z_0)): no update
        ll = self._update(z) if self.x0 is not None else 0.0
        return self._finish(time, z, ll)

    def _advance(self, z, dt, time):
        md = self.model
        qd = self._reg.switch(self.R, self.rng.random((2, self.N)))
        F = md.F(dt)
        self.m = md.project(kin.wrap_state(self.m @ F.T))
        if self.backend == "numba":
            _predict_cov_kernel(self.P, F, qd)
        else:
            P = F @ self.P @ F.T
            P[:, range(6), range(6)] += qd
            self.P = P
        ll = self._update(z)
        return self._finish(time, z, ll)

    def _update(self, z) -> float:
        """Joseph-form EKF update of every particle; weights times the predictive density.
        Returns log sum_i w_{t-1,i} N(z; h(m-_i), S_i).  With a posture prior on the model,
        a second update by its pseudo-observations phi1 = mu1, phi2 = mu2 (variances sd^2,
        residuals wrapped) follows, and the weights take its predictive density too (the
        prior's factor of the posterior); the returned value stays the data's."""
        md = self.model
        ok = np.isfinite(z)
        ll = 0.0
        if ok.any():
            if self.backend == "numba":
                ll = self._reweight(self._compiled_update(z, ok))
            else:
                H = md.jacobian(self.m)[:, ok]
                ll = self._reweight(self._ekf_update(H, z[ok] - md.h(self.m)[:, ok], md.R_diag[ok]))
        if self._posture is not None:
            H, ang, mu, var = self._posture
            if self.backend == "numba":
                lt = np.empty(self.N)
                _posture_update_kernel(self.m, self.P, np.asarray(ang, np.int64), mu, var,
                                       md.lower_bound, md.upper_bound, lt)
                lp = self._reweight(lt)
            else:
                lp = self._reweight(self._ekf_update(H, kin.wrap_angle(mu - self.m[:, ang]), var))
            if lp == -np.inf:   # the prior's update failed for every particle: flag the sample
                return -np.inf      # (collapsed), as when no particle explains z
        return ll

    def _compiled_update(self, z, ok):
        """The update by the data of :meth:`_ekf_update`, h and H evaluated inside the
        compiled loop (:func:`_observe_update_kernel`): m and P in place; returns the
        log N(y_i; 0, S_i) (N,)."""
        md = self.model
        kind, seg, dist = md.sensor_table()
        ll = np.empty(self.N)
        self.m = np.ascontiguousarray(self.m)
        _observe_update_kernel(self.m, self.P, np.asarray(z, float), np.flatnonzero(ok),
                               md.R_diag[ok], kind, seg, dist, float(md.upper_length),
                               float(md.gravity), md.lower_bound, md.upper_bound, ll)
        return ll

    def _ekf_update(self, H, y, Rk):
        """The update of every particle's EKF by innovations y (N, m), Jacobians H (N, m, 6)
        and noise variances Rk (m,): m and P in place; returns log N(y_i; 0, S_i) (N,)."""
        md = self.model
        if self.backend == "numba":
            dm, ll = np.empty((self.N, 6)), np.empty(self.N)
            _update_kernel(self.P, np.ascontiguousarray(H), np.ascontiguousarray(y),
                           np.ascontiguousarray(Rk), dm, ll)
            self.m = md.project(kin.wrap_state(self.m + dm))
            return ll
        PHt = self.P @ np.swapaxes(H, 1, 2)                 # (N, 6, m)
        S = H @ PHt
        S[:, range(len(Rk)), range(len(Rk))] += Rk
        S = 0.5 * (S + np.swapaxes(S, 1, 2))
        C = np.linalg.cholesky(S)
        K = np.swapaxes(np.linalg.solve(S, np.swapaxes(PHt, 1, 2)), 1, 2)   # P H^T S^-1
        self.m = md.project(kin.wrap_state(self.m + np.einsum("nij,nj->ni", K, y)))
        A = np.eye(6) - K @ H
        P = A @ self.P @ np.swapaxes(A, 1, 2) + (K * Rk) @ np.swapaxes(K, 1, 2)
        self.P = 0.5 * (P + np.swapaxes(P, 1, 2))
        v = np.linalg.solve(C, y[..., None])[..., 0]
        return -0.5 * np.sum(v * v, axis=1) - np.sum(np.log(np.diagonal(C, axis1=1, axis2=2)), axis=1) \
            - 0.5 * len(Rk) * LOG2PI

    def _reweight(self, ll) -> float:
        """w_i <- w_i exp(ll_i), normalised; returns the log of the sum before normalising."""
        lw = self.logw + np.where(np.isfinite(ll), ll, -np.inf)
        mx = np.max(lw)
        if not np.isfinite(mx):   # nothing explains z: keep the particles, uniform weights
            self.logw = np.full(self.N, -math.log(self.N))
            return -np.inf
        lse = mx + math.log(float(np.sum(np.exp(lw - mx))))
        self.logw = lw - lse
        return float(lse)

    def _finish(self, time, z, ll) -> Estimate:
        w = np.exp(self.logw)
        w /= w.sum()
        mean = w @ self.m
        d = self.m - mean
        cov = np.einsum("n,nij->ij", w, self.P) + (d * w[:, None]).T @ d
        cov = 0.5 * (cov + cov.T)
        cov = scale_cov(cov, self.sd_scale)
        ess = 1.0 / float(np.sum(w * w))
        probs = self._reg.probabilities(self.R, w)
        minor = minor_mode_mass(self.m[:, 0], np.sqrt(np.maximum(self.P[:, 0, 0], 0.0)), w)
        resampled = ess < self.ess_threshold * self.N
        if self.history:
            self.regime_paths.append(self.R.copy())
        if resampled:
            idx = resampling.systematic(w, self.rng)
            self.m, self.P, self.R = self.m[idx], self.P[idx], self.R[:, idx]
            self.logw = np.full(self.N, -math.log(self.N))
        if self.history:
            self.ancestors.append(idx if resampled else np.arange(self.N))
        return Estimate(time, kin.wrap_state(mean), cov, ess=ess, resampled=bool(resampled),
                        loglik=float(ll), n_missing=int(np.sum(~np.isfinite(z))),
                        collapsed=bool(ll == -np.inf), regime_probs=probs, minor_mode=minor)

    def reanchor(self, mean, cov) -> None:
        """Set every particle's EKF to ``mean`` (6,) and ``cov`` (6, 6) (projected into the
        box), with equal weights; the particles' regimes are kept.  Used by ``refit-rbpf``
        (:class:`~limbkin.estimators.refit.RefitRBPF`) when a solve disagrees with the filter."""
        if self.m is None:
            raise RuntimeError("reanchor: the filter has not had its first sample")
        self.m = np.tile(self.model.project(np.asarray(mean, float).reshape(6)), (self.N, 1))
        self.P = np.tile(0.5 * (np.asarray(cov, float) + np.asarray(cov, float).T), (self.N, 1, 1))
        self.logw = np.full(self.N, -math.log(self.N))

    def regime_variances(self, regimes) -> np.ndarray:
        """Per-step transition variances (T, 6) of a regime path ``regimes`` (T, 2): each
        link's regime's (var phi, var omega, var alpha)."""
        q = self._reg.q
        return np.concatenate([q[0][regimes[:, 0]], q[1][regimes[:, 1]]], axis=1)

    def lineage(self, j: int) -> np.ndarray:
        """Particle indices (T,) of the ancestry of final particle ``j`` (needs history)."""
        T = len(self.ancestors)
        idx = np.empty(T, np.int64)
        cur = j
        for t in range(T - 1, -1, -1):
            # ancestors[t] maps particles after step t's resampling to before it
            cur = self.ancestors[t][cur]
            idx[t] = cur
        return idx


@register("rbpf-smoother", kind="offline", settings=RBPFSmootherSettings, particles=1024,
          posture=True, summary="offline: the RBPF, then the IEKS along its heaviest regime paths")
class RBPFSmoother:
    """Offline: RBPF forward pass, then IEKS along the heaviest lineages (module doc)."""

    method = "rbpf-smoother"

    def __init__(self, model: LimbModel, n_particles: int = 1024, *, seed: int = 0, x0=None,
                 lineages: int = RBPFSmootherSettings.lineages,
                 iterations: int = RBPFSmootherSettings.iterations,
                 ess_threshold: float = RBPFSettings.ess_threshold, backend: str = RBPFSettings.backend,
                 calibrated_sd: bool = RBPFSettings.calibrated_sd, sd_factors=RBPFSettings.sd_factors):
        if int(lineages) < 1:
            raise InputError(f"lineages: expected at least 1, got {lineages}")
        self.model, self.x0 = model, x0
        self.n_particles, self.seed = int(n_particles), seed
        self.lineages, self.iterations, self.ess_threshold = int(lineages), int(iterations), ess_threshold
        self.backend = backend
        self.sd_scale = sd_factors_for(model, "rbpf-smoother", calibrated_sd, sd_factors)

    def smooth(self, time, Z, progress=None) -> FilterResult:
        md = self.model
        time, Z = np.asarray(time, float), np.asarray(Z, float)
        flt = RBPF(md, self.n_particles, seed=self.seed, x0=self.x0,
                   ess_threshold=self.ess_threshold, history=True, backend=self.backend,
                   calibrated_sd=False)
        fwd = filter(flt, time, Z, progress)
        # final weights are those before the last step's resampling
        w_last = np.exp(flt.logw - np.max(flt.logw))
        w_last /= w_last.sum()
        order = np.argsort(-w_last, kind="stable")
        seen, picks = set(), []
        for j in order:
            lin = flt.lineage(int(j))
            key = lin[-1]
            if key in seen:
                continue
            seen.add(key)
            picks.append((int(j), lin))
            if len(picks) == self.lineages:
                break
        m0, P0 = smoother_prior(md, self.x0, fwd.mean[0], fwd.cov[0])
        F = md.F_steps(time)
        means, covs, wts = [], [], []
        T = len(time)
        for j, lin in picks:
            regs = np.stack([flt.regime_paths[t][:, lin[t]] for t in range(T)])
            q = flt.regime_variances(regs)
            X, P, _ = ieks(md, time, Z, fwd.mean, m0, P0, self.iterations, q=q, F=F)
            means.append(X)
            covs.append(P)
            wts.append(w_last[j])
        wts = np.array(wts) / np.sum(wts)
        return mixture_result(self.method, time, wts, np.array(means), np.array(covs), fwd,
                              self.sd_scale, self.n_particles)
