"""Refit filters: every sample answered at once, by a C-EKF (``refit-filter``) or an RBPF
(``refit-rbpf``) re-anchored by frequent MAP fits, or by the pool of the two
(``refit-pool``).

The online form of :mod:`limbkin.estimators.fixedlag` (``refit-filter``).  Each sample
is answered as it arrives, from the data up to it (strictly causal, zero delay):

* every ``every_s`` seconds (default 0.5) the fixed-lag smoother's whole solve -- the
  multi-start IEKS over the last ``window_s`` (30) seconds, its hold fallback and the
  regime refinement, steps 1-5 of :mod:`limbkin.estimators.fixedlag` -- and the answer
  for the newest sample is the mixture of its distinct minima read there (means weighted
  by exp(-J), bands by the tempered exp(-J / tau), as ``lag-smoother``'s);
* between solves, the bridging C-EKF (under the regimes' moment-matched Q), restarted from
  the last solve's newest state and covariance, gives the answer; ``minor_mode`` is the
  last solve's.  With a posture prior on the model (:mod:`limbkin.model.posture`) the fits
  use it as ``lag-smoother``'s do, and the bridge takes it as a second update per sample,
  as the RBPF does (``FixedLagSmoother(bridge_posture=True)``; a first version that used
  it in the fits only scored 0.116 / 0.099 and 0.090 / 0.081 on the pendulum's IAG / IA
  against 0.072 / 0.053 and 0.066 / 0.061).

On a linear-Gaussian model (no bounds reached, no regimes) both kinds of answer are the
Kalman filter's: the smoother's newest sample is the filtered estimate, and the bridge
restarted from it is the Kalman filter itself (tested).

Why: the split of the newest sample is poorly pinned down by the past alone, and under one
Q the C-EKF's split drifts; the fixed-lag solve, with the whole last 30 s in view and
started from several splits, is the best zero-delay answer measured (README, "How late
must an answer be?"), and re-anchoring the C-EKF to it often keeps the drift short.
Measured (I2A, 50 s at 50 Hz, phi1; experiment script, before this class, which runs the
same code): training seeds 1000-1003, reaching / sinusoidal motion, re-anchored every 1 s
0.094 / 0.053, every 0.5 s 0.089 / 0.043, every 0.2 s 0.087 / 0.042 (five times as many fits
as every 1 s); on the evaluation seeds 0-9 every 1 s 0.112 / 0.158, every 0.5 s 0.099 /
0.134, every 0.25 s (``every_s=0.25``: twice as many fits as 0.5 s, 1.5-1.9 times the
computing in that experiment) 0.099 / 0.120 (``rbpf``
0.117 / 0.471: on sinusoidal motion the filters lock onto a wrong split).  Cheap solves
between the full ones (the warm start only, 3 iterations and the refinement, every 0.1 or
0.2 s) were worse on sinusoidal motion (0.075 / 0.074 against 0.053 with none, training
seeds): not kept; nor restarting the bridge from the solve's mixture covariance (the
spread of its minima included, tempered weights) instead of the best minimum's: 0.0875 /
0.0428 against 0.0888 / 0.0427 (training seeds 1000-1003).
Where the misses were before velocity reversion (README, "Online"): mostly at the fits' own newest samples
(mean |phi1 error| 0.103 rad there, 0.146 rad 13-24 samples later, 0.129 rad over all
samples on sinusoidal motion), at
the upper arm's turns, where the data so far favour a split that keeps the upper arm moving;
tempered mean weights, extra starts with the upper arm held or turned over the last 1-2 s,
minima kept apart by their newest sample, a human posture prior and a constant-jerk fit did
not move that (measured, not kept; from the true split's start the fits mostly end in a
minimum of higher J).  A motion model whose accelerations oppose the velocity did: the
velocity-reverting transition below.

The reported covariances -- the solve's mixture, or the C-EKF's -- are scaled by the sd
factors the regime model carries for ``refit-filter`` (``calibrated_sd``; fitted on
training seeds, :mod:`limbkin.experiments.sd_calibration`): the bridging C-EKF's own
covariance is overconfident about the split (raw, +-1 sd held phi1 50 % / 53 % of the time
on reaching / sinusoidal evaluation runs, 43-71 % per run on the training runs).

On the velocity-reverting transition (``--transition human-reverting``, README "Velocity
reversion"; ``limbkin reproduce --table 5 --methods refit-filter+human-reverting``, same
runs): phi1 / phi2 0.080 / 0.057 on reaching, 0.081 / 0.059 on sinusoidal motion and 0.104 /
0.087 on the protocol, +-1 sd / +-2 sd holding phi1 63 / 87 %, 70 / 95 % and 40 / 64 % of the
time (its own sd factors) -- the turns that the constant-acceleration transition kept the
upper arm moving past are where reversion helps.

With the defaults (``limbkin reproduce --table 5 --methods refit-filter+human``, I2A, 10 runs
of 50 s, evaluation seeds 0-9): phi1 / phi2 0.099 / 0.071 on reaching, 0.134 / 0.100 on
sinusoidal motion and 0.106 / 0.090 on the paper's protocol (``rbpf`` 0.117 / 0.083, 0.471 /
0.326 and 0.084 / 0.071), +-1 sd / +-2 sd holding phi1 62 / 84 %, 65 / 88 % and 44 / 67 % of the
time.  On the RepoIMU pendulum with the posture prior (``limbkin pendulum``): IAG 0.072 /
0.053, IA 0.066 / 0.061 (C-ERPF 0.223 / 0.099 and 0.211 / 0.090 in the same run).

``refit-rbpf`` (:class:`RefitRBPF`) keeps the solves and replaces the bridging C-EKF's
answers by an RBPF's, which the solves re-anchor only where their split disagrees with it:
on reaching-like motion the RBPF's regimes keep the split still through holds, and on slow
continuous motion the solves pull it out of the wrong splits it settles into (class doc).
``refit-pool`` (:class:`RefitPool`) reports the equal-weight pool of the two answers, both
computed by one run of refit-rbpf: the only online method measured within every figure of
the goal on both reaching and sinusoidal motion (README, "Online"; evaluation seeds 0-9,
``human-reverting``: phi1 0.068 / 0.079, bands 64 / 91 % and 68 / 93 %).

Cost: the fixed-lag smoother's solve 1 / ``every_s`` times a second, plus one C-EKF step per
sample: 1.9 times ``lag-smoother``'s computing per second of data (``limbkin bench``, one
run); the sample that runs a solve takes the solve's time before its answer (README,
"Speed").  Memory: one window.  Deterministic (no random numbers).
"""
from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..model.limb import LimbModel
from .base import OnlineFilter
from .fixedlag import FixedLagSmoother
from .gaussian import mixture_moments, pool_moments, scale_cov, split_distance
from .rbpf import RBPF, _sd_scale
from .results import Estimate

#: seconds between the solves that re-anchor the filter (module doc)
EVERY_S = 0.5
#: refit-rbpf: its RBPF's particles, and the squared distance of the two angles beyond
#: which a solve re-anchors the RBPF (:class:`RefitRBPF`)
RBPF_PARTICLES = 512
GATE = 2.0


class RefitFilter(OnlineFilter):
    """Online filter (module doc): ``step`` answers each sample at once.

    ``solver``: the settings of the fixed-lag solve it runs, with
    :class:`~limbkin.estimators.fixedlag.FixedLagSmoother`'s defaults (``window_s``,
    ``split_starts``, ``iterations``, ``warm_iterations``, ``merge_tol``, ``hold_start``,
    ``band_temperature``, ``regime_rounds``, ``regime_iterations``); its lag is 0 and its
    bridge takes the posture prior, by construction.
    """

    method = "refit-filter"

    def __init__(self, model: LimbModel, *, every_s: float = EVERY_S, x0=None,
                 calibrated_sd: bool = True, **solver):
        super().__init__(model, x0)
        fixed = sorted(set(solver) & {"lag_s", "bridge_posture"})
        if fixed:
            raise InputError(f"refit-filter: '{fixed[0]}' is not a setting of the refit filter "
                             f"(its solve has no lag and its bridge always takes the posture prior)")
        # the solver: the fixed-lag smoother with no lag, whose answers are not used (its
        # own sd factors neither: the refit filter's are applied to every answer)
        self._core = FixedLagSmoother(model, lag_s=0.0, every_s=every_s, x0=x0,
                                      calibrated_sd=False, bridge_posture=True, **solver)
        self.sd_scale = _sd_scale(model, self.method) if calibrated_sd else None
        self._minor = 0.0
        self.n_solves = 0             # diagnostic: solves so far

    @property
    def every_s(self) -> float:
        return self._core.every_s

    @property
    def window_s(self) -> float:
        return self._core.window_s

    @property
    def n_hold_fallbacks(self) -> int:
        return self._core.n_hold_fallbacks

    def _solve(self):
        """The fixed-lag solve, due at the sample just received: the mixture of its minima
        read at its newest sample (mean (6,), cov (6, 6), minor-mode mass); the bridge is
        restarted from its best minimum there."""
        core = self._core
        a, k, w, band_w, means, covs = core._fit()
        mean, cov, minor = mixture_moments(w, means[:, -1:], covs[:, -1:], None, band_w)
        core._settle(a, k + 1)
        self.n_solves += 1
        return mean[0], cov[0], float(minor[0])

    def _initialise(self, z, time) -> Estimate:
        return self._answer(z, time)

    def _advance(self, z, dt, time) -> Estimate:
        return self._answer(z, time)

    def _refit_answer(self, z, time):
        """The sample through the solver: (the bridge's Estimate, whether a solve ran, the
        refit filter's raw answer: mean, cov, minor) -- the solve's where one was due, else
        the bridging C-EKF's with the last solve's minor-mode mass."""
        est, due = self._core._receive(z, time)
        if due:
            mean, cov, self._minor = self._solve()
        else:
            mean, cov = est.mean, est.cov
        return est, due, (mean, cov, self._minor)

    def _answer(self, z, time) -> Estimate:
        est, _, (mean, cov, minor) = self._refit_answer(z, time)
        return Estimate(float(time), mean, scale_cov(cov, self.sd_scale), loglik=est.loglik,
                        n_missing=est.n_missing, minor_mode=minor)


class RefitRBPF(RefitFilter):
    """``refit-rbpf``: the refit filter's solves gating an RBPF (online, each sample at once).

    An RBPF (:class:`~limbkin.estimators.rbpf.RBPF`, ``n_particles`` regime-sampling
    particles, each a C-EKF) runs on every sample and gives the answer; every ``every_s``
    seconds the refit filter's solve (the fixed-lag smoother's multi-start fit of the last
    ``window_s`` seconds, :class:`RefitFilter`) runs too, and where its newest sample's
    split disagrees with the RBPF's -- the squared distance of the two angles
    (:func:`split_distance`, under the sum of both raw covariances) above ``gate`` -- the
    RBPF is re-anchored to the solve (every particle's EKF set to the solve's mixture mean
    and covariance, equal weights, regimes kept; :meth:`RBPF.reanchor`) and that sample is
    answered by the solve.  The solve's own bridging C-EKF still runs: it is the next
    solve's warm start.

    Why: the RBPF's regimes keep the split still while the upper arm holds (reaching-like
    motion: ``rbpf`` beats ``refit-filter``), but it settles into wrong splits on slow
    continuous motion (sinusoidal), which the solves' search over splits finds and corrects.
    Measured on training seeds 1000-1007 (50 s, I2A, phi1 reaching / sinusoidal, raw runs;
    README, "Online"): ``refit-filter`` 0.068 / 0.032, ``rbpf`` 0.052 / 0.108, an RBPF
    re-anchored at every solve (256 particles) 0.062 / 0.038, gate 9 (512) 0.047 / 0.049,
    gate 2 (512) 0.052 / 0.042 -- so gate 2 and 512 particles by default.

    The reported covariance (the RBPF's mixture, or the solve's at a re-anchoring sample) is
    scaled by the regime model's factors for ``refit-rbpf`` (``calibrated_sd``;
    :mod:`limbkin.experiments.sd_calibration`).  ``regime_probs``, ``ess`` and
    ``resampled`` are the RBPF's; ``minor_mode`` the RBPF's, or the solve's at a
    re-anchoring sample; ``loglik`` the RBPF's predictive likelihood.  ``n_resets`` counts
    the re-anchorings.  Random numbers: the RBPF's (``seed``); same seed, same answers.
    """

    method = "refit-rbpf"

    def __init__(self, model: LimbModel, n_particles: int = RBPF_PARTICLES, *, seed: int = 0,
                 every_s: float = EVERY_S, x0=None, calibrated_sd: bool = True,
                 gate: float = GATE, ess_threshold: float = 0.5, backend: str = "numba", **solver):
        super().__init__(model, every_s=every_s, x0=x0, calibrated_sd=calibrated_sd, **solver)
        if not gate >= 0.0:
            raise InputError(f"refit-rbpf: gate expected a squared distance >= 0, got {gate}")
        self.gate = float(gate)
        self._rbpf = RBPF(model, n_particles, seed=seed, x0=x0, ess_threshold=ess_threshold,
                          backend=backend, calibrated_sd=False)
        self.n_resets = 0             # diagnostic: re-anchorings so far

    @property
    def n_particles(self) -> int:
        return self._rbpf.N

    def _both(self, z, time):
        """One sample through both filters: (the RBPF's Estimate, the RBPF side's answer
        (mean, cov, minor) -- the solve's where it re-anchored --, the solves' side (mean,
        cov, minor, loglik): refit-filter's answer, :meth:`RefitFilter._refit_answer`).
        The solver and the RBPF share no state or random numbers, so their order does not
        matter."""
        eb, due, fside = self._refit_answer(z, time)
        er = self._rbpf.step(z, time)
        rside = (er.mean, er.cov, er.minor_mode)
        if due and split_distance(er.mean, er.cov, fside[0], fside[1]) > self.gate:
            self._rbpf.reanchor(fside[0], fside[1])
            rside = fside
            self.n_resets += 1
        return er, rside, fside + (eb.loglik,)

    def _answer(self, z, time) -> Estimate:
        er, (mean, cov, minor), _ = self._both(z, time)
        return Estimate(float(time), mean, scale_cov(cov, self.sd_scale), ess=er.ess,
                        resampled=er.resampled, loglik=er.loglik, n_missing=er.n_missing,
                        collapsed=er.collapsed, regime_probs=er.regime_probs, minor_mode=minor)


class RefitPool(RefitRBPF):
    """``refit-pool``: the equal-weight pool of ``refit-filter``'s and ``refit-rbpf``'s
    answers (online, each sample at once).

    One run of :class:`RefitRBPF` already computes both answers at every sample: its
    RBPF's (re-anchored by the solves where they disagree, the ``refit-rbpf`` answer) and
    the solves' side (the last solve's bridging C-EKF between solves, the solve at its own
    sample: the ``refit-filter`` answer, bit for bit, since the RBPF never feeds back into
    the solves).  ``refit-pool`` reports their pool (:func:`pool_moments`): the mean of the
    two, and a covariance that adds the spread between them -- where the two disagree (the
    RBPF settled into a split the solves do not share, or the bridge drifted through a
    hold) the band widens by as much as they disagree.

    Why: ``refit-rbpf`` is the better of the two on reaching-like motion and
    ``refit-filter`` on slow continuous motion, and each one's misses of its bands come in
    episodes the other does not share; no sd factor per component put one method's bands
    inside 60-80 / 90-98 % on both (README, "Online").  Measured before this class on the
    training seeds (1000-1011, 50 s, I2A, ``human-reverting``; the two methods' raw runs,
    pooled per component, experiment script): with one factor per component fitted over
    both motions, phi1 / phi2 0.056 / 0.041 (refit-rbpf 0.052, refit-filter 0.068) on
    reaching and 0.034 / 0.027 (0.041, 0.032) on sinusoidal motion on seeds 1000-1007,
    the bands of every component 0.64-0.73 / 0.93-0.96 on both motions (seeds 1000-1011);
    weight 0.3 on the RBPF's answer gave phi1 0.060 / 0.032 (reaching / sinusoidal, seeds
    1000-1007) and 0.7 gave 0.053 / 0.037, one motion's angles traded against the other's:
    equal weights kept.

    The pool's covariance (raw, both answers unscaled) is scaled by the regime model's
    factors for ``refit-pool``.  ``loglik``: the pool's predictive likelihood,
    log((p_rbpf + p_bridge) / 2) of the two filters' predictive densities of the sample.
    ``regime_probs``, ``ess``, ``resampled``, ``collapsed``: the RBPF's.  Cost: refit-rbpf's
    (the pooling is a few 6 x 6 operations per sample).
    """

    method = "refit-pool"

    def _answer(self, z, time) -> Estimate:
        er, (mr, cr, minor_r), (mf, cf, minor_f, llf) = self._both(z, time)
        mean, cov, minor = pool_moments(mr, cr, minor_r, mf, cf, minor_f)
        loglik = float(np.logaddexp(er.loglik, llf) - np.log(2.0))
        return Estimate(float(time), mean, scale_cov(cov, self.sd_scale), ess=er.ess,
                        resampled=er.resampled, loglik=loglik, n_missing=er.n_missing,
                        collapsed=er.collapsed, regime_probs=er.regime_probs, minor_mode=minor)
