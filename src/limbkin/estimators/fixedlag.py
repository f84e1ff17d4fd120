"""Fixed-lag MAP smoother: every sample's answer ``lag`` seconds late, computed as data arrive.

Why (README, "How late must an answer be?"): on I2A the upper-arm/elbow split of the
newest sample is poorly pinned down by the past alone, and each second of future pins it
down better.  Measured with this class (I2A, 10 runs of 50 s per motion, phi1 on reaching /
sinusoidal motion): a fit's own newest sample (zero delay) 0.092 / 0.102; ``lag_s = 0``
(each sample answered by the next fit, 0-1 s late) 0.072 / 0.072; ``lag_s = 1`` 0.050 /
0.049; ``lag_s = 2`` (the default) 0.041 / 0.043; the offline ``map-smoother`` 0.036 /
0.040 (both with the regime refinement of step 5).  A monitoring platform can usually
wait a second or two; this method is for that case.  A sample is answered by the first
solve at least ``lag_s`` after it, so its delay lies in [lag_s, lag_s + every_s].

Every ``every_s`` seconds, at sample k (time t_k):

1. the window is the samples of the last ``window_s`` seconds, [a, k];
2. the prior on x_a is the previous solve's smoothed mean and covariance at a (for the
   first window: N(x0 projected into C, Q) when x0 is given, else the C-EKF's first
   estimate -- :func:`~limbkin.estimators.rbpf.smoother_prior`);
3. the starts are the previous solve's trajectory over [a, k_prev] continued by a C-EKF
   over the new samples ("warm", fitted with ``warm_iterations``), and the neutral splits
   of that warm fit (:func:`~limbkin.estimators.smoothing.neutral_split_start`, one per
   ``split_starts`` angle, ``iterations``): the warm start follows the data cheaply, the
   neutral ones let the fit leave a wrong split (a warm start that settled in one keeps it
   for tens of seconds); they are built from the warm *fit*, not its start, because the
   bridging C-EKF can stray in fast movement and a neutral start keeps its forearm (on the
   stop-and-go protocol, seed 3: phi1 0.61 from the start, 0.09 from the fit).
   **Hold fallback**: when the warm fit's J per sample is more than ``HOLD_FALLBACK`` (5)
   times the last solve's, the bridge has diverged; then the previous trajectory with its
   last state held still over the new samples (rates zero) is fitted too
   (``warm_iterations``), and the neutral splits start from the better of the two fits.
   Measured case (reaching, seed 1000 at 10.7 s, the onset of a fast reach with the elbow
   flexed ~2 rad, upper-arm acceleration ~11 rad/s^2): the C-EKF left for phi2 past pi and
   alpha1 ~80 rad/s^2; the warm fit from it ended at J 3.4e9 and the neutral splits of that
   fit at 1.2e4-2.4e4 (584 one second earlier), and the fits stayed lost for about 25 s
   (phi1 0.54 over the run); from the hold start 3 iterations reach J 693 (the true
   trajectory's: 1269) and the run scores 0.034.  As a start at every solve instead of a
   fallback it changed nothing on average over the reaching and sinusoidal evaluation
   seeds and made one worse (reaching seed 2: 0.097 against 0.075), so it is used only
   when needed (``hold_start=False`` turns it off; ``n_hold_fallbacks`` counts; on the 30
   evaluation runs of the README it was taken in 14, moving the 10-run angle figures by
   at most 0.0012).  The C-EKF's divergence starts where a predicted elbow just past pi
   wraps to -pi and :meth:`LimbModel.project` clips it to the far bound 0; projecting on
   the circle instead, or clipping before wrapping, also rescues this run but was measured
   to make the C-EKF and RBPF much worse (README), so the fallback lives here;
4. the Levenberg-Marquardt IEKS (:func:`~limbkin.estimators.smoothing.ieks`) fits each under
   one Q (the regimes' moment-matched mixture, as ``map-smoother``); the distinct minima
   are weighted by exp(-J) (:func:`~limbkin.estimators.mapsmoother.distinct_minima`,
   :func:`~limbkin.estimators.mapsmoother.minima_weights`);
5. **regime refinement** (``regime_rounds``, default 1; needs the model's regimes): the
   hold / slow / moving posterior of each step along the best minimum
   (:meth:`~limbkin.model.regimes.Regimes.posteriors`, the regime chain's forward-backward
   pass on its angular-acceleration increments) gives each step its own Q, sum_k
   P(r_t = k | X) q_k (:meth:`~limbkin.model.regimes.Regimes.posterior_q`), and every
   distinct minimum is refitted under it (``regime_iterations``, 5) -- one round of an EM
   for the switching model, with the MAP trajectory in place of the state's posterior.
   Why: one moment-matched Q lets the split drift while the upper arm holds still (its
   Q allows the acceleration of a movement at every step) and holds a fast movement back;
   with each step's own Q a hold keeps the split the movement before it set.  Measured
   with ``lag_s = 0`` (phi1, 10 runs of 50 s each, reaching / sinusoidal): on the
   training seeds 1000-1009 each fit's newest sample 0.0755 -> 0.0683 / 0.0593 -> 0.0551
   and the answers 0.0585 -> 0.0513 / 0.0412 -> 0.0411; on the evaluation seeds 0-9
   0.103 -> 0.092 / 0.107 -> 0.102 and 0.082 -> 0.072 / 0.076 -> 0.072 (README for the
   default lag).  Two or three rounds or 10 iterations moved the newest samples by at most
   0.003 on reaching and 0.001 on sinusoidal motion, the posterior's harmonic
   combination (sum_k P_k / q_k)^-1 was worse (evaluation seeds, newest samples: 0.089-0.091
   / 0.102-0.103 and 0.093 / 0.111 against 0.092 / 0.102); one round of 5 kept.  With the regimes' posterior
   computed from the *true* trajectory instead (an oracle, causal: forward pass only) the
   newest samples would score 0.061 / 0.096: what is left is the regime inference.  The
   search itself (step 4) stays under one Q, as measured (for ``map-smoother``, neutral
   splits started under the RBPF's regime paths instead were much worse, README);
6. the samples with t <= t_k - lag not yet answered are answered from that mixture: the
   mean (weights exp(-J)), ``minor_mode``, and a covariance -- Laplace covariances plus the
   spread of the minima about that mean -- with the *tempered* weights
   exp(-J / ``band_temperature``) (default ``BAND_TEMPERATURE`` = 10; J after step 5), scaled by the sd
   factors the regime model carries for ``lag-smoother`` (``calibrated_sd``).  Why
   tempered: J is the cost under one moment-matched Q, an approximate model of movement,
   and its differences between two splits are overconfident -- with exp(-J) a second
   minimum 5 units of J worse gets 0.7 % of the mass, and the bands miss the truth in the
   episodes where that minimum was the right one (reaching, 10 evaluation runs: +-2 sd
   held phi1 86 % of the time; tempered 89 %, the protocol's 60 % -> 70 %, sinusoidal
   unchanged at 96 %).  A power posterior (weights exp(-J / tau), as for misspecified
   models in generalised Bayesian inference) keeps such minima in the bands.  tau was chosen with
   the sd factors on the training seeds (1000-1003, reaching and sinusoidal motion), as
   the value whose calibrated bands deviate least from 68 % / 95 % over all six
   components and both motions (tau 1 / 3 / 10 / 30 / 100: 0.0354 / 0.0333 / 0.0327 /
   0.0343 / 0.0477, sum of squared deviations); the means are the same for any tau.
   The factors themselves were then refitted on twelve training seeds (1000-1011, the
   regimes' own; :mod:`limbkin.experiments.sd_calibration`), tau kept: reaching's +-2 sd
   band held phi1 89 % -> 90 % of the time, sinusoidal 96 % -> 97 % (2 s late); and
   refitted again with step 5 (same seeds, tau kept): 93 % and 97 %.

The online :class:`~limbkin.estimators.refit.RefitFilter` (``refit-filter``) runs the same
solves (``_receive``, ``_fit``, ``_settle``) every 0.5 s and answers every sample at once:
a solve's newest sample, and the bridging C-EKF between solves -- which then, with
``bridge_posture=True``, also takes a model's posture prior as a second update per sample
(off here: ``lag-smoother``'s pendulum figures were measured without it, and its bridge
only gives the fits their warm start).

At the end of a recording (:meth:`FixedLagSmoother.flush`) one last solve answers the
rest, with less than ``lag`` of future.  Each answer is final when given (no revision).
``loglik`` is the bridging C-EKF's log predictive density of the sample.  Memory is
bounded: the window, plus the samples waiting for their answer.  Deterministic (no random
numbers).  Cost: about (1 + len(split_starts)) IEKS fits per ``every_s``, each over a window
of up to ``window_s`` seconds (one more where the hold fallback is needed), and step 5's
refits: 0.15-0.16 s of computing per second of data once the window has filled
(``limbkin bench``; 0.11-0.13 s without step 5).

Settings measured, not adopted (before step 5; ``lag_s = 0``, phi1 over the answers / at each
fit's newest sample, reaching and sinusoidal motion, 10 runs each): map-smoother's four split starts
(0, 0.4, 0.8, 1.2) instead of two gave 0.0577 / 0.0752 against 0.0585 / 0.0755 on reaching
training seeds 1000-1009 and the same on sinusoidal ones (0.0413 / 0.0594), for 5 fits a
second instead of 3; six starts or 25 iterations no better.  A 60 s window: 0.0813 against
0.0823 on the evaluation seeds.  (On the evaluation seeds 0-9 the four starts gave reaching
0.0757 / 0.0981 against 0.0823 / 0.1031 -- a larger gain there than on the training
seeds, where the choice was made.)
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..errors import InputError
from ..model import kinematics as kin
from ..model.limb import LimbModel
from .gaussian import kalman_update, mixture_moments
from .kalman import CEKF
from .mapsmoother import (REGIME_ITERATIONS, REGIME_ROUNDS, distinct_minima, minima_weights,
                          refine_under_regimes, regime_settings)
from .rbpf import _sd_scale
from .results import Estimate, FilterResult
from .smoothing import ieks, neutral_split_start, smoother_prior

#: the default delay: a sample is answered by the first solve at least this many seconds after it
LAG_S = 2.0
#: the warm fit has failed when its J per sample exceeds this many times the last solve's
HOLD_FALLBACK = 5.0
#: the minima's weights for the bands: exp(-J / BAND_TEMPERATURE) (module doc, step 6)
BAND_TEMPERATURE = 10.0


class FixedLagSmoother:
    """Streaming fixed-lag MAP smoother (module doc): :meth:`push` samples, receive the
    answers that became final; :meth:`flush` at the end; :meth:`smooth` for a recording."""

    method = "lag-smoother"

    def __init__(self, model: LimbModel, *, lag_s: float = LAG_S, every_s: float = 1.0,
                 window_s: float = 30.0, x0=None, split_starts=(0.0, 0.8), iterations: int = 15,
                 warm_iterations: int = 3, merge_tol: float = 0.02, calibrated_sd: bool = True,
                 hold_start: bool = True, band_temperature: float = BAND_TEMPERATURE,
                 regime_rounds: int = REGIME_ROUNDS, regime_iterations: int = REGIME_ITERATIONS,
                 bridge_posture: bool = False):
        if not (np.isfinite(lag_s) and lag_s >= 0):
            raise InputError(f"lag: expected a number of seconds >= 0, got {lag_s}")
        for name, v in (("every", every_s), ("window", window_s)):
            if not (np.isfinite(v) and v > 0):
                raise InputError(f"{name}: expected a positive number of seconds, got {v}")
        if window_s < lag_s + 2.0 * every_s:
            raise InputError(f"window: expected at least lag + 2 x every = {lag_s + 2 * every_s} s "
                             f"(a sample must still be in the window when its answer is due), "
                             f"got {window_s}")
        if int(iterations) < 1 or int(warm_iterations) < 1:
            raise InputError("iterations: expected at least 1")
        if not (np.isfinite(band_temperature) and band_temperature >= 1.0):
            raise InputError(f"band_temperature: expected a number >= 1, got {band_temperature}")
        self.model = model
        self.single = replace(model, regimes=None)   # q is the regimes' mixture
        self.lag_s, self.every_s, self.window_s = float(lag_s), float(every_s), float(window_s)
        self.x0 = None if x0 is None else np.asarray(x0, float).reshape(6)
        self.split_starts = tuple(float(c) for c in split_starts)
        self.iterations, self.warm_iterations = int(iterations), int(warm_iterations)
        self.merge_tol = float(merge_tol)
        self.hold_start = bool(hold_start)
        self.band_temperature = float(band_temperature)
        self.regime_rounds, self.regime_iterations = regime_settings(model, regime_rounds,
                                                                     regime_iterations)   # step 5
        self.sd_scale = _sd_scale(model, self.method) if calibrated_sd else None
        self._ekf = CEKF(self.single, x0=self.x0)
        # the posture prior as a second update of the bridging C-EKF (refit-filter's; off for
        # lag-smoother, whose figures were measured without it): (H, mu, sd^2) or None
        self._bridge_posture = (model.posture.update_rows()
                                if bridge_posture and model.posture is not None else None)
        self._t, self._z, self._ext, self._ll = [], [], [], []   # buffered from index _base
        self._base = 0            # global index of the first buffered sample
        self._done = 0            # global index of the first sample not yet answered
        self._prior = None        # (m0, P0) of the first window
        self._sol = None          # the last solve's best minimum: (a, X (n, 6), P (n, 6, 6), J / n)
        self._last_solve = None   # time of the last solve
        self.n_hold_fallbacks = 0      # solves that needed the hold start (diagnostic)

    # ---- streaming ----------------------------------------------------------------
    def push(self, z, time: float) -> list[Estimate]:
        """Add one sample; returns the answers that became final (oldest first)."""
        _, due = self._receive(z, time)
        return self._solve(final=False) if due else []

    def _receive(self, z, time: float):
        """Buffer one sample and step the bridging C-EKF over it; returns the C-EKF's
        estimate and whether a solve is due (``every_s`` since the last).  With
        ``bridge_posture`` the posture prior's pseudo-observations phi = mu (variances
        sd^2, residuals wrapped) follow the data as a second update, as in the RBPF --
        except where a solve is due, which replaces the bridge's state at once, and
        after the first window's prior is taken (the fits add the prior themselves)."""
        est = self._ekf.step(z, time)     # validates z and the time order
        if self._prior is None:
            self._prior = smoother_prior(self.single, self.x0, est.mean, est.cov)
            self._last_solve = float(time)
        due = float(time) - self._last_solve >= self.every_s - 1e-9
        if self._bridge_posture is not None and not due:
            H, mu, var = self._bridge_posture
            e = self._ekf
            ang = list(kin.ANGLE_INDICES)
            x, P, _ = kalman_update(e.x, e.P, e.x[ang] + kin.wrap_angle(mu - e.x[ang]), e.x[ang], H, var)
            e.x, e.P = self.single.project(kin.wrap_state(x)), P
            est = replace(est, mean=e.x.copy(), cov=e.P.copy())
        self._t.append(float(time))
        self._z.append(np.asarray(z, float).reshape(-1))
        self._ext.append(est.mean)
        self._ll.append(est.loglik)
        return est, due

    def flush(self) -> list[Estimate]:
        """Answer every sample still waiting (a last solve at the newest sample)."""
        if not self._t or self._done >= self._base + len(self._t):
            return []
        return self._solve(final=True)

    def smooth(self, time, Z, progress=None) -> FilterResult:
        """Run over a whole recording as if it streamed in; the result holds each
        sample's answer as it was given (``lag_s`` late, the last ones at the end)."""
        time, Z = np.asarray(time, float), np.asarray(Z, float)
        if Z.ndim != 2 or Z.shape[0] != time.shape[0]:
            raise InputError("observations must be a (T, m) array with one row per time stamp")
        out = []
        rows = range(len(time))
        for k in (progress(rows) if progress is not None else rows):
            out += self.push(Z[k], time[k])
        out += self.flush()
        return FilterResult.from_estimates(self.method, out)

    # ---- one solve ----------------------------------------------------------------
    def _solve(self, final: bool) -> list[Estimate]:
        a, k, w, band_w, means, covs = self._fit()
        t = self._t
        due = k + 1 if final else self._base + int(np.searchsorted(t, t[-1] - self.lag_s, "right"))
        out = self._answers(a, due, w, band_w, means, covs)
        self._settle(a, due)
        return out

    def _fit(self):
        """Steps 1-5 of the module doc over the window ending at the newest sample k;
        returns (a, k, weights, band weights, means (M, n, 6), covs (M, n, 6, 6)) of the
        distinct minima over the window [a, k], and makes the best one the next solve's
        start and the bridging C-EKF's state."""
        md = self.single
        t = np.array(self._t)
        k = self._base + len(t) - 1
        a = self._base + int(np.searchsorted(t, t[-1] - self.window_s, "left"))
        a = min(a, self._done)            # keep every waiting sample in the window
        if a == 0:
            m0, P0 = self._prior
        else:
            sa, SX, SP, _ = self._sol     # a >= sa: window starts never move back
            m0, P0 = SX[a - sa].copy(), SP[a - sa].copy()
        # warm start: the last solution where it reaches, the bridging C-EKF after it
        warm = kin.unwrap_state(self._ext[a - self._base:])
        tt = t[a - self._base:]
        ZZ = np.array(self._z[a - self._base:])
        F = md.F_steps(tt)
        sols = [ieks(md, tt, ZZ, warm, m0, P0,
                     self.warm_iterations if self._sol is not None else self.iterations, F=F)]
        if (self._sol is not None and self.hold_start
                and not sols[0][2] / len(tt) <= HOLD_FALLBACK * self._sol[3]):
            # the bridge went astray: the previous solution with its last state held still
            # over the new samples instead
            sa, SX = self._sol[:2]
            n_old = sa + len(SX) - a
            hold = warm.copy()
            hold[n_old:] = warm[n_old - 1]
            hold[n_old:, list(kin.RATE_INDICES)] = 0.0
            sols.append(ieks(md, tt, ZZ, hold, m0, P0, self.warm_iterations, F=F))
            self.n_hold_fallbacks += 1
        # neutral splits of the best warm *fit*: its new second already follows the data
        # (the bridging C-EKF can stray in fast movement, and a neutral start keeps its forearm)
        fit = min(sols, key=lambda s: s[2])[0]
        sols += [ieks(md, tt, ZZ, neutral_split_start(md, fit, c), m0, P0, self.iterations, F=F)
                 for c in self.split_starts]
        J, means, covs = distinct_minima(sols, self.merge_tol)
        j_mixture = J[0] / len(tt)       # the hold fallback compares costs under one Q
        # each step's own Q (module doc, step 5)
        J, means, covs = refine_under_regimes(md, self.model.regimes, tt, ZZ, (J, means, covs),
                                              m0, P0, F, self.regime_rounds,
                                              self.regime_iterations, self.merge_tol)
        w, band_w = minima_weights(J), minima_weights(J, self.band_temperature)
        best = kin.wrap_state(means[0])      # the lowest-J minimum
        self._sol = (a, best, covs[0], j_mixture)
        self._last_solve = float(t[-1])
        # the bridging C-EKF continues from the new solution's end
        self._ekf.x, self._ekf.P = best[-1].copy(), covs[0][-1].copy()
        for j in range(a, k + 1):          # the solution replaces the bridge's states
            self._ext[j - self._base] = best[j - a]
        return a, k, w, band_w, means, covs

    def _settle(self, a: int, due: int) -> None:
        """The samples before ``due`` are answered; drop what no later window or answer
        needs (the window of the solve just made starts at ``a``)."""
        self._done = max(self._done, due)
        keep = min(a, self._done)
        cut = keep - self._base
        if cut > 0:
            del self._t[:cut], self._z[:cut], self._ext[:cut], self._ll[:cut]
            self._base = keep

    def _answers(self, a, due, w, band_w, means, covs) -> list[Estimate]:
        """Estimates for the waiting samples [_done, due) from the minima of the window
        starting at ``a`` (the mixture's moments, as map-smoother's)."""
        sel = slice(self._done - a, due - a)
        mean, cov, minor = mixture_moments(w, means[:, sel], covs[:, sel], self.sd_scale, band_w)
        b = self._base
        return [Estimate(self._t[j - b], mean[i], cov[i], loglik=float(self._ll[j - b]),
                         n_missing=int(np.sum(~np.isfinite(self._z[j - b]))), minor_mode=minor[i])
                for i, j in enumerate(range(self._done, due))]
