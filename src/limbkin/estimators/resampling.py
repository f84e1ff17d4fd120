"""Resampling schemes, in a small registry keyed by plain names (as in ``particles``).

Each scheme takes normalised weights ``w`` (N,) and a NumPy ``Generator`` and returns
ancestor indices (N,) int64, sorted.  All are unbiased: E[#copies of i] = N w_i.

* ``multinomial``: N independent draws from the categorical distribution w.
* ``stratified``: one uniform in each stratum [(k + u_k)/N].
* ``systematic``: a single uniform u, points (k + u)/N (lowest variance in practice).
* ``residual``: floor(N w_i) copies, the rest multinomially on the residual weights.

The random numbers each scheme consumes are fixed in count (1 for systematic, N otherwise)
so that runs are reproducible from the seed.
"""
from __future__ import annotations

import numpy as np


def _inverse_cdf(points, w):
    c = np.cumsum(w)
    c[-1] = 1.0  # guard against round-off
    return np.minimum(np.searchsorted(c, points, side="right"), len(w) - 1).astype(np.int64)


def multinomial(w, rng):
    return _inverse_cdf(np.sort(rng.random(len(w))), w)


def stratified(w, rng):
    n = len(w)
    return _inverse_cdf((np.arange(n) + rng.random(n)) / n, w)


def systematic(w, rng, n=None):
    """``n`` ancestors (default len(w)) from one uniform: points (k + u) / n."""
    n = len(w) if n is None else int(n)
    return _inverse_cdf((np.arange(n) + rng.random()) / n, w)


def residual(w, rng):
    n = len(w)
    counts = np.floor(n * w).astype(np.int64)
    k = n - counts.sum()
    res = n * w - counts
    idx = np.repeat(np.arange(n), counts)
    if k > 0:
        res /= res.sum()
        extra = _inverse_cdf(np.sort(rng.random(k)), res)
    else:
        rng.random(0)
        extra = np.empty(0, np.int64)
    return np.sort(np.concatenate([idx, extra]))


SCHEMES = {
    "systematic": systematic,
    "multinomial": multinomial,
    "stratified": stratified,
    "residual": residual,
}


def get(name: str):
    from ..errors import InputError

    try:
        return SCHEMES[name]
    except KeyError:
        raise InputError(f"unknown resampling scheme '{name}': expected one of "
                         f"{', '.join(SCHEMES)}") from None
