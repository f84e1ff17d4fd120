"""Offline: the maximum-a-posteriori trajectory, searched from several upper-arm/elbow splits.

With the accelerometers on the forearm only (I2A), the forearm's own motion (its absolute
angle phi1 + phi2, rate and acceleration) is well observed; how that angle splits into the
upper arm phi1 and the elbow phi2 is observed only through the elbow joint's acceleration.
The MAP cost J of :mod:`limbkin.estimators.smoothing` then has one local minimum per
plausible split, and a Gauss-Newton fit (IEKS) stays in the basin it starts in.

:class:`MAPSmoother` therefore:

1. runs the RBPF smoother (:class:`~limbkin.estimators.rbpf.RBPFSmoother`) over the
   recording (regime-sampling forward pass, IEKS along the heaviest lineages), with
   :data:`MAP_PARTICLES` particles;
2. fits the IEKS under one transition covariance -- the model's ``Q`` (for a model with
   regimes, their moment-matched mixture, :meth:`Regimes.mixture_q`) -- from K + 1 starts:
   the RBPF smoother's mean, and the "neutral splits" of
   :func:`~limbkin.estimators.smoothing.neutral_split_start` (its forearm kept, the upper
   arm held still at phi1 = c for each c of ``split_starts``);
3. keeps the distinct minima (two trajectories whose phi1 differ by less than ``merge_tol``
   rad on average are one minimum) and, for a model with regimes, refits them under each
   step's own Q, the regimes' posterior along the best minimum
   (:func:`refine_under_regimes`; ``regime_rounds`` = 1 round of ``regime_iterations`` = 5;
   0 turns it off);
4. weights the distinct minima by the posterior density at each,
   exp(-J): a minimum 10 units of J above the best carries e^-10 of its mass.  Not by the
   Laplace evidence (density times the volume of the Gauss-Newton covariance): along the
   weakly observed split that volume is large exactly where the data say little;
5. reports the mixture of the minima (means; Laplace covariances plus the spread of the
   means), ``minor_mode`` = the mass away from the heaviest minimum where they disagree on
   phi1 (:func:`~limbkin.estimators.gaussian.minor_mode_mass`), and, where there are factors
   for the model's regimes, the calibrated sd (``map-smoother``'s entry of
   :mod:`limbkin.calibration.sd_factors`).

Why: on slow continuous motion the RBPF smoother's answer sits in a wrong basin, while a
start with the upper arm held still reaches the truth's basin, and the lower J tells the two
apart.  It needs a transition fitted to movement: under the paper's loose Q the MAP
trajectory is itself wrong.

Same seed, same output (the RBPF pass is the only random part).  Cost: the RBPF smoother
plus (K + 1) x ``iterations`` RTS passes, and ``regime_iterations`` more per distinct
minimum.

Why :data:`MAP_PARTICLES` = 128 and not the RBPF's 1024: the pass only starts the fits, and
with 1024 particles it was most of the method's cost; on the generalisation protocol's
folds the fewer particles moved the answers by no more than the seed spread.

Evidence: docs/negative-results.md ("The MAP smoother's search and weights");
docs/results/map-smoother-particles.md (the particle count).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..calibration.sd_factors import for_method as sd_factors_for
from ..errors import InputError
from ..model import kinematics as kin
from ..model.limb import LimbModel
from ..registry import register
from .rbpf import RBPFSettings, RBPFSmoother, mixture_result
from .results import FilterResult
from .smoothing import drain, ieks, ieks_steps, laplace_steps, neutral_split_start, smoother_prior

#: upper-arm angles (rad) at which the neutral starts hold the upper arm still
SPLIT_STARTS = (0.0, 0.4, 0.8, 1.2)
#: the particles of the RBPF smoother pass that starts the fits (module doc, step 1)
MAP_PARTICLES = 128
#: rounds of the regime refinement (:func:`refine_under_regimes`; 0 turns it off) and the
#: IEKS iterations of each round's refits
REGIME_ROUNDS, REGIME_ITERATIONS = 1, 5


def distinct_minima(solutions, merge_tol: float):
    """The distinct minima among ``solutions`` [(X (T, 6), P (T, 6, 6) or None, J), ...],
    lowest J first: returns (J (L,), means (L, T, 6), covs (L, T, 6, 6), or None where a
    kept solution came without its P).

    By cost, lowest first, a solution is kept unless its phi1 is within ``merge_tol`` rad
    (mean absolute difference) of one already kept (the same minimum reached from two
    starts counts once).
    """
    order = sorted(range(len(solutions)), key=lambda k: solutions[k][2])
    kept = []
    for k in order:
        X = solutions[k][0]
        if all(np.mean(np.abs(kin.wrap_angle(X[:, 0] - solutions[j][0][:, 0]))) > merge_tol
               for j in kept):
            kept.append(k)
    covs = [solutions[k][1] for k in kept]
    return (np.array([solutions[k][2] for k in kept], float),
            np.array([solutions[k][0] for k in kept]),
            None if any(P is None for P in covs) else np.array(covs))


def regime_settings(model: LimbModel, rounds, iterations) -> tuple[int, int]:
    """The refinement's (rounds, iterations) for an estimator of ``model``, validated;
    rounds is 0 for a model without regimes (nothing to refine under)."""
    if int(rounds) < 0 or int(iterations) < 1:
        raise InputError("regime_rounds: expected at least 0 (and regime_iterations at least 1)")
    return (int(rounds) if model.regimes is not None else 0), int(iterations)


def refine_under_regimes(model: LimbModel, regimes, time, Z, minima, m0, P0, F,
                         rounds: int = REGIME_ROUNDS, iterations: int = REGIME_ITERATIONS,
                         merge_tol: float = 0.02):
    """The regime refinement of ``minima`` (J, means, covs) found under one Q (as
    :func:`distinct_minima` returns them; returned as they are for ``rounds`` = 0, else
    their covs are not read and may be None):
    ``rounds`` times, each step's own per-step variances from the regimes' posterior along
    the best minimum, q_t = sum_k P(r_t = k | X) q_k (:meth:`Regimes.posterior_q`), and
    every minimum refitted under them (``iterations`` of the IEKS, ``model``'s F and R);
    returns (J, means, covs), J under those variances, minima that converge together
    counted once.

    One round of an EM for the switching model with the MAP trajectory in place of the
    state's posterior (E: regimes given X; M: X given the per-step Q).  Why: one
    moment-matched Q lets the upper-arm/elbow split drift while the upper arm holds still,
    since it allows a movement's change of acceleration at every step, and holds a fast
    movement back; under each step's own Q a hold keeps the split the movement before it
    set.  The search for the minima stays under one Q.

    Evidence: docs/negative-results.md ("The regime refinement")."""
    return drain(refine_steps(model, regimes, time, Z, minima, m0, P0, F, rounds, iterations,
                              merge_tol))


def refine_steps(model: LimbModel, regimes, time, Z, minima, m0, P0, F,
                 rounds: int = REGIME_ROUNDS, iterations: int = REGIME_ITERATIONS,
                 merge_tol: float = 0.02, tol: float = 0.0):
    """:func:`refine_under_regimes` as a generator of RTS passes
    (:func:`~limbkin.estimators.smoothing.ieks_steps`, each refit stopped early by ``tol``
    as :func:`~limbkin.estimators.smoothing.ieks` says); returns its (J, means, covs).  The
    Laplace covariances are computed for the distinct minima only (a refit that merges
    with a better one needs none)."""
    for _ in range(int(rounds)):
        q = regimes.posterior_q(minima[1][0])
        fits = []
        for X in minima[1]:
            fits.append((yield from ieks_steps(model, time, Z, X, m0, P0, iterations, q=q, F=F,
                                               covariance=False, tol=tol)))
        J, means, _ = distinct_minima(fits, merge_tol)
        covs = []
        for X in means:
            covs.append((yield from laplace_steps(model, time, Z, X, m0, P0, q, F)))
        minima = (J, means, np.array(covs))
    return minima


def minima_weights(J, temperature: float = 1.0):
    """Weights proportional to exp(-J / temperature) of minima with costs ``J``: with the
    default 1, the posterior density at each minimum; a larger temperature is the tempered
    ("power") posterior that ``lag-smoother`` uses for its bands (fixedlag module doc)."""
    J = np.asarray(J, float)
    w = np.exp(-(J - np.min(J)) / float(temperature))
    return w / w.sum()


@dataclass(frozen=True)
class MAPSettings(RBPFSettings):
    """The MAP smoother's options: the RBPF's (its forward pass), the upper-arm angles of
    the neutral ``split_starts``, the IEKS ``iterations`` of each start, the ``merge_tol``
    under which two minima count as one, and the regime refinement's ``regime_rounds``
    (0: off) and ``regime_iterations``."""

    split_starts: tuple = SPLIT_STARTS
    iterations: int = 25
    merge_tol: float = 0.02
    regime_rounds: int = REGIME_ROUNDS
    regime_iterations: int = REGIME_ITERATIONS


@register("map-smoother", kind="offline", settings=MAPSettings, particles=MAP_PARTICLES, posture=True,
          summary="offline: MAP trajectories from several upper-arm/elbow splits; best on distal-only layouts")
class MAPSmoother:
    """Offline: RBPF smoother, then multi-start IEKS over the upper-arm/elbow split (module doc)."""

    method = "map-smoother"

    def __init__(self, model: LimbModel, n_particles: int = MAP_PARTICLES, *, seed: int = 0, x0=None,
                 split_starts=MAPSettings.split_starts, iterations: int = MAPSettings.iterations,
                 merge_tol: float = MAPSettings.merge_tol,
                 ess_threshold: float = MAPSettings.ess_threshold, backend: str = MAPSettings.backend,
                 calibrated_sd: bool = MAPSettings.calibrated_sd, sd_factors=MAPSettings.sd_factors,
                 regime_rounds: int = MAPSettings.regime_rounds,
                 regime_iterations: int = MAPSettings.regime_iterations):
        if int(iterations) < 1:
            raise InputError(f"iterations: expected at least 1, got {iterations}")
        self.model, self.x0 = model, x0
        self.n_particles, self.seed = int(n_particles), seed
        self.split_starts = tuple(float(c) for c in split_starts)
        self.iterations, self.merge_tol = int(iterations), float(merge_tol)
        self.ess_threshold, self.backend = ess_threshold, backend
        self.sd_scale = sd_factors_for(model, self.method, calibrated_sd, sd_factors)
        self.regime_rounds, self.regime_iterations = regime_settings(model, regime_rounds,
                                                                     regime_iterations)   # step 3

    def smooth(self, time, Z, progress=None) -> FilterResult:
        md = self.model
        time, Z = np.asarray(time, float), np.asarray(Z, float)
        pre = RBPFSmoother(md, self.n_particles, seed=self.seed, x0=self.x0,
                           ess_threshold=self.ess_threshold, backend=self.backend,
                           calibrated_sd=False).smooth(time, Z, progress)
        single = replace(md, regimes=None)          # q is already the regimes' mixture
        m0, P0 = smoother_prior(single, self.x0, pre.mean[0], pre.cov[0])
        # the smoother's mean is continuous in phi (unwrap it before using it as a start)
        start0 = kin.unwrap_state(pre.mean)
        starts = [start0] + [neutral_split_start(single, start0, c) for c in self.split_starts]
        F = single.F_steps(time)
        # the refinement refits every minimum: only without it are these covariances the answer's
        sols = [ieks(single, time, Z, X0, m0, P0, self.iterations, F=F,
                     covariance=self.regime_rounds == 0) for X0 in starts]
        J, means, covs = refine_under_regimes(single, md.regimes, time, Z,
                                              distinct_minima(sols, self.merge_tol), m0, P0, F,
                                              self.regime_rounds, self.regime_iterations,
                                              self.merge_tol)
        w = minima_weights(J)
        return mixture_result(self.method, time, w, means, covs, pre, self.sd_scale,
                              self.n_particles)
