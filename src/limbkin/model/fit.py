"""Transition covariance Q by maximum likelihood from reference trajectories.

With the states known (a motion-capture reference, or a simulation's truth), the
transition (6)-(8) makes the one-step residuals ``r_t = x_t - F(dt_t) x_{t-1}`` independent
N(0, Q) draws, so the maximum-likelihood estimate of a diagonal Q is the mean of the squared
residuals, component by component (angle residuals wrapped to ]-pi, pi]).  Steps where
either state has a non-finite entry are left out; several recordings are pooled.

Why: a Q fitted to arm motion is far tighter than the paper's on the angles, which the
offline IEKS smoother can use and the particle filters cannot (they lose track under it).

Evidence: docs/negative-results.md ("Transition and noise models for the paper's filters").
"""
from __future__ import annotations

import numpy as np

from ..errors import InputError
from .kinematics import ANGLE_INDICES, wrap_angle
from .limb import LimbModel
from .regimes import Regimes
from .transition import transition_steps


def transition_residuals(time, X, kappa=(0.0, 0.0)) -> np.ndarray:
    """One-step residuals (T-1, 6) of the constant-acceleration transition (with ``kappa``,
    the velocity-reverting one, :func:`~limbkin.model.transition.link_transition`); NaN rows kept."""
    time, X = np.asarray(time, float), np.asarray(X, float)
    if X.ndim != 2 or X.shape[1] != 6 or X.shape[0] != time.shape[0]:
        raise InputError(f"states must be (T, 6) with one row per time stamp, got {X.shape}")
    if np.any(~(np.diff(time) > 0)):
        raise InputError("time stamps must increase strictly")
    F = transition_steps(time, kappa)[1:]
    R = np.empty((len(F), 6))
    for k in (0, 3):   # per link: a missing value of one link leaves the other's residuals
        b = slice(k, k + 3)
        R[:, b] = X[1:, b] - np.einsum("tij,tj->ti", F[:, b, b], X[:-1, b])
    R[:, list(ANGLE_INDICES)] = wrap_angle(R[:, list(ANGLE_INDICES)])
    return R


def fit_transition_q(recordings, floor: float = 1e-12, kappa=(0.0, 0.0)) -> tuple[float, ...]:
    """ML diagonal Q (6 per-step variances) from ``[(time, X), ...]`` reference trajectories.

    ``floor`` keeps every variance positive (a layout needs q > 0); ``kappa``: the
    transition's velocity reversion (the model's), under which the residuals are taken.
    """
    res = [transition_residuals(t, X, kappa) for t, X in recordings]
    R = np.concatenate(res) if res else np.empty((0, 6))
    R = R[np.all(np.isfinite(R), axis=1)]
    if len(R) < 2:
        raise InputError("fitting Q needs at least two consecutive steps with finite states")
    return tuple(float(v) for v in np.maximum(np.mean(R**2, axis=0), floor))


def with_q(model: LimbModel, q) -> LimbModel:
    """``model`` with one transition covariance diag(``q``) (any regimes are dropped)."""
    from dataclasses import replace

    return replace(model, q=tuple(float(v) for v in q), regimes=None)


def fit_regimes(recordings, k: int = 3, iterations: int = 300, name: str = "fitted",
                kappa=(0.0, 0.0)):
    """Jump-Markov transition noise (:class:`~limbkin.model.regimes.Regimes`) from
    ``[(time, X), ...]`` reference trajectories, per link:

    1. the one-step residuals of that link (3 components) are modelled as a mixture of ``k``
       zero-mean Gaussians with diagonal covariances, fitted by EM (maximum likelihood;
       deterministic start: the residual variances scaled by 10^(2j - k + 1), j = 0..k-1);
    2. every step is labelled with its most responsible component, and the switching matrix
       is the matrix of label-transition counts plus one (Laplace), row-normalised.

    Components are ordered by their acceleration variance (regime 0 = the stillest).
    ``kappa``: a velocity reversion (:func:`~limbkin.model.transition.link_transition`) under which
    the residuals are taken; the returned model carries it.
    """

    if k < 1:
        raise InputError(f"regimes: expected k >= 1, got {k}")
    res = [transition_residuals(t, X, kappa) for t, X in recordings]
    qs, switches = [], []
    for link in (0, 3):
        chunks = [r[:, link:link + 3] for r in res]
        R = np.concatenate(chunks) if chunks else np.empty((0, 3))
        ok = np.all(np.isfinite(R), axis=1)
        if ok.sum() < 10 * k:
            raise InputError(f"fitting {k} regimes needs at least {10 * k} finite steps, got {int(ok.sum())}")
        Rf = R[ok]
        v = np.maximum(np.mean(Rf**2, axis=0), 1e-300)
        V = np.array([v * 10.0 ** (2 * j - k + 1) for j in range(k)])
        pi = np.full(k, 1.0 / k)
        R2 = Rf**2
        for _ in range(iterations):
            ll = -0.5 * (R2 @ (1.0 / V).T + np.sum(np.log(V), axis=1)) + np.log(np.maximum(pi, 1e-300))
            ll -= ll.max(axis=1, keepdims=True)
            g = np.exp(ll)
            g /= g.sum(axis=1, keepdims=True)
            nk = g.sum(axis=0)
            pi = nk / nk.sum()
            V = np.maximum((g.T @ R2) / np.maximum(nk, 1e-300)[:, None], 1e-14)
        order = np.argsort(V[:, 2])
        V, g = V[order], g[:, order]
        # labels on the full time base (non-finite steps break the chains)
        counts = np.ones((k, k))
        pos = 0
        for r in chunks:
            okc = np.all(np.isfinite(r), axis=1)
            lab = np.full(len(r), -1)
            lab[okc] = np.argmax(g[pos:pos + okc.sum()], axis=1)
            pos += okc.sum()
            a, b = lab[:-1], lab[1:]
            sel = (a >= 0) & (b >= 0)
            np.add.at(counts, (a[sel], b[sel]), 1.0)
        qs.append(V.tolist())
        switches.append((counts / counts.sum(axis=1, keepdims=True)).tolist())
    return Regimes(q=tuple(qs), switch=tuple(switches), name=name, kappa=tuple(kappa))


def with_regimes(model: LimbModel, regimes) -> LimbModel:
    """``model`` with jump-Markov transition noise: q set to its moment-matched mixture and
    the transition's velocity reversion ``kappa`` to the regime model's (None: the regimes
    dropped, q and kappa kept)."""
    from dataclasses import replace

    if regimes is None:
        return replace(model, regimes=None)
    return replace(model, regimes=regimes, q=regimes.mixture_q(), kappa=regimes.kappa)
