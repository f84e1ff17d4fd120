"""Fixed-lag MAP smoother: every sample's answer ``lag`` seconds late, computed as data arrive.

Why: on distal-only layouts the upper-arm/elbow split of the newest sample is poorly
pinned down by the past alone, and each second of future pins it down better; a monitoring
platform can usually wait a second or two.  A sample is answered by the first solve at
least ``lag_s`` after it, so its delay lies in [lag_s, lag_s + every_s].

The solve (:class:`FixedLagSolver`), every ``every_s`` seconds at the newest sample k:

1. the window is the samples of the last ``fit_window_s`` seconds, [a, k];
2. the prior on x_a is the previous solve's smoothed mean and covariance at a (for the
   first window :func:`~limbkin.estimators.smoothing.smoother_prior`);
3. the starts are the previous solve's trajectory continued by the bridging C-EKF over the
   new samples ("warm", ``warm_iterations``), and the neutral splits of that warm fit
   (:func:`~limbkin.estimators.smoothing.neutral_split_start`, one per ``split_starts``
   angle, ``iterations``); when the warm fit's cost per sample exceeds ``HOLD_FALLBACK``
   times the last solve's (the bridge diverged), the previous trajectory held still over
   the new samples is fitted too (``hold_start``); with ``split_every`` > 1 only every
   ``split_every``-th solve searches the neutral splits, and the solves between start
   instead from the last solve's other minima, each continued over the new samples
   (:func:`continued_minimum`, ``warm_iterations``) -- fewer passes, but a split that
   drifts in continuous motion is found again only at the next search;
4. the Levenberg-Marquardt IEKS (:func:`~limbkin.estimators.smoothing.ieks`) fits each
   start under one Q (the regimes' moment-matched mixture); the distinct minima are
   weighted by exp(-J) (:func:`~limbkin.estimators.mapsmoother.distinct_minima`);
5. regime refinement (``regime_rounds``): each step's own Q from the regimes' posterior
   along the best minimum, sum_k P(r_t = k | X) q_k, and every minimum refitted under it
   (:func:`~limbkin.estimators.mapsmoother.refine_under_regimes`);
6. the waiting samples are answered from that mixture: the mean with weights exp(-J), and
   the covariance -- Laplace covariances plus the spread of the minima -- with the tempered
   weights exp(-J / ``band_temperature``), a power posterior that keeps a second minimum
   in the bands when the cost under one approximate Q is overconfident; then the sd
   factors (:mod:`limbkin.calibration.sd_factors`).

At the end of a recording (:meth:`FixedLagSmoother.flush`) one last solve answers the rest.
Each answer is final when given.

**Sliced solves** (``fit_passes`` > 0): a solve's fits are a fixed sequence of RTS passes
(:func:`~limbkin.estimators.smoothing.ieks_steps`), so instead of running all of them at
the sample where the solve is due, the solver takes its window, prior and starts there and
runs ``fit_passes`` passes per sample from then on; the solution is applied when the last
pass is done (the bridging C-EKF restarted from it and stepped again over the samples
received since).  A solve still pending when the next one is due is finished first.  The
lag smoother's answers are then the same numbers, given up to one solve's passes later
(its delay in [lag_s, lag_s + every_s + the pending samples]); no sample waits for a
whole solve.  Why a count of passes and not a time budget: the answers must not depend on
the machine's speed.  ``loglik`` is the bridging C-EKF's log predictive density
of the sample.  Memory is bounded: the window plus the samples waiting.  Deterministic.
The online :class:`~limbkin.estimators.refit.RefitFilter` composes the same solver.

Evidence: docs/results/table5-reaching.md#lag-smoother; what was tried and not kept:
docs/negative-results.md.
"""
from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import NamedTuple

import numpy as np

from ..calibration.sd_factors import for_method as sd_factors_for
from ..errors import InputError
from ..model import kinematics as kin
from ..model.limb import LimbModel
from ..registry import register, settings_for
from .gaussian import kalman_update, mixture_moments
from .kalman import BACKENDS as KALMAN_BACKENDS
from .kalman import CEKF
from .mapsmoother import (REGIME_ITERATIONS, REGIME_ROUNDS, distinct_minima, minima_weights,
                          refine_steps, regime_settings)
from .results import Estimate, FilterResult
from .smoothing import ieks_steps, neutral_split_start, smoother_prior

#: the default delay: a sample is answered by the first solve at least this many seconds after it
LAG_S = 2.0
#: the warm fit has failed when its J per sample exceeds this many times the last solve's
HOLD_FALLBACK = 5.0
#: the minima's weights for the bands: exp(-J / BAND_TEMPERATURE) (module doc, step 6)
BAND_TEMPERATURE = 10.0


@dataclass(frozen=True)
class SolveSettings:
    """The fixed-lag solve's options (module doc, steps 1-5): a solve every ``every_s``
    seconds over the last ``fit_window_s`` seconds, the neutral ``split_starts``, the IEKS
    ``iterations`` (``warm_iterations`` from the warm start), ``merge_tol`` between distinct
    minima, the ``hold_start`` fallback, the bands' ``band_temperature``, the regime
    refinement's ``regime_rounds`` and ``regime_iterations``, ``fit_passes``: the RTS
    passes of a pending solve run per sample (module doc, "Sliced solves"; 0: each solve
    whole at the sample it is due), ``split_every``: the neutral splits are searched
    afresh at every ``split_every``-th solve, the solves between continue the last solve's
    other minima instead (module doc, step 3; 1: a fresh search at every solve), and
    ``bridge_backend``: the bridging C-EKF's steps, ``numba`` (compiled) or ``numpy`` (the
    reference; the two differ at round-off, which the fits carry on), and ``fit_tol``: a
    fit stops before its iterations once a step lowers its cost by less than ``fit_tol``
    (:func:`~limbkin.estimators.smoothing.ieks`; 0: every fit runs all its iterations)."""

    every_s: float = 1.0
    fit_window_s: float = 30.0
    split_starts: tuple = (0.0, 0.8)
    iterations: int = 15
    warm_iterations: int = 3
    merge_tol: float = 0.02
    hold_start: bool = True
    band_temperature: float = BAND_TEMPERATURE
    regime_rounds: int = REGIME_ROUNDS
    regime_iterations: int = REGIME_ITERATIONS
    fit_passes: int = 0
    split_every: int = 1
    bridge_backend: str = "numpy"
    fit_tol: float = 0.0


@dataclass(frozen=True)
class LagSettings(SolveSettings):
    """``lag-smoother``'s options: the solve's, the delay ``lag_s`` and the sd factors
    (``calibrated_sd``, or ``sd_factors`` given explicitly).  Its window is 15 s and its
    bridge compiled, where the refit filters keep 30 s and the NumPy reference: on the
    generalisation protocol's folds the two gave the same accuracy to within 0.003 rad on
    every I2A motion family, at half the computing (docs/results/lag-smoother-variants.md).
    Its fits stop early (``fit_tol`` = 0.1): on the same folds that changed phi1 by at most
    0.001 on every I2A family but the noisy protocol one, with a third fewer RTS passes on
    reaching motion (docs/results/fit-tol.md)."""

    fit_window_s: float = 15.0
    bridge_backend: str = "numba"
    fit_tol: float = 0.1
    lag_s: float = LAG_S
    calibrated_sd: bool = True
    sd_factors: tuple | None = None


def continued_minimum(model: LimbModel, X, start: int, a: int, fit):
    """A start for the window [a, ...] that continues a minimum ``X`` of the last solve
    (its window began at sample ``start`` <= a): X where it reaches, then ``fit``'s forearm
    (the warm fit over the new samples) with the upper arm held still at X's last phi1
    (:func:`~limbkin.estimators.smoothing.neutral_split_start`).  Why: a solve a second later
    sees the same minima a second longer, and a start inside each basin needs the few
    iterations of the warm start instead of a search from the neutral splits."""
    X = np.asarray(X, float)
    out = neutral_split_start(model, fit, float(X[-1, 0]))
    n_old = start + len(X) - a
    out[:n_old] = X[a - start:]
    return out


def solve_settings(settings) -> SolveSettings:
    """The :class:`SolveSettings` part of a settings object that extends it."""
    return SolveSettings(**{f.name: getattr(settings, f.name) for f in fields(SolveSettings)})


class BridgeStep(NamedTuple):
    """One sample through the solver: the bridging C-EKF's estimate, and whether a solve is
    due at this sample (``every_s`` since the last)."""

    estimate: Estimate
    solve_due: bool


class Solve(NamedTuple):
    """The distinct minima of one solve over the window [start, end] (global sample
    indices, end the newest): ``weights`` exp(-J), ``band_weights`` the tempered ones,
    ``means`` (M, n, 6) and ``covs`` (M, n, 6, 6), the lowest J first."""

    start: int
    end: int
    weights: np.ndarray
    band_weights: np.ndarray
    means: np.ndarray
    covs: np.ndarray

    def moments_at_newest(self):
        """The mixture's moments at the newest sample: (mean (6,), cov (6, 6), minor-mode
        mass), raw (no sd factors)."""
        mean, cov, minor = mixture_moments(self.weights, self.means[:, -1:], self.covs[:, -1:],
                                           None, self.band_weights)
        return mean[0], cov[0], float(minor[0])


class FixedLagSolver:
    """The streaming solve of the module doc (steps 1-5): :meth:`receive` a sample (it
    steps the bridging C-EKF and says whether a solve is due), :meth:`solve` when due, and
    :meth:`settle` once the samples up to some index are answered (what no later window or
    answer needs is dropped).  ``lag-smoother`` and the refit filters compose it.

    ``bridge_posture``: the model's posture prior as a second update of the bridging C-EKF
    at every sample but a solve's (the refit filters' answers between solves; off for
    ``lag-smoother``, whose bridge only gives the fits their warm start).
    """

    def __init__(self, model: LimbModel, settings: SolveSettings = SolveSettings(), *, x0=None,
                 bridge_posture: bool = False, min_window_s: float = 0.0):
        s = settings
        for name, v in (("every", s.every_s), ("fit window", s.fit_window_s)):
            if not (np.isfinite(v) and v > 0):
                raise InputError(f"{name}: expected a positive number of seconds, got {v}")
        if s.fit_window_s < min_window_s + 2.0 * s.every_s:
            raise InputError(f"fit window: expected at least lag + 2 x every = "
                             f"{min_window_s + 2 * s.every_s} s (a sample must still be in the "
                             f"window when its answer is due), got {s.fit_window_s}")
        if int(s.iterations) < 1 or int(s.warm_iterations) < 1:
            raise InputError("iterations: expected at least 1")
        if int(s.fit_passes) < 0 or int(s.fit_passes) != s.fit_passes:
            raise InputError(f"fit_passes: expected a whole number >= 0, got {s.fit_passes}")
        if int(s.split_every) < 1 or int(s.split_every) != s.split_every:
            raise InputError(f"split_every: expected a whole number >= 1, got {s.split_every}")
        if s.bridge_backend not in KALMAN_BACKENDS:
            raise InputError(f"bridge_backend: expected one of {', '.join(KALMAN_BACKENDS)}, "
                             f"got {s.bridge_backend!r}")
        if not (np.isfinite(s.fit_tol) and s.fit_tol >= 0):
            raise InputError(f"fit_tol: expected a number >= 0, got {s.fit_tol}")
        if not (np.isfinite(s.band_temperature) and s.band_temperature >= 1.0):
            raise InputError(f"band_temperature: expected a number >= 1, got {s.band_temperature}")
        self.model = model
        self.single = replace(model, regimes=None)   # q is the regimes' mixture
        self.every_s, self.window_s = float(s.every_s), float(s.fit_window_s)
        self.x0 = None if x0 is None else np.asarray(x0, float).reshape(6)
        self.split_starts = tuple(float(c) for c in s.split_starts)
        self.iterations, self.warm_iterations = int(s.iterations), int(s.warm_iterations)
        self.merge_tol = float(s.merge_tol)
        self.hold_start = bool(s.hold_start)
        self.band_temperature = float(s.band_temperature)
        self.fit_passes = int(s.fit_passes)
        self.split_every = int(s.split_every)
        self.regime_rounds, self.regime_iterations = regime_settings(model, s.regime_rounds,
                                                                     s.regime_iterations)   # step 5
        self.bridge_backend = s.bridge_backend
        self.fit_tol = float(s.fit_tol)
        self._ekf = CEKF(self.single, x0=self.x0, backend=self.bridge_backend)
        # the posture prior as a second update of the bridging C-EKF: (H, mu, sd^2) or None
        self._bridge_posture = (model.posture.update_rows()
                                if bridge_posture and model.posture is not None else None)
        self._t, self._z, self._ext, self._ll = [], [], [], []   # buffered from index _base
        self._base = 0            # global index of the first buffered sample
        self.answered = 0         # global index of the first sample not yet answered
        self._prior = None        # (m0, P0) of the first window
        self._sol = None          # the last solve's best minimum: (a, X (n, 6), P (n, 6, 6), J / n)
        self._others = None       # the last solve's other minima: (a, means (M - 1, n, 6))
        self._solves = 0          # solves begun
        self._last_solve = None   # time of the newest sample of the last solve begun
        self._pending = None      # a sliced solve begun, not yet applied: [inputs, steps, passes run]
        self.latest = None        # the bridge's estimate of the newest sample
        self.n_hold_fallbacks = 0      # solves that needed the hold start (diagnostic)

    # ---- the buffer -----------------------------------------------------------------
    @property
    def newest(self) -> int:
        """Global index of the newest sample received (-1 before the first)."""
        return self._base + len(self._t) - 1

    @property
    def buffered(self) -> int:
        """How many samples the solver holds (the window and the waiting ones)."""
        return len(self._t)

    def waiting(self) -> bool:
        """Whether any received sample is not yet answered."""
        return bool(self._t) and self.answered <= self.newest

    def due_through(self, lag_s: float, end: int) -> int:
        """One past the newest sample at least ``lag_s`` seconds older than sample ``end``
        (a global index; a solve's newest sample)."""
        t_end = self._t[end - self._base]
        return self._base + int(np.searchsorted(self._t, t_end - lag_s, "right"))

    def sample(self, j: int):
        """(time, observation, bridge loglik) of buffered sample ``j`` (global index)."""
        b = self._base
        return self._t[j - b], self._z[j - b], self._ll[j - b]

    # ---- steps ----------------------------------------------------------------------
    def receive(self, z, time: float) -> BridgeStep:
        """Buffer one sample and step the bridging C-EKF over it.  With ``bridge_posture``
        the posture prior's pseudo-observations phi = mu (variances sd^2, residuals wrapped)
        follow the data as a second update, as in the RBPF -- except where a solve is due,
        whose solution replaces the bridge's state there (at once, or when a sliced solve
        ends)."""
        est = self._ekf.step(z, time)     # validates z and the time order
        if self._prior is None:
            self._prior = smoother_prior(self.single, self.x0, est.mean, est.cov)
            self._last_solve = float(time)
        due = float(time) - self._last_solve >= self.every_s - 1e-9
        if self._bridge_posture is not None and not due:
            est = self._posture_update(self._ekf, est)
        self._t.append(float(time))
        self._z.append(np.asarray(z, float).reshape(-1))
        self._ext.append(est.mean)
        self._ll.append(est.loglik)
        self.latest = est
        return BridgeStep(est, due)

    @property
    def pending(self) -> bool:
        """Whether a sliced solve has begun and is not yet applied."""
        return self._pending is not None

    def _posture_update(self, e: CEKF, est: Estimate) -> Estimate:
        """The second update of a bridging C-EKF ``e`` by the posture prior
        (:meth:`receive`); returns its estimate ``est`` with the updated moments."""
        H, mu, var = self._bridge_posture
        ang = list(kin.ANGLE_INDICES)
        x, P, _ = kalman_update(e.x, e.P, e.x[ang] + kin.wrap_angle(mu - e.x[ang]), e.x[ang], H, var)
        e.x, e.P = self.single.project(kin.wrap_state(x)), P
        return replace(est, mean=e.x.copy(), cov=e.P.copy())

    def solve(self) -> Solve:
        """Steps 1-5 of the module doc over the window ending at the newest sample, at once;
        makes the best minimum the next solve's start and the bridging C-EKF's state."""
        self.begin()
        return self.advance(None)

    def begin(self) -> None:
        """Begin a solve over the window ending at the newest sample: its window, prior and
        starts are taken now, its passes run by :meth:`advance`."""
        if self._pending is not None:
            raise RuntimeError("begin: a solve is still pending (advance it to its end first)")
        inputs = self._window()
        self._pending = [inputs, self._solve_steps(*inputs), 0]
        self._last_solve = float(self._t[-1])
        self._solves += 1

    def applied(self, due: bool):
        """The solves applied at this sample, oldest first, after :meth:`receive` said
        whether one is ``due``: a pending sliced solve advanced by ``fit_passes`` (to its
        end where the next is due), then the due one begun and run whole (``fit_passes``
        = 0) or its first passes.  A generator: the caller answers and settles each solve
        before the next begins (its window starts after what was answered)."""
        if self._pending is not None:
            sol = self.advance(None if due else self.fit_passes)
            if sol is not None:
                yield sol
        if due:
            self.begin()
            sol = self.advance(self.fit_passes or None)
            if sol is not None:
                yield sol

    def advance(self, passes: int | None) -> Solve | None:
        """Run up to ``passes`` RTS passes of the pending solve (None: all that are left);
        returns its :class:`Solve` once applied, else None."""
        n = 0
        while passes is None or n < passes:
            try:
                next(self._pending[1])
            except StopIteration as done:
                self._pending = None
                return done.value
            self._pending[2] += 1
            n += 1
        return None

    def __getstate__(self):
        """A pending solve is pickled as its inputs and the passes it has run (a generator
        does not pickle); :meth:`__setstate__` runs those passes again, so a restored
        solver goes on exactly as the original (the estimators' ``snapshot``)."""
        state = self.__dict__.copy()
        if self._pending is not None:
            state["_pending"] = [self._pending[0], None, self._pending[2]]
        return state

    def __setstate__(self, state):
        # a checkpoint from before split_every and bridge_backend: it goes on as it would have
        # (a search at every solve, its own bridge's backend, no minima to continue)
        state.setdefault("split_every", 1)
        state.setdefault("bridge_backend", state["_ekf"].backend)
        state.setdefault("_others", None)
        state.setdefault("_solves", 0)
        state.setdefault("fit_tol", 0.0)
        if state["_pending"] is not None and len(state["_pending"][0]) == 7:
            state["_pending"][0] = (*state["_pending"][0], None)
        self.__dict__.update(state)
        if self._pending is not None:
            inputs, _, done = self._pending
            steps = self._solve_steps(*inputs)
            for _ in range(done):
                next(steps)
            self._pending = [inputs, steps, done]

    def _window(self):
        """The pending solve's inputs, taken at the newest sample k: (a, k, times, Z, warm
        start, prior (m0, P0), the last solution or None, the last solve's other minima to
        continue, or None for a fresh search of the splits)."""
        t = np.array(self._t)
        k = self.newest
        a = self._base + int(np.searchsorted(t, t[-1] - self.window_s, "left"))
        a = min(a, self.answered)         # keep every waiting sample in the window
        if a == 0:
            m0, P0 = self._prior
        else:
            sa, SX, SP, _ = self._sol     # a >= sa: window starts never move back
            m0, P0 = SX[a - sa].copy(), SP[a - sa].copy()
        # warm start: the last solution where it reaches, the bridging C-EKF after it
        warm = kin.unwrap_state(self._ext[a - self._base:])
        tt = t[a - self._base:]
        ZZ = np.array(self._z[a - self._base:])
        fresh = self._sol is None or self._solves % self.split_every == 0
        return a, k, tt, ZZ, warm, (m0, P0), self._sol, None if fresh else self._others

    def _solve_steps(self, a, k, tt, ZZ, warm, prior, last, others):
        """Steps 3-5 of the module doc as a generator of RTS passes; at its end the solution
        is applied (:meth:`_apply`) and the :class:`Solve` returned."""
        md = self.single
        m0, P0 = prior
        F = md.F_steps(tt)
        cov = self.regime_rounds == 0     # else the refinement refits every minimum
        sols = [(yield from ieks_steps(md, tt, ZZ, warm, m0, P0,
                                       self.warm_iterations if last is not None else self.iterations,
                                       F=F, covariance=cov, tol=self.fit_tol))]
        if (last is not None and self.hold_start
                and not sols[0][2] / len(tt) <= HOLD_FALLBACK * last[3]):
            # the bridge went astray: the previous solution with its last state held still
            # over the new samples instead
            sa, SX = last[:2]
            n_old = sa + len(SX) - a
            hold = warm.copy()
            hold[n_old:] = warm[n_old - 1]
            hold[n_old:, list(kin.RATE_INDICES)] = 0.0
            sols.append((yield from ieks_steps(md, tt, ZZ, hold, m0, P0, self.warm_iterations, F=F,
                                               covariance=cov, tol=self.fit_tol)))
        n_holds = len(sols) - 1
        # neutral splits of the best warm *fit*: its new second already follows the data;
        # or the last solve's other minima, each continued over the new samples
        fit = min(sols, key=lambda s: s[2])[0]
        if others is None:
            starts, iterations = [neutral_split_start(md, fit, c) for c in self.split_starts], self.iterations
        else:
            starts, iterations = [continued_minimum(md, X, others[0], a, fit) for X in others[1]], \
                self.warm_iterations
        for X0 in starts:
            sols.append((yield from ieks_steps(md, tt, ZZ, X0, m0, P0, iterations, F=F,
                                               covariance=cov, tol=self.fit_tol)))
        J, means, covs = distinct_minima(sols, self.merge_tol)
        j_mixture = J[0] / len(tt)       # the hold fallback compares costs under one Q
        J, means, covs = yield from refine_steps(md, self.model.regimes, tt, ZZ, (J, means, covs),
                                                 m0, P0, F, self.regime_rounds,
                                                 self.regime_iterations, self.merge_tol,
                                                 self.fit_tol)
        w, band_w = minima_weights(J), minima_weights(J, self.band_temperature)
        # (after the last pass: running a restored solve's passes again repeats nothing else)
        self.n_hold_fallbacks += n_holds
        self._others = (a, means[1:])
        self._apply(a, k, kin.wrap_state(means[0]), covs[0], j_mixture)
        return Solve(a, k, w, band_w, means, covs)

    def _apply(self, a, k, best, cov, j_mixture) -> None:
        """The solution over [a, k] (its best minimum ``best``, ``cov``) becomes the next
        solve's start and replaces the bridge's states there; the bridging C-EKF continues
        from its end and is stepped again over the samples after k (those received while
        the solve was pending; none for a solve run at once)."""
        b = self._base
        self._sol = (a, best, cov, j_mixture)
        self._ekf.set_state(best[-1].copy(), cov[-1].copy(), self._t[k - b])
        for j in range(a, k + 1):
            self._ext[j - b] = best[j - a]
        for j, est in self._step_again(self._ekf, k):
            self._ext[j - b], self._ll[j - b] = est.mean, est.loglik
            self.latest = est

    def _step_again(self, e: CEKF, k: int):
        """Step the bridging C-EKF ``e`` (its state that of sample k) over the buffered
        samples after k, as :meth:`receive` did (no posture update at a sample where the
        next solve is due): yields (j, estimate) per sample."""
        b = self._base
        t_k = self._t[k - b]
        for j in range(k + 1, self.newest + 1):
            t = self._t[j - b]
            est = e.step(self._z[j - b], t)
            if self._bridge_posture is not None and t - t_k < self.every_s - 1e-9:
                est = self._posture_update(e, est)
            yield j, est

    def carried(self, mean, cov, k: int) -> Estimate:
        """Moments (mean, cov) of sample k carried to the newest sample by a bridging C-EKF
        over the samples after k (a sliced solve's answer where it ends after its window)."""
        e = CEKF(self.single, backend=self.bridge_backend)
        e.set_state(mean, cov, self._t[k - self._base])
        est = None
        for _, est in self._step_again(e, k):
            pass
        return est

    def settle(self, solve: Solve, answered_through: int) -> None:
        """The samples before ``answered_through`` are answered; drop what no later window
        or answer needs (the window of ``solve`` starts at its ``start``)."""
        self.answered = max(self.answered, answered_through)
        keep = min(solve.start, self.answered)
        cut = keep - self._base
        if cut > 0:
            del self._t[:cut], self._z[:cut], self._ext[:cut], self._ll[:cut]
            self._base = keep


@register("lag-smoother", kind="lagged", settings=LagSettings, posture=True,
          summary="streaming MAP fits of the last 15 s; each sample answered lag_s (2 s) late")
class FixedLagSmoother:
    """Streaming fixed-lag MAP smoother (module doc): :meth:`push` samples, receive the
    answers that became final; :meth:`flush` at the end; :meth:`smooth` for a recording."""

    method = "lag-smoother"

    def __init__(self, model: LimbModel, *, x0=None, seed: int = 0, **options):
        s = settings_for(self.method, options)
        if not (np.isfinite(s.lag_s) and s.lag_s >= 0):
            raise InputError(f"lag: expected a number of seconds >= 0, got {s.lag_s}")
        self.model = model
        self.lag_s = float(s.lag_s)
        self.solver = FixedLagSolver(model, solve_settings(s), x0=x0, min_window_s=self.lag_s)
        self.sd_scale = sd_factors_for(model, self.method, s.calibrated_sd, s.sd_factors)

    @property
    def n_hold_fallbacks(self) -> int:
        return self.solver.n_hold_fallbacks

    def push(self, z, time: float) -> list[Estimate]:
        """Add one sample; returns the answers that became final (oldest first): those of
        a pending solve that ends here (``fit_passes`` > 0), then those of a solve due
        here that runs whole (``fit_passes`` = 0)."""
        sv = self.solver
        out = []
        for sol in sv.applied(sv.receive(z, time).solve_due):
            out += self._answer(sol, final=False)
        return out

    def flush(self) -> list[Estimate]:
        """Answer every sample still waiting (a pending solve finished, then a last solve
        at the newest sample)."""
        sv = self.solver
        out = self._answer(sv.advance(None), final=False) if sv.pending else []
        if sv.waiting():
            out += self._answer(sv.solve(), final=True)
        return out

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

    def _answer(self, sol: Solve, final: bool) -> list[Estimate]:
        """Estimates for the waiting samples [answered, due) from the minima of ``sol``
        (the mixture's moments, as map-smoother's), then settle the solver."""
        sv = self.solver
        due = sol.end + 1 if final else sv.due_through(self.lag_s, sol.end)
        a = sol.start
        sel = slice(sv.answered - a, due - a)
        mean, cov, minor = mixture_moments(sol.weights, sol.means[:, sel], sol.covs[:, sel],
                                           self.sd_scale, sol.band_weights)
        out = []
        for i, j in enumerate(range(sv.answered, due)):
            t, z, ll = sv.sample(j)
            out.append(Estimate(t, mean[i], cov[i], loglik=float(ll),
                                n_missing=int(np.sum(~np.isfinite(z))), minor_mode=minor[i]))
        sv.settle(sol, due)
        return out
