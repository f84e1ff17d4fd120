"""Refit filters: every sample answered at once, by a C-EKF (``refit-filter``) or an RBPF
(``refit-rbpf``) re-anchored by frequent fixed-lag solves, or by the pool of the two
(``refit-pool``).

Each sample is answered as it arrives, from the data up to it (strictly causal, zero
delay).  Every ``every_s`` seconds the fixed-lag solve
(:class:`~limbkin.estimators.fixedlag.FixedLagSolver`: the multi-start IEKS over the last
``fit_window_s`` seconds, its hold fallback and the regime refinement) runs, and that
sample's answer is the mixture of its distinct minima at the newest sample; between solves
the bridging C-EKF, restarted from the last solve's best minimum (and, with a posture
prior, updated by it at every sample), answers.

Why: the split of the newest sample is poorly pinned down by the past alone, and under one
Q a C-EKF's split drifts; a solve with the whole last 30 s in view, started from several
splits, is the best zero-delay answer, and re-anchoring a filter to it often keeps the
drift short.  An RBPF's regimes keep the split still while the upper arm holds
(reaching-like motion) but settle into wrong splits on slow continuous motion, which the
solves' search over splits corrects: ``refit-rbpf`` gates the RBPF by the solves.  The
two answers miss their bands in episodes the other does not share, so ``refit-pool``
reports their equal-weight pool, whose band widens by their disagreement.

With ``fit_passes`` > 0 the solves are sliced (:mod:`~limbkin.estimators.fixedlag`,
"Sliced solves"): a solve due at sample k runs ``fit_passes`` RTS passes per sample, and
where it ends, some samples later, its mixture's moments at k carried to that sample by a
bridging C-EKF are the answer (and what ``refit-rbpf`` gates on); no sample waits for a
whole solve, at some cost in accuracy (docs/negative-results.md, "Sliced solves").

On a linear-Gaussian model (no bounds reached, no regimes) both kinds of answer are the
Kalman filter's.  Reported covariances are scaled by each method's sd factors
(:mod:`limbkin.calibration.sd_factors`).

Evidence: docs/results/table5-reaching.md#refit-pool+human-reverting and
docs/results/table5-sinusoidal.md; what was tried and not kept: docs/negative-results.md.
"""
from __future__ import annotations

from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np

from ..calibration.sd_factors import for_method as sd_factors_for
from ..errors import InputError
from ..model.limb import LimbModel
from ..registry import register, settings_for
from .base import OnlineFilter
from .fixedlag import FixedLagSolver, SolveSettings, solve_settings
from .gaussian import pool_moments, scale_cov, split_distance
from .rbpf import RBPF
from .results import Estimate

#: seconds between the solves that re-anchor the filter
EVERY_S = 0.5
#: refit-rbpf: its RBPF's particles
RBPF_PARTICLES = 512
#: refit-pool: its RBPF's particles
POOL_PARTICLES = 128


@dataclass(frozen=True)
class RefitSettings(SolveSettings):
    """``refit-filter``'s options: the solve's (a solve every ``every_s`` = 0.5 s; no lag,
    the bridge always takes the posture prior; ``fit_passes`` slices the solves, module
    doc) and the sd factors (``calibrated_sd``, or
    ``sd_factors`` given explicitly)."""

    every_s: float = EVERY_S
    calibrated_sd: bool = True
    sd_factors: tuple | None = None


@dataclass(frozen=True)
class GatedSettings(RefitSettings):
    """``refit-rbpf``'s and ``refit-pool``'s options: the refit filter's, the RBPF's
    resampling threshold and backend, and the ``gate`` on the squared distance of the two
    angles beyond which a solve re-anchors the RBPF."""

    gate: float = 2.0
    ess_threshold: float = 0.5
    backend: str = "numba"


@dataclass(frozen=True)
class PoolSettings(GatedSettings):
    """``refit-pool``'s options: ``refit-rbpf``'s, with solves over the last 15 s and the
    compiled bridging C-EKF (``refit-rbpf`` and ``refit-filter`` alone keep 30 s and the
    NumPy reference): on the generalisation protocol's folds the pool's phi1 stayed within
    0.006 of the 30 s window's on every motion family of I2A, IA and IAG but the noisy
    protocol family's, at less computing (docs/results/fixed-lag-variants.md against the
    folds' columns of docs/results/generalisation.md).  Its fits stop early (``fit_tol`` =
    0.1) and its RBPF has 128 particles (:data:`POOL_PARTICLES`, against refit-rbpf's
    512): on the same folds the two together moved phi1 by at most 0.003 on every motion
    family of I2A, IA and IAG but the protocol one's (docs/results/refit-pool-variants.md)."""

    fit_window_s: float = 15.0
    bridge_backend: str = "numba"
    fit_tol: float = 0.1


class RefitAnswer(NamedTuple):
    """One sample through the refit filter: the bridging C-EKF's estimate, whether a solve
    ran, and the raw answer (mean (6,), cov (6, 6) before sd factors, minor-mode mass) --
    the solve's where one ran, else the bridge's with the last solve's minor-mode mass."""

    bridge: Estimate
    solved: bool
    mean: np.ndarray
    cov: np.ndarray
    minor: float


@register("refit-filter", kind="online", settings=RefitSettings, posture=True,
          summary="online: a C-EKF re-anchored every 0.5 s by fixed-lag solves; cheaper than refit-pool")
class RefitFilter(OnlineFilter):
    """Online filter (module doc): ``step`` answers each sample at once; :meth:`answer`
    gives the raw answer with the bridge's estimate (what ``refit-rbpf`` composes)."""

    method = "refit-filter"

    def __init__(self, model: LimbModel, *, x0=None, seed: int = 0, **options):
        super().__init__(model, x0)
        s = settings_for(self.method, options)
        self.solver = FixedLagSolver(model, solve_settings(s), x0=x0, bridge_posture=True)
        self.sd_scale = sd_factors_for(model, self.method, s.calibrated_sd, s.sd_factors)
        self._minor = 0.0
        self.n_solves = 0             # diagnostic: solves so far

    @property
    def every_s(self) -> float:
        return self.solver.every_s

    @property
    def window_s(self) -> float:
        return self.solver.window_s

    @property
    def n_hold_fallbacks(self) -> int:
        return self.solver.n_hold_fallbacks

    def answer(self, z, time) -> RefitAnswer:
        """The sample through the solver: where a solve is applied at this sample, its
        mixture's moments at its newest sample -- this one, or for a sliced solve
        (``fit_passes`` > 0) its window's end, carried to this sample by a bridging C-EKF
        (:meth:`FixedLagSolver.carried`); the bridge restarts from its best minimum.  Else
        the bridge's estimate, with the last solve's minor-mode mass."""
        sv = self.solver
        solved = None                  # (the last solve applied, its moments at its newest sample)
        for sol in sv.applied(sv.receive(z, time).solve_due):
            solved = (sol, self._settle(sol))
        est = sv.latest
        if solved is None:
            return RefitAnswer(est, False, est.mean, est.cov, self._minor)
        sol, (mean, cov) = solved
        if sol.end < sv.newest:          # carried from the solve's newest sample to this one
            c = sv.carried(mean, cov, sol.end)
            mean, cov = c.mean, c.cov
        return RefitAnswer(est, True, mean, cov, self._minor)

    def _settle(self, sol):
        """A solve applied at this sample: its minor-mode mass at its newest sample is the
        answers' from now on, and every sample so far is answered; returns its mixture's
        (mean, cov) there."""
        mean, cov, self._minor = sol.moments_at_newest()
        self.solver.settle(sol, self.solver.newest + 1)
        self.n_solves += 1
        return mean, cov

    def _initialise(self, z, time) -> Estimate:
        return self._report(self.answer(z, time), time)

    def _advance(self, z, dt, time) -> Estimate:
        return self._report(self.answer(z, time), time)

    def _report(self, r: RefitAnswer, time) -> Estimate:
        return Estimate(float(time), r.mean, scale_cov(r.cov, self.sd_scale), loglik=r.bridge.loglik,
                        n_missing=r.bridge.n_missing, minor_mode=r.minor)


class GatedAnswers(NamedTuple):
    """One sample through ``refit-rbpf``: the RBPF's estimate, the gated answer (mean, cov,
    minor; raw) -- the solve's where it re-anchored the RBPF, else the RBPF's --, and the
    refit filter's :class:`RefitAnswer`."""

    rbpf: Estimate
    mean: np.ndarray
    cov: np.ndarray
    minor: float
    refit: RefitAnswer


@register("refit-rbpf", kind="online", settings=GatedSettings, particles=RBPF_PARTICLES, posture=True,
          summary="online: an RBPF re-anchored by the fixed-lag solves where their split disagrees")
class RefitRBPF(OnlineFilter):
    """``refit-rbpf``: an RBPF gated by the refit filter's solves (online, each sample at once).

    An :class:`~limbkin.estimators.rbpf.RBPF` (``n_particles`` regime-sampling particles,
    each a C-EKF) runs on every sample and gives the answer; a :class:`RefitFilter` runs
    beside it, and at each of its solves, where the solve's split disagrees with the RBPF's
    -- :func:`~limbkin.estimators.gaussian.split_distance` of the two angles above ``gate``
    -- the RBPF is re-anchored to the solve (:meth:`RBPF.reanchor`: every particle's EKF set
    to the solve's mixture, equal weights, regimes kept) and that sample is answered by the
    solve.  The RBPF never feeds back into the solves.  ``regime_probs``, ``ess``,
    ``resampled`` and ``loglik`` are the RBPF's; ``n_resets`` counts the re-anchorings.
    """

    method = "refit-rbpf"

    def __init__(self, model: LimbModel, n_particles: int = RBPF_PARTICLES, *, seed: int = 0,
                 x0=None, **options):
        super().__init__(model, x0)
        s = settings_for(self.method, options)
        if not s.gate >= 0.0:
            raise InputError(f"{self.method}: gate expected a squared distance >= 0, got {s.gate}")
        self.gate = float(s.gate)
        refit = {f.name: getattr(s, f.name) for f in fields(RefitSettings)}
        self.refit = RefitFilter(model, x0=x0, **dict(refit, calibrated_sd=False, sd_factors=None))
        self.rbpf = RBPF(model, n_particles, seed=seed, x0=x0, ess_threshold=s.ess_threshold,
                         backend=s.backend, calibrated_sd=False)
        self.sd_scale = sd_factors_for(model, self.method, s.calibrated_sd, s.sd_factors)
        self.n_resets = 0             # diagnostic: re-anchorings so far

    @property
    def n_particles(self) -> int:
        return self.rbpf.N

    @property
    def n_solves(self) -> int:
        return self.refit.n_solves

    @property
    def every_s(self) -> float:
        return self.refit.every_s

    def answers(self, z, time) -> GatedAnswers:
        """One sample through both filters (they share no state or random numbers)."""
        fa = self.refit.answer(z, time)
        er = self.rbpf.step(z, time)
        if fa.solved and split_distance(er.mean, er.cov, fa.mean, fa.cov) > self.gate:
            self.rbpf.reanchor(fa.mean, fa.cov)
            self.n_resets += 1
            return GatedAnswers(er, fa.mean, fa.cov, fa.minor, fa)
        return GatedAnswers(er, er.mean, er.cov, er.minor_mode, fa)

    def _initialise(self, z, time) -> Estimate:
        return self._report(self.answers(z, time), time)

    def _advance(self, z, dt, time) -> Estimate:
        return self._report(self.answers(z, time), time)

    def _report(self, g: GatedAnswers, time) -> Estimate:
        er = g.rbpf
        return Estimate(float(time), g.mean, scale_cov(g.cov, self.sd_scale), ess=er.ess,
                        resampled=er.resampled, loglik=er.loglik, n_missing=er.n_missing,
                        collapsed=er.collapsed, regime_probs=er.regime_probs, minor_mode=g.minor)


@register("refit-pool", kind="online", settings=PoolSettings, particles=POOL_PARTICLES, posture=True,
          summary="online: the equal-weight pool of refit-filter's and refit-rbpf's answers; best online")
class RefitPool(OnlineFilter):
    """``refit-pool``: the equal-weight pool of ``refit-filter``'s and ``refit-rbpf``'s
    answers (online, each sample at once).

    One :class:`RefitRBPF` computes both answers at every sample: the gated RBPF's and its
    refit filter's.  The pool (:func:`~limbkin.estimators.gaussian.pool_moments`) has the
    mean of the two and a covariance that adds the spread between them, so where they
    disagree the band widens by as much.  ``loglik``: log((p_rbpf + p_bridge) / 2) of the
    two filters' predictive densities; ``regime_probs``, ``ess``, ``resampled``,
    ``collapsed``: the RBPF's.
    """

    method = "refit-pool"

    def __init__(self, model: LimbModel, n_particles: int = POOL_PARTICLES, *, seed: int = 0,
                 x0=None, **options):
        super().__init__(model, x0)
        s = settings_for(self.method, options)
        inner = {f.name: getattr(s, f.name) for f in fields(GatedSettings)}   # the pool's own
        self.gated = RefitRBPF(model, n_particles, seed=seed, x0=x0,
                               **dict(inner, calibrated_sd=False, sd_factors=None))
        self.sd_scale = sd_factors_for(model, self.method, s.calibrated_sd, s.sd_factors)

    @property
    def n_particles(self) -> int:
        return self.gated.n_particles

    @property
    def n_resets(self) -> int:
        return self.gated.n_resets

    @property
    def n_solves(self) -> int:
        return self.gated.n_solves

    @property
    def every_s(self) -> float:
        return self.gated.every_s

    def _initialise(self, z, time) -> Estimate:
        return self._report(self.gated.answers(z, time), time)

    def _advance(self, z, dt, time) -> Estimate:
        return self._report(self.gated.answers(z, time), time)

    def _report(self, g: GatedAnswers, time) -> Estimate:
        er, fa = g.rbpf, g.refit
        mean, cov, minor = pool_moments(g.mean, g.cov, g.minor, fa.mean, fa.cov, fa.minor)
        loglik = float(np.logaddexp(er.loglik, fa.bridge.loglik) - np.log(2.0))
        return Estimate(float(time), mean, scale_cov(cov, self.sd_scale), ess=er.ess,
                        resampled=er.resampled, loglik=loglik, n_missing=er.n_missing,
                        collapsed=er.collapsed, regime_probs=er.regime_probs, minor_mode=minor)
