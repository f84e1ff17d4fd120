"""Particle filters: C-ERPF and ERPF (paper §III-C, Table 1) and the bootstrap filter.

One class, :class:`ParticleFilter`, with pluggable parts:

* ``proposal="ekf"``: the importance density of eqs. (18)-(19), one EKF linearisation at
  F x_{t-1} per particle (ERPF / C-ERPF); ``proposal="transition"``: the transition (9)
  itself, so the weight is the likelihood (bootstrap, Gordon et al. 1993).
* ``constrained``: the box C of eq. (9) is used (C-ERPF: proposal mean projected into C and
  the indicator in the weights; bootstrap: the indicator) or ignored (ERPF).  Projection is
  :meth:`LimbModel.project`: rates and accelerations clipped, an angle outside its bounds
  sent to the bound nearest along the circle (one that just crossed pi, wrapped to -pi,
  goes back to pi, not to the far bound).
* ``resampling``: a scheme from :mod:`limbkin.estimators.resampling`, run when
  ESS = 1 / sum w^2 falls below ``ess_threshold * N``.
* ``regularise``: post-regularisation after resampling (Musso, Oudjane & Le Gland 2001):
  each resampled particle gets Gaussian-kernel jitter ``h * D eps`` where ``D D^T`` is the
  kernel covariance K (Cholesky with a jitter of 1e-12 times its mean variance on the
  diagonal) and ``h = bandwidth_scale * (4 / (N (d + 2)))^(1 / (d + 4))`` with d = 6, the
  optimal bandwidth for a Gaussian kernel and Gaussian target (h = 0.42 at N = 3000).
  K is the weighted covariance P (eq. 17) before resampling, except in a *degenerate* step
  (ESS < :data:`DEGENERATE_ESS`): there P describes the few particles that carry the
  weight, not the posterior (it is 0 once one particle has it all, and the cloud would
  stay on that particle), so ``K = P_healthy + diag(q)`` with P_healthy the weighted
  covariance of the most recent step whose ESS was at least DEGENERATE_ESS (the initial
  cloud's before any) and q the transition's per-step variances, a floor that keeps K
  positive definite.  In constrained filters a jittered particle that leaves C keeps its
  un-jittered value.
* ``backend``: ``"numba"`` (compiled kernels, default) or ``"numpy"`` (the vectorised
  reference).  Both consume identical random draws and agree to round-off.

Per step (Table 1): draw, propagate and weight (eq. 16, with 1_C), normalise, resample if
the ESS is low, then report the mean (eq. 15) and covariance (eq. 17) of the particle
cloud after that step, ESS, whether it resampled, and log p(z_t | z_{0:t-1}) estimated as
log sum_i w_{t-1}^i * incremental weight_i.

Randomness: one counter-based stream per filter (:mod:`limbkin.estimators.random`),
consumed in a fixed order (initial draws; then per step N x 6 normals for the proposal, and
on resampling the scheme's uniforms and N x 6 normals for the kernel).  Same seed, same
output, whatever the backend or the number of threads.

If every weight vanishes (no particle is compatible with the observation and C), the
filter keeps its propagated particles (projected into C when constrained) with uniform
weights, flags the sample ``collapsed`` and reports an infinite negative log-likelihood
increment for it.
"""
from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..model.limb import LimbModel
from ..registry import CONSTANT_ACCELERATION, register
from . import reference as ref
from . import resampling
from .base import OnlineFilter
from .random import CounterRNG
from .init import initial_particles, weighted_moments
from .results import Estimate
from .switching import RegimeSampler

LOG2PI = math.log(2.0 * math.pi)
BACKENDS = ("numba", "numpy")
KERNELS = ("musso", "shrink")

#: ESS below which a cloud is degenerate: its weight sits on fewer than this many particles,
#: so its weighted covariance no longer describes the posterior's spread (it is exactly 0
#: once one particle carries all the weight).  A step that resamples such a cloud builds the
#: regularisation kernel from the last healthy covariance instead (see the module doc).
DEGENERATE_ESS = 5.0


def optimal_bandwidth(n: int, d: int = 6) -> float:
    """Musso et al.'s optimal Gaussian-kernel bandwidth (4 / (N (d + 2)))^(1 / (d + 4))."""
    return (4.0 / (n * (d + 2.0))) ** (1.0 / (d + 4.0))


def _kernel_factor(cov):
    """Lower Cholesky factor of ``cov`` with a documented jitter; diagonal fallback."""
    jitter = 1e-12 * max(float(np.trace(cov)) / cov.shape[0], 1e-300)
    try:
        return np.linalg.cholesky(cov + jitter * np.eye(cov.shape[0]))
    except np.linalg.LinAlgError:
        return np.diag(np.sqrt(np.clip(np.diag(cov), 0.0, None)))


@dataclass(frozen=True)
class ParticleSettings:
    """The options of the point-particle filters (ERPF, C-ERPF): the resampling rule
    (resample when ESS < ``ess_threshold`` N, by ``resampling_scheme``), the regularisation
    kernel (``kernel``, its bandwidth times ``bandwidth_scale``) and the compute path
    (``backend``, ``threads``)."""

    ess_threshold: float = 0.5
    resampling_scheme: str = "systematic"
    bandwidth_scale: float = 1.0
    kernel: str = "musso"
    backend: str = "numba"
    threads: int = 1


@dataclass(frozen=True)
class BootstrapSettings(ParticleSettings):
    """The bootstrap filter's options: the particle filters', and whether to regularise
    (off: the plain SIR filter)."""

    regularise: bool = False


class ParticleFilter(OnlineFilter):
    """Sequential importance resampling filter on a :class:`LimbModel` (see module doc)."""

    def __init__(self, model: LimbModel, n_particles: int = 3000, *, proposal: str = "ekf",
                 constrained: bool = True, regularise: bool = True,
                 ess_threshold: float = ParticleSettings.ess_threshold,
                 resampling_scheme: str = ParticleSettings.resampling_scheme,
                 bandwidth_scale: float = ParticleSettings.bandwidth_scale,
                 kernel: str = ParticleSettings.kernel, seed: int = 0, x0=None,
                 backend: str = ParticleSettings.backend, threads: int = ParticleSettings.threads,
                 method: str | None = None):
        super().__init__(model, x0)
        if int(n_particles) < 2:
            raise InputError(f"particles: expected at least 2, got {n_particles}")
        if proposal not in ("ekf", "transition"):
            raise InputError(f"proposal: expected 'ekf' or 'transition', got {proposal!r}")
        if not 0.0 <= ess_threshold <= 1.0:
            raise InputError(f"ess threshold: expected a fraction in [0, 1], got {ess_threshold}")
        if backend not in BACKENDS:
            raise InputError(f"backend: expected one of {', '.join(BACKENDS)}, got {backend!r}")
        self.N = int(n_particles)
        self.proposal = proposal
        self.constrained = constrained
        self.regularise = regularise
        self.ess_threshold = ess_threshold
        self.resample_fn = resampling.get(resampling_scheme)
        self.resampling_scheme = resampling_scheme
        self.bandwidth = bandwidth_scale * optimal_bandwidth(self.N)
        if kernel not in KERNELS:
            raise InputError(f"kernel: expected one of {', '.join(KERNELS)}, got {kernel!r}")
        if kernel == "shrink" and not self.bandwidth < 1.0:
            raise InputError(f"kernel 'shrink' needs a bandwidth below 1, got {self.bandwidth:.3g}")
        self.kernel = kernel
        self.shrink = 1.0 if kernel == "musso" else math.sqrt(1.0 - self.bandwidth**2)
        self.seed = seed
        self.backend = backend
        self.threads = max(1, int(threads))
        self.method = method or {("ekf", True): "c-erpf", ("ekf", False): "erpf",
                                 ("transition", True): "bootstrap",
                                 ("transition", False): "bootstrap-unconstrained"}[(proposal, constrained)]
        if any(model.kappa):
            raise InputError(f"{self.method}: the particle filters' compiled kernels implement the "
                             f"paper's constant-acceleration transition, and this model's has velocity "
                             f"reversion (kappa = {list(model.kappa)}); use transition 'human' or the "
                             f"layout's, or an EKF-based method (c-ekf, rbpf, map-smoother, "
                             f"lag-smoother, refit-filter)")
        self.rng = CounterRNG(seed, backend)
        self._hcov = np.zeros((6, 6))   # the last healthy weighted covariance (DEGENERATE_ESS)
        self._healthy = False           # set at the first step (the initial cloud's)
        self.X = None       # (N, 6), Fortran order: X.T is the kernels' (6, N) SoA view
        self.logw = None
        self._Xbuf = self._lwbuf = None   # the general path's recycled buffers (allocated on use)
        self._full_terms = None
        if backend == "numba":
            from . import codegen, kernels  # compiled on first use, cached on disk

            self._k = kernels
            self._gen = codegen.kernels_for(model.structure)
            self._dist = model.sensor_table()[2]
        self._pool = ThreadPoolExecutor(self.threads) if (self.threads > 1 and backend == "numba") else None
        # jump-Markov transition noise: each particle carries one regime per link
        self._reg = RegimeSampler(model) if model.regimes is not None else None
        self.R = None       # (2, N) int64 regimes (None without regimes)
        # one compiled call per step where the whole step is in compiled code
        self._fused = (backend == "numba" and self.threads == 1 and resampling_scheme == "systematic"
                       and self._reg is None)
        self._is_ekf = proposal == "ekf"
        self._q, self._lo, self._hi = model.Q_diag, model.lower_bound, model.upper_bound
        self._key64 = np.uint64(self.rng.key)
        if self._fused:
            N = self.N
            self._fb = {"Xn": np.empty((N, 6), order="F"), "Xr": np.empty((N, 6), order="F"),
                        "lwn": np.empty(N), "eps": np.empty((6, N)), "w": np.empty(N),
                        "idx": np.empty(N, np.int64), "D": np.empty((6, 6)), "mean": np.empty(6),
                        "cov": np.empty((6, 6)), "info": np.empty(3)}
            # the fused kernel's packed scalars; lognorm (1) and dt (2) change per step
            self._sc = np.array([float(self._is_ekf), 0.0, 0.0, float(constrained),
                                 model.upper_length, model.gravity, ess_threshold,
                                 float(regularise), self.bandwidth, self.shrink, DEGENERATE_ESS])

    def __getstate__(self):
        """The filter's state for a checkpoint (pickle): everything but the compiled
        kernels and the thread pool, which :meth:`__setstate__` rebuilds."""
        state = self.__dict__.copy()
        for k in ("_k", "_gen", "_pool"):
            state.pop(k, None)
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        if self.backend == "numba":
            from . import codegen, kernels

            self._k = kernels
            self._gen = codegen.kernels_for(self.model.structure)
        self._pool = ThreadPoolExecutor(self.threads) if (self.threads > 1 and self.backend == "numba") else None

    @property
    def n_particles(self) -> int:
        return self.N

    @property
    def particles(self):
        """Current particles (N, 6) and normalised log-weights (N,) (copies)."""
        return np.ascontiguousarray(self.X), self.logw.copy()

    # ---- steps ---------------------------------------------------------------------
    def _initialise(self, z, time):
        X, self.logw, ll = initial_particles(self.model, z, self.N, self.rng, self.x0,
                                             self.constrained)
        self.X = np.asfortranarray(X)
        self._healthy = False   # the initial cloud's covariance is the first healthy one
        if self._reg is not None:   # regimes from the chains' stationary distributions
            self.R = self._reg.initial(self.rng.random((2, self.N)))
        ess = 1.0 / float(np.sum(np.exp(2.0 * self.logw)))
        return self._finish(time, z, ess, ll, False)

    def _obs_terms(self, z):
        """(z with missing set to 0, R^-1 with missing set to 0, constant of the log weight);
        also sets ``self._nmiss``, the number of missing channels."""
        if self._full_terms is not None and all(map(math.isfinite, z.tolist())):   # the usual case
            self._nmiss = 0
            return z, *self._full_terms
        mask = np.isfinite(z)
        full = bool(mask.all())
        self._nmiss = int(mask.size - np.count_nonzero(mask))
        m = self.model
        R = m.R_diag
        rinv = np.where(mask, 1.0 / R, 0.0)
        lognorm = -0.5 * float(np.sum(np.log(R[mask]) + LOG2PI))
        if self.proposal == "ekf":   # with regimes the log-determinant of Q is per particle
            lognorm -= 0.5 * float(6 * LOG2PI + (0.0 if self._reg is not None else np.sum(np.log(m.Q_diag))))
        if full:
            self._full_terms = (rinv, lognorm)
            return z, rinv, lognorm
        return np.where(mask, z, 0.0), rinv, lognorm

    def _advance(self, z, dt, time):
        m = self.model
        zz, rinv, lognorm = self._obs_terms(z)
        if self._fused:
            return self._advance_fused(zz, rinv, lognorm, dt, time, z)
        qT = lq = None
        if self._reg is not None:
            qT, lq = self._switch_regimes()
        epsT = self.rng.normals_soa(self.N)   # (6, N)
        moments = None
        if self.backend == "numpy":
            fn = ref.propagate_ekf if self.proposal == "ekf" else ref.propagate_bootstrap
            Xn, lw = fn(m, self.X, self.logw, zz, rinv, lognorm, dt, self.constrained, epsT.T,
                        q=None if qT is None else qT.T)
            lw, lse, ess = ref.normalise_moments(lw)
        else:
            Xn, lw = self._Xbuf, self._lwbuf
            if Xn is None:
                Xn, lw = np.empty((self.N, 6), order="F"), np.empty(self.N)
            self._propagate_numba(zz, rinv, lognorm, dt, epsT, Xn, lw, qT, lq)
            moments = (np.empty(6), np.empty((6, 6)))
            lse, ess = self._gen.normalise_moments(lw, Xn.T, *moments)
            self._Xbuf, self._lwbuf = self.X, self.logw  # recycle the old cloud's memory
        if lse == -np.inf:  # every weight vanished
            Xn = np.asfortranarray(m.project_circular(Xn) if self.constrained else Xn)
            lw = np.full(self.N, -math.log(self.N))
            ess, moments = float(self.N), None
        self.X, self.logw = Xn, lw
        return self._finish(time, z, ess, lse, lse == -np.inf, moments)

    def _advance_fused(self, zz, rinv, lognorm, dt, time, z):
        """The numba path in one compiled call (systematic resampling, one thread)."""
        b, sc = self._fb, self._sc
        sc[1] = lognorm
        sc[2] = dt
        Xn, Xr, lwn, info, mean, cov = b["Xn"], b["Xr"], b["lwn"], b["info"], b["mean"], b["cov"]
        self.rng.pos = self._gen.fused_step(
            self.X.T, self.logw, Xn.T, lwn, Xr.T, b["eps"], zz, rinv, self._q, self._lo, self._hi,
            self._dist, sc, self._key64, self.rng.pos, mean, cov, self._hcov, b["w"], b["idx"],
            b["D"], info)
        lse, ess, resampled = info.tolist()
        resampled = resampled != 0.0
        m = self.model
        if lse == -np.inf:  # every weight vanished: the general path's handling
            Xn = np.asfortranarray(m.project_circular(b["Xn"]) if self.constrained else b["Xn"].copy())
            self.X, self.logw = Xn, np.full(self.N, -math.log(self.N))
            return self._finish(time, z, float(self.N), lse, True, None)
        new = "Xr" if resampled else "Xn"
        old_X, old_lw = self.X, self.logw
        self.X, self.logw = (Xr if resampled else Xn), lwn
        b[new], b["lwn"] = old_X, old_lw
        return Estimate(time, mean.copy(), cov.copy(), ess=ess, resampled=resampled,
                        loglik=lse, n_missing=self._nmiss, collapsed=False)

    def _switch_regimes(self):
        """Advance every particle's regime chains (2 N uniforms); returns the per-particle
        variances qT (6, N) and log terms lq = -1/2 sum_k log qT[k] (N,)."""
        qT = np.ascontiguousarray(self._reg.switch(self.R, self.rng.random((2, self.N))).T)
        lq = -0.5 * np.sum(np.log(qT), axis=0)
        return qT, lq

    def _propagate_numba(self, zz, rinv, lognorm, dt, epsT, Xout, lwout, qT=None, lq=None):
        m = self.model
        if qT is None:
            fn = self._gen.propagate_ekf if self.proposal == "ekf" else self._gen.propagate_bootstrap
            qargs = (m.Q_diag,)
        else:
            fn = self._gen.propagate_ekf_pq if self.proposal == "ekf" else self._gen.propagate_bootstrap_pq
            qargs = (qT, lq)
        args = (self.X.T, self.logw, zz, rinv, lognorm, dt, *qargs, m.lower_bound, m.upper_bound,
                self.constrained, self._dist, m.upper_length, m.gravity, epsT, Xout.T, lwout)
        if self._pool is None:
            fn(*args, 0, self.N)
        else:
            B = self._gen.BLOCK
            edges = (np.linspace(0, self.N // B, self.threads + 1).astype(int) * B)
            edges[-1] = self.N
            futs = [self._pool.submit(fn, *args, int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]
            for f in futs:
                f.result()

    def _resample_indices(self, w):
        if self.backend == "numba" and self.resampling_scheme == "systematic":
            idx = np.empty(self.N, np.int64)
            self._k.systematic_indices(w, self.rng.random(), idx)
            return idx
        return self.resample_fn(w, self.rng)

    def _finish(self, time, z, ess, ll, collapsed, moments=None) -> Estimate:
        """Resample if needed (step 4 of Table 1), then estimate (steps 5-6).

        ``moments``: the weighted mean and covariance of the current cloud, if known.
        """
        resampled = ess < self.ess_threshold * self.N
        if moments is None:
            moments = self._moments()
        degenerate = ess < DEGENERATE_ESS
        if not degenerate or not self._healthy:
            self._hcov[...] = moments[1]
            self._healthy = True
        if resampled:
            mean, cov = moments
            if self.backend == "numba":
                w = np.empty(self.N)
                self._k.normalised_weights(self.logw, w)
            else:
                w = np.exp(self.logw)
                w /= w.sum()
            idx = self._resample_indices(w)
            if self.R is not None:
                self.R = self.R[:, idx]
            if self.regularise:
                K = self._degenerate_kernel_cov() if degenerate else cov
                if self.backend == "numpy":
                    D = _kernel_factor(K)
                else:
                    D = np.empty((6, 6))
                    self._k.kernel_factor(K, D)
                epsT = self.rng.normals_soa(self.N)
                lo, hi = self.model.lower_bound, self.model.upper_bound
                if self.backend == "numpy":
                    X = ref.regularise(self.X, idx, D, self.bandwidth, epsT.T, lo, hi, self.constrained,
                                       self.shrink, mean)
                else:
                    X = np.empty((self.N, 6), order="F")
                    self._k.regularise(self.X.T, idx, D, self.bandwidth, self.shrink, mean, epsT,
                                       lo, hi, self.constrained, X.T)
            else:
                X = np.asfortranarray(self.X[idx])
            self.X = X
            self.logw = np.full(self.N, -math.log(self.N))
            moments = self._moments(uniform=True)
        mean, cov = moments
        return Estimate(time, mean, cov, ess=float(ess), resampled=bool(resampled),
                        loglik=float(ll), n_missing=self._n_missing(z),
                        collapsed=bool(collapsed), regime_probs=self._regime_probs())

    def _degenerate_kernel_cov(self):
        """The kernel covariance of a degenerate step: K = P_healthy + diag(q).

        P_healthy is the weighted covariance (eq. 17) of the most recent step whose ESS was
        at least :data:`DEGENERATE_ESS` (the initial cloud's before any such step); adding
        the transition's per-step variances q keeps K positive definite (every eigenvalue
        at least min q) even when P_healthy is singular.
        """
        K = self._hcov.copy()
        K.flat[::7] += self._q
        return K

    def _regime_probs(self):
        """Posterior probability of each regime per link, (2, K) (None without regimes)."""
        if self.R is None:
            return None
        w = np.exp(self.logw - np.max(self.logw))
        w /= w.sum()
        return self._reg.probabilities(self.R, w)

    def _n_missing(self, z):
        return int(np.count_nonzero(~np.isfinite(z)))

    def _moments(self, uniform=False):
        """Weighted mean and covariance of the cloud (``uniform``: the weights are 1/N)."""
        if self.backend == "numpy":
            return weighted_moments(self.X, self.logw)
        mean, cov = np.empty(6), np.empty((6, 6))
        if uniform:
            self._gen.uniform_moments(self.X.T, mean, cov)
            return mean, cov
        lw = self.logw.copy()
        self._gen.normalise_moments(lw, self.X.T, mean, cov)
        return mean, cov


@register("c-erpf", kind="online", settings=ParticleSettings, particles=3000,
          transitions=CONSTANT_ACCELERATION, paper="§III-C, Table 1",
          summary="the paper's constrained extended regularised particle filter; best with sensors on both segments")
def CERPF(model, n_particles=3000, **kw):
    """C-ERPF (Table 1 with the projection of §III-C5): the paper's proposed method."""
    return ParticleFilter(model, n_particles, proposal="ekf", constrained=True, **kw)


@register("erpf", kind="online", settings=ParticleSettings, particles=3000,
          transitions=CONSTANT_ACCELERATION, paper="§IV-B",
          summary="the ERPF without bounds: a baseline of the paper's Table 5")
def ERPF(model, n_particles=3000, **kw):
    """ERPF: as C-ERPF without constraints (bounds at +-infinity, §IV-B)."""
    return ParticleFilter(model, n_particles, proposal="ekf", constrained=False, **kw)


@register("bootstrap", kind="online", settings=BootstrapSettings, particles=3000,
          transitions=CONSTANT_ACCELERATION, paper="ref. [36]",
          summary="bootstrap SIR filter (transition proposal): a textbook baseline")
def Bootstrap(model, n_particles=3000, **kw):
    """Bootstrap SIR filter: transition (9) as proposal, indicator of C, no regularisation."""
    kw.setdefault("regularise", BootstrapSettings.regularise)
    return ParticleFilter(model, n_particles, proposal="transition", constrained=True, **kw)
