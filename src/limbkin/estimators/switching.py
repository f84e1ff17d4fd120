"""Sampling the jump-Markov transition regimes (:mod:`limbkin.model.regimes`) of particles.

Shared by the point-particle filters (:mod:`limbkin.estimators.particle`) and the RBPF
(:mod:`limbkin.estimators.rbpf`): both keep one regime per link and particle in an
``R`` (2, N) int64 array and draw it the same way from uniforms of their own stream.

* start: ``r ~ pi`` (the chain's stationary distribution), by inversion of its CDF;
* step: ``r_t ~ S(r_{t-1}, .)`` by inversion of the switch matrix's row CDF;
* each particle's per-step variances are the table rows of its two regimes.

A model without regimes is one regime per link with the model's ``q``.
"""
from __future__ import annotations

import numpy as np

from ..model.limb import LimbModel


class RegimeSampler:
    """Regime tables of a model: variances (K, 3), row-cumulative switch matrix (K, K) and
    stationary CDF (K,) per link."""

    def __init__(self, model: LimbModel):
        reg = model.regimes
        if reg is None:
            q = np.asarray(model.q, float)
            self.q = [q[None, 3 * i:3 * i + 3] for i in (0, 1)]
            self.cum = [np.ones((1, 1)) for _ in (0, 1)]
            self.start = [np.ones(1) for _ in (0, 1)]
        else:
            self.q = [reg.q_table(i) for i in (0, 1)]
            self.cum = [np.cumsum(reg.switch_matrix(i), axis=1) for i in (0, 1)]
            self.start = [np.cumsum(reg.stationary(i)) for i in (0, 1)]
        self.K = max(len(t) for t in self.q)

    def initial(self, u) -> np.ndarray:
        """Regimes (2, N) from the stationary distributions, given uniforms ``u`` (2, N)."""
        return np.stack([np.minimum(np.searchsorted(self.start[i], u[i], side="right"),
                                    len(self.q[i]) - 1) for i in (0, 1)]).astype(np.int64)

    def switch(self, R, u) -> np.ndarray:
        """Advance the chains in place (``R`` (2, N), uniforms ``u`` (2, N)); returns every
        particle's per-step variances (N, 6)."""
        qd = np.empty((R.shape[1], 6))
        for i in (0, 1):
            cum = self.cum[i][R[i]]                       # (N, K) rows of the switch matrix
            R[i] = np.minimum(np.sum(u[i][:, None] >= cum, axis=1), cum.shape[1] - 1)
            qd[:, 3 * i:3 * i + 3] = self.q[i][R[i]]
        return qd

    def probabilities(self, R, w) -> np.ndarray:
        """Posterior probability of each regime per link (2, K) under normalised weights w."""
        return np.stack([np.bincount(R[i], weights=w, minlength=self.K)[:self.K] for i in (0, 1)])
