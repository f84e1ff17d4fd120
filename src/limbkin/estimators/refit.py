"""Refit filter: every sample answered at once, by a C-EKF re-anchored by frequent MAP fits.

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

Cost: the fixed-lag smoother's solve 1 / ``every_s`` times a second, plus one C-EKF step per
sample: 1.9 times ``lag-smoother``'s computing per second of data (``limbkin bench``, one
run); the sample that runs a solve takes the solve's time before its answer (README,
"Speed").  Memory: one window.  Deterministic (no random numbers).
"""
from __future__ import annotations

from ..errors import InputError
from ..model.limb import LimbModel
from .base import OnlineFilter
from .fixedlag import FixedLagSmoother
from .rbpf import _sd_scale, mixture_moments, scale_cov
from .results import Estimate

#: seconds between the solves that re-anchor the filter (module doc)
EVERY_S = 0.5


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

    def _initialise(self, z, time) -> Estimate:
        return self._answer(z, time)

    def _advance(self, z, dt, time) -> Estimate:
        return self._answer(z, time)

    def _answer(self, z, time) -> Estimate:
        core = self._core
        est, due = core._receive(z, time)
        if due:
            a, k, w, band_w, means, covs = core._fit()
            mean, cov, minor = mixture_moments(w, means[:, -1:], covs[:, -1:], None, band_w)
            core._settle(a, k + 1)
            mean, cov, self._minor = mean[0], cov[0], float(minor[0])
            self.n_solves += 1
        else:
            mean, cov = est.mean, est.cov
        return Estimate(float(time), mean, scale_cov(cov, self.sd_scale), loglik=est.loglik,
                        n_missing=est.n_missing, minor_mode=self._minor)

