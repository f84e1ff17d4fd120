"""Scores of an estimate against the truth, per state component.

* ``score`` -- the paper's normalised error (Tables 4, 5, 7, 8): the mean over time of
  |estimate - truth| divided by the range (max - min) of the true component;
* ``rmse`` -- root mean square error, in the component's unit;
* ``cover1``, ``cover2`` -- fractions of samples whose truth lies within +-1 sd and +-2 sd
  of the estimate (a calibrated Gaussian posterior gives 0.683 and 0.954).

Angle differences are wrapped to ]-pi, pi].  Samples where the estimate or the truth is
not finite are left out and counted in ``n_invalid``.

:func:`fit_sd_scale` turns standardised errors |error| / sd from training runs into the
factor per component that makes the +-1 sd and +-2 sd bands hold the truth as often as a
Gaussian's would (an empirical recalibration of the reported standard deviations).
"""
from __future__ import annotations

import numpy as np

from .model.kinematics import ANGLE_INDICES, STATE_NAMES, wrap_angle

METRICS = ("score", "rmse", "cover1", "cover2")


def errors(mean, truth):
    """Estimate minus truth (T, 6), angles wrapped."""
    e = np.asarray(mean, float) - np.asarray(truth, float)
    e[:, list(ANGLE_INDICES)] = wrap_angle(e[:, list(ANGLE_INDICES)])
    return e


def evaluate(mean, truth, sd=None) -> dict:
    """Scores per component: ``{metric: {component: value}}`` plus ``n``, ``n_invalid``."""
    mean = np.asarray(mean, float)
    truth = np.asarray(truth, float)
    if mean.shape != truth.shape or mean.ndim != 2 or mean.shape[1] != 6:
        raise ValueError(f"estimate {mean.shape} and truth {truth.shape} must both be (T, 6)")
    ok = np.all(np.isfinite(mean), axis=1) & np.all(np.isfinite(truth), axis=1)
    if sd is not None:
        sd = np.asarray(sd, float)
        ok &= np.all(np.isfinite(sd), axis=1)
    e = errors(mean[ok], truth[ok])
    rng = np.ptp(truth[ok], axis=0)
    rng = np.where(rng > 0, rng, np.nan)
    out = {"score": dict(zip(STATE_NAMES, np.mean(np.abs(e), axis=0) / rng)),
           "rmse": dict(zip(STATE_NAMES, np.sqrt(np.mean(e**2, axis=0))))}
    if sd is not None:
        s = sd[ok]
        out["cover1"] = dict(zip(STATE_NAMES, np.mean(np.abs(e) <= s, axis=0)))
        out["cover2"] = dict(zip(STATE_NAMES, np.mean(np.abs(e) <= 2 * s, axis=0)))
    out = {k: {c: float(v) for c, v in d.items()} for k, d in out.items()}
    out["n"] = int(ok.sum())
    out["n_invalid"] = int((~ok).sum())
    return out


GAUSSIAN_COVERAGE = (0.6826894921370859, 0.9544997361036416)   # P(|N(0,1)| <= 1), (<= 2)


def fit_sd_scale(ratios, target=GAUSSIAN_COVERAGE) -> np.ndarray:
    """Per component, the factor s on the reported sd that brings the coverage of the +-1 s sd
    and +-2 s sd bands closest to ``target`` (least squares over both).

    ``ratios`` (n, d): |error| / sd from training runs (NaN entries ignored; +inf, an error
    with a zero sd, counts as outside every band).  The
    empirical coverages c1(s) = mean(r <= s), c2(s) = mean(r <= 2 s) are step functions of s
    that change only at s = r_i or s = r_i / 2, so the minimum of
    (c1(s) - target1)^2 + (c2(s) - target2)^2 is searched exactly over those points.  If the
    errors are Gaussian with sd k * reported sd, the answer tends to k.
    """
    r = np.asarray(ratios, float)
    if r.ndim == 1:
        r = r[:, None]
    out = np.empty(r.shape[1])
    for j in range(r.shape[1]):
        x = np.sort(r[~np.isnan(r[:, j]), j])
        cand = np.unique(np.concatenate([x, x / 2.0]))
        cand = cand[np.isfinite(cand) & (cand > 0)]
        if cand.size == 0:
            raise ValueError(f"fit_sd_scale: component {j} has no finite positive ratio")
        c1 = np.searchsorted(x, cand, side="right") / x.size
        c2 = np.searchsorted(x, 2.0 * cand, side="right") / x.size
        cost = (c1 - target[0]) ** 2 + (c2 - target[1]) ** 2
        out[j] = cand[int(np.argmin(cost))]
    return out


def format_table(scores: dict) -> str:
    """Plain-text table: one row per metric, one column per component."""
    head = f"{'metric':<8}" + "".join(f"{c:>10}" for c in STATE_NAMES)
    lines = [head]
    for m in METRICS:
        if m in scores:
            lines.append(f"{m:<8}" + "".join(f"{scores[m][c]:>10.4f}" for c in STATE_NAMES))
    lines.append(f"samples: {scores['n']} scored, {scores['n_invalid']} left out (not finite)")
    return "\n".join(lines)
