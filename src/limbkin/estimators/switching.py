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
from numba import njit

from ..model.limb import LimbModel


@njit(cache=True, nogil=True)
def _switch_link(r, u, cum, q, qd, col):
    """One link of :meth:`RegimeSampler.switch`, in place: each particle's regime r[p]
    becomes the number of entries of its switch-matrix row CDF ``cum[r[p]]`` at or below
    u[p] (at most K - 1), and qd[p, col:col + 3] that regime's variances ``q``."""
    K = cum.shape[1]
    for p in range(r.shape[0]):
        row = r[p]
        n = 0
        for k in range(K):
            if u[p] >= cum[row, k]:
                n += 1
        n = min(n, K - 1)
        r[p] = n
        for j in range(3):
            qd[p, col + j] = q[n, j]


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
            _switch_link(R[i], np.ascontiguousarray(u[i]), self.cum[i],
                         np.ascontiguousarray(self.q[i]), qd, 3 * i)
        return qd

    def probabilities(self, R, w) -> np.ndarray:
        """Posterior probability of each regime per link (2, K) under normalised weights w."""
        return np.stack([np.bincount(R[i], weights=w, minlength=self.K)[:self.K] for i in (0, 1)])
