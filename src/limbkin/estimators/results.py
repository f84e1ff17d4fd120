"""Result objects returned by every estimator (no state hidden in attributes)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Estimate:
    """The filter's answer at one sample.

    ``mean`` (6,) and ``cov`` (6, 6) are the posterior moments (eqs. 15 and 17 for particle
    filters); ``ess`` is the effective sample size after the weight update (NaN for Kalman
    filters); ``resampled`` says whether the step resampled; ``loglik`` is the log predictive
    likelihood increment log p(z_t | z_{0:t-1}); ``n_missing`` counts the observation channels
    that were missing (NaN) and so not used; ``collapsed`` is True when every particle weight
    vanished and the filter had to restart its weights (see ParticleFilter); ``regime_probs``
    (2, K), for models with jump-Markov regimes, is the posterior probability of each regime
    (0 hold ... K-1 moving) of the upper arm and the forearm; ``minor_mode`` (RBPF) is the
    probability mass of a second, separate group of upper-arm angles (0: one mode).
    """

    time: float
    mean: np.ndarray
    cov: np.ndarray
    ess: float = float("nan")
    resampled: bool = False
    loglik: float = 0.0
    n_missing: int = 0
    collapsed: bool = False
    regime_probs: np.ndarray | None = None   # (2, K): P(regime k) per link, jump-Markov models
    minor_mode: float = float("nan")         # RBPF: mass of a second upper-arm-angle mode

    @property
    def sd(self) -> np.ndarray:
        return np.sqrt(np.clip(np.diagonal(self.cov), 0.0, None))


@dataclass(frozen=True)
class FilterResult:
    """A whole recording's estimates, one row per sample."""

    method: str
    time: np.ndarray            # (T,)
    mean: np.ndarray            # (T, 6)
    cov: np.ndarray             # (T, 6, 6)
    ess: np.ndarray             # (T,)
    resampled: np.ndarray       # (T,) bool
    loglik_increments: np.ndarray  # (T,)
    n_missing: np.ndarray       # (T,) int
    collapsed: np.ndarray       # (T,) bool
    n_particles: int = 0
    regime_probs: np.ndarray | None = None   # (T, 2, K) with jump-Markov regimes
    minor_mode: np.ndarray | None = None     # (T,) RBPF: mass of a second upper-arm mode
    health: object = None                    # limbkin.health.Health on the product path

    @property
    def sd(self) -> np.ndarray:
        """Standard deviations (T, 6): square roots of the covariance diagonals."""
        return np.sqrt(np.clip(np.diagonal(self.cov, axis1=1, axis2=2), 0.0, None))

    @property
    def loglik(self) -> float:
        """log p(z_{0:T}) estimate: the sum of the increments."""
        return float(np.sum(self.loglik_increments))

    @property
    def is_particle(self) -> bool:
        return self.n_particles > 0

    @classmethod
    def from_estimates(cls, method: str, estimates: list[Estimate], n_particles: int = 0):
        return cls(
            method=method,
            time=np.array([e.time for e in estimates], float),
            mean=np.array([e.mean for e in estimates], float).reshape(-1, 6),
            cov=np.array([e.cov for e in estimates], float).reshape(-1, 6, 6),
            ess=np.array([e.ess for e in estimates], float),
            resampled=np.array([e.resampled for e in estimates], bool),
            loglik_increments=np.array([e.loglik for e in estimates], float),
            n_missing=np.array([e.n_missing for e in estimates], int),
            collapsed=np.array([e.collapsed for e in estimates], bool),
            n_particles=n_particles,
            regime_probs=(np.array([e.regime_probs for e in estimates], float)
                          if estimates and estimates[0].regime_probs is not None else None),
            minor_mode=(np.array([e.minor_mode for e in estimates], float)
                        if estimates and np.isfinite(estimates[0].minor_mode) else None),
        )
