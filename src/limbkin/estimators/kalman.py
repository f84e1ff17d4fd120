"""Extended Kalman filter (EKF) and constrained EKF (C-EKF), paper §III-B and §IV-B.

Predict (eq. 8 linear, so exact):   x- = F x,  P- = F P F^T + Q.
C-EKF additionally projects the predicted state into C ("prior estimate projection",
Simon 2010, ref. [40] of the paper): x- <- clip(x-, b, c).

Update with the Jacobian H of h at x- (analytic, eqs. 3-5, 11), only over the observed
channels (NaN = missing)::

    S = H P- H^T + R,   K = P- H^T S^-1,   x = x- + K (z - h(x-)),
    P = (I - K H) P- (I - K H)^T + K R K^T     (Joseph form, then symmetrised)

Angles are wrapped to ]-pi, pi] after each step.  ``loglik`` is log N(z; h(x-), S).

Backends: ``numba`` (default) runs each step in the compiled ``ekf_steps`` of
:mod:`limbkin.estimators.codegen` (the particle kernels' measurement model and the RBPF's
Joseph update, :func:`~limbkin.estimators.gaussian.joseph_update`), one sample per
:meth:`~EKF.step` and a whole recording in one call of :meth:`~EKF.run` -- the same
compiled step, so streamed and whole-recording answers are equal to the last bit.
``numpy`` is the reference (``model.h``, ``model.jacobian``, ``model.F`` and
:func:`~limbkin.estimators.gaussian.kalman_update`): the two agree to round-off (tested).
The first sample initialises the same way in both (:meth:`EKF._initialise`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..model import kinematics as kin
from ..model.limb import LimbModel
from ..registry import register
from .base import OnlineFilter
from .gaussian import kalman_update
from .init import N_KALMAN_INIT, initial_particles, weighted_moments
from .results import Estimate, FilterResult

BACKENDS = ("numba", "numpy")


@dataclass(frozen=True)
class KalmanSettings:
    """The Kalman filters' one option: ``backend`` numba (compiled) or numpy (the
    reference); their model is the rest of their settings."""

    backend: str = "numba"


class EKFKernel:
    """The compiled ``ekf_steps`` of a model's layout with the model's arrays packed for it.

    A plain object of arrays (it pickles with the filter); the compiled module is looked up
    by the layout structure at each call (:func:`limbkin.estimators.codegen.kernels_for`
    keeps it, so only the first call of a process generates or loads it)."""

    def __init__(self, model: LimbModel, constrained: bool):
        self.structure = model.structure
        self.sc = np.array([float(constrained), model.upper_length, model.gravity,
                            model.kappa[0], model.kappa[1]])
        self.q = model.Q_diag
        self.R = model.R_diag
        self.lower, self.upper = model.lower_bound, model.upper_bound
        self.dist = np.ascontiguousarray(model.sensor_table()[2])

    def steps(self, x, P, Z, dt):
        """Run the rows of ``Z`` (n, m) with steps ``dt`` (n,) from the state (x, P).

        Returns (mean (n, 6), cov (n, 6, 6), loglik (n,), n_missing (n,)); raises
        ``numpy.linalg.LinAlgError`` where an innovation covariance is not positive definite
        (as the reference's Cholesky factorisation does)."""
        from . import codegen

        n = Z.shape[0]
        mean, cov = np.empty((n, 6)), np.empty((n, 6, 6))
        ll, nmiss = np.empty(n), np.empty(n, np.int64)
        bad = codegen.kernels_for(self.structure).ekf_steps(
            np.ascontiguousarray(x, float), np.ascontiguousarray(P, float),
            np.ascontiguousarray(Z, float), np.ascontiguousarray(dt, float), self.sc, self.q,
            self.R, self.lower, self.upper, self.dist, mean, cov, ll, nmiss)
        if bad >= 0:
            raise np.linalg.LinAlgError(f"EKF: the innovation covariance of row {bad} of this "
                                        "block is not positive definite")
        return mean, cov, ll, nmiss


@register("ekf", kind="online", settings=KalmanSettings, paper="§III-B",
          summary="extended Kalman filter: the cheapest, unconstrained; a baseline")
class EKF(OnlineFilter):
    """Extended Kalman filter on the model of §II; ``constrained=True`` gives the C-EKF.

    ``backend``: ``numba`` (compiled steps; :meth:`run` takes a whole recording in one
    call) or ``numpy`` (the reference); see the module doc."""

    method = "ekf"
    #: rows per compiled call when :meth:`run` reports progress
    PROGRESS_BLOCK = 4096

    def __init__(self, model: LimbModel, x0=None, constrained: bool = False, seed: int = 0,
                 backend: str = KalmanSettings.backend):
        super().__init__(model, x0)
        if backend not in BACKENDS:
            raise InputError(f"backend: expected one of {', '.join(BACKENDS)}, got {backend!r}")
        self.constrained = constrained
        self.seed = seed
        self.backend = backend
        self.kernel = EKFKernel(model, constrained) if backend == "numba" else None
        self.x = None
        self.P = None
        if constrained:
            self.method = "c-ekf"

    def _estimate(self, time, ll, z):
        return Estimate(time, self.x.copy(), self.P.copy(), loglik=ll,
                        n_missing=int(np.sum(~np.isfinite(z))))

    def _initialise(self, z, time):
        m = self.model
        if self.x0 is not None:
            self.x, self.P = self.x0.copy(), m.Q.copy()
            if self.constrained:
                self.x = m.project(self.x)
            self._update(z)
            return self._estimate(time, self._ll, z)
        rng = np.random.default_rng(self.seed)
        X, logw, _ = initial_particles(m, z, N_KALMAN_INIT, rng, None, self.constrained)
        self.x, self.P = weighted_moments(X, logw)
        return self._estimate(time, 0.0, z)

    def _update(self, z):
        m = self.model
        self.x, self.P, self._ll = kalman_update(self.x, self.P, z, m.h(self.x)[0],
                                                 m.jacobian(self.x)[0], m.R_diag)
        self.x = kin.wrap_state(self.x)

    def set_state(self, x, P, time: float) -> None:
        """Make (x (6,), P (6, 6)) the filter's estimate of the sample at ``time``: the next
        :meth:`step` predicts from it (the fixed-lag solver restarts its bridge this way)."""
        self.x, self.P = np.asarray(x, float), np.asarray(P, float)
        self._last_time = float(time)

    def predict(self, dt):
        """The reference's prediction over ``dt`` (NumPy): x <- F x (wrapped; projected
        into C for the C-EKF), P <- F P F^T + Q."""
        F = self.model.F(dt)
        self.x = kin.wrap_state(F @ self.x)
        self.P = F @ self.P @ F.T + self.model.Q
        if self.constrained:
            self.x = self.model.project(self.x)

    def _advance(self, z, dt, time):
        if self.kernel is not None:
            mean, cov, ll, nmiss = self.kernel.steps(self.x, self.P, z[None], np.array([dt]))
            self.x, self.P = mean[0].copy(), cov[0].copy()
            return Estimate(time, mean[0], cov[0], loglik=float(ll[0]), n_missing=int(nmiss[0]))
        self.predict(dt)
        self._update(z)
        return self._estimate(time, self._ll, z)

    def run(self, times, Z, progress=None) -> FilterResult:
        """A whole recording (times (T,), Z (T, m)) through the compiled steps in one call
        (the numpy backend: sample by sample, :meth:`OnlineFilter.run`).  The first sample
        of a fresh filter initialises through :meth:`step`; the answers, the errors (a
        time that does not increase, a row of the wrong width) and the state left behind
        are those of feeding the samples one by one.  ``progress``: a wrapper of the
        iterable of row indices (then the rows run in blocks of ``PROGRESS_BLOCK``)."""
        if self.kernel is None:
            return super().run(times, Z, progress)
        times, Z = np.asarray(times, float), np.asarray(Z, float)
        T = len(times)
        mean, cov = np.empty((T, 6)), np.empty((T, 6, 6))
        ll, nmiss = np.zeros(T), np.zeros(T, np.int64)
        start = 0
        if T and self._last_time is None:
            e = self.step(Z[0], times[0])
            mean[0], cov[0], ll[0], nmiss[0] = e.mean, e.cov, e.loglik, e.n_missing
            start = 1
        if start < T:
            self.observation(Z[start])
        prev = np.concatenate([[self._last_time], times[start:-1]]) if start < T else times[:0]
        dt = times[start:] - prev
        bad = np.flatnonzero(~(dt > 0))
        stop = start + int(bad[0]) if len(bad) else T

        def block(a, b):
            if b > a:
                mean[a:b], cov[a:b], ll[a:b], nmiss[a:b] = self.kernel.steps(
                    self.x, self.P, Z[a:b], dt[a - start:b - start])
                self.x, self.P = mean[b - 1].copy(), cov[b - 1].copy()
                self._last_time = float(times[b - 1])

        if progress is None:
            block(start, stop)
        else:
            done = start
            for t in progress(range(T)):
                if done <= t < stop:
                    block(done, min(t + self.PROGRESS_BLOCK, stop))
                    done = min(t + self.PROGRESS_BLOCK, stop)
        if stop < T:
            raise InputError(f"time must increase strictly: got {float(times[stop])} after "
                             f"{self._last_time}")
        return FilterResult(method=self.method, time=times.copy(), mean=mean, cov=cov,
                            ess=np.full(T, np.nan), resampled=np.zeros(T, bool),
                            loglik_increments=ll, n_missing=nmiss, collapsed=np.zeros(T, bool),
                            n_particles=0)


@register("c-ekf", kind="online", settings=KalmanSettings, paper="§IV-B",
          summary="EKF with the prediction projected into the bounds: cheap, low compute")
class CEKF(EKF):
    """Constrained EKF: EKF with the predicted state projected into C (§IV-B)."""

    method = "c-ekf"

    def __init__(self, model: LimbModel, x0=None, seed: int = 0,
                 backend: str = KalmanSettings.backend):
        super().__init__(model, x0, constrained=True, seed=seed, backend=backend)
