"""Reference kinematics from motion capture (paper §V-A), in limbkin's conventions.

* :func:`angles_from_markers` -- shoulder, elbow and wrist marker trajectories (T, 3):
  the motion plane by principal component analysis of the segment vectors (shoulder->elbow,
  elbow->wrist; vectors, so a walking shoulder does not tilt the plane), the segment
  vectors projected into it, phi1 from the downward vertical and phi2 relative to segment 1.
  The plane's forward direction is chosen so that the elbow flexes positively on average
  (an arm bends forward), unless a lab ``forward`` direction is given.
* :func:`angles_from_quaternions` -- segment orientations (T, 4) as unit quaternions
  (w, x, y, z), for a hinge chain: phi1 is the rotation of segment 1 about the hinge axis
  from its first valid orientation, phi2 the rotation of segment 2 relative to segment 1
  about the same axis (its *twist*, q = swing * twist).  The axis (segment-1 frame) is given
  or estimated as the principal direction of the relative rotations' rotation vectors.
* :func:`quaternions_on_grid` -- orientations of another clock onto a time base.
* :func:`angles_on_grid` -- angles of another clock onto a time base, gaps kept.
* :func:`kinematics` -- angles on a uniform grid -> the truth states (T, 6): angular
  velocity and acceleration by numerical differentiation and a zero-phase Butterworth
  low-pass (the simulator's :func:`limbkin.simulate.differentiate`).
* :func:`time_offset` -- the lag between two signals on one uniform grid by
  cross-correlation (normalised, with parabolic sub-sample refinement), e.g. measured
  accelerations against those the model predicts from the reference.

Gaps (NaN, invalid quaternions) shorter than ``max_gap`` samples are filled by linear
interpolation; longer gaps stay NaN, and :func:`fill_short_gaps` reports how many samples
it filled and how many it left missing.
"""
from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..model.kinematics import wrap_angle
from ..simulate.motion import LOWPASS_HZ, differentiate


def fill_short_gaps(x, max_gap: int):
    """Linear interpolation across NaN runs of at most ``max_gap`` samples (1D or per column).

    Returns (filled array, number of samples filled, number left missing).
    """
    x = np.array(x, float, copy=True)
    cols = x if x.ndim == 2 else x[:, None]
    filled = 0
    for c in range(cols.shape[1]):
        v = cols[:, c]
        bad = ~np.isfinite(v)
        if not bad.any() or bad.all():
            continue
        idx = np.arange(v.size)
        # runs of NaN
        edges = np.diff(np.concatenate([[0], bad.astype(int), [0]]))
        starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
        good = ~bad
        for s, e in zip(starts, ends):
            if e - s <= max_gap and s > 0 and e < v.size:
                v[s:e] = np.interp(idx[s:e], idx[good], v[good])
                filled += e - s
    left = int(np.sum(~np.isfinite(cols).all(axis=1)))
    return (cols if x.ndim == 2 else cols[:, 0]), filled, left


def _unit(v):
    n = np.linalg.norm(v)
    if not n > 0:
        raise InputError("a direction of zero length was given")
    return np.asarray(v, float) / n


def angles_from_markers(shoulder, elbow, wrist, vertical=(0.0, 0.0, 1.0), forward=None,
                        max_gap: int = 10):
    """(phi1, phi2, info) from marker trajectories (T, 3) in lab coordinates.

    ``vertical``: the lab's upward direction (default +z).  ``info`` holds the plane normal,
    its forward and downward directions, and the gap counts.
    """
    S, E, W = (np.asarray(a, float) for a in (shoulder, elbow, wrist))
    if not (S.shape == E.shape == W.shape) or S.ndim != 2 or S.shape[1] != 3:
        raise InputError("markers must be (T, 3) arrays of the same length")
    u1, u2 = E - S, W - E
    ok = np.all(np.isfinite(u1), axis=1) & np.all(np.isfinite(u2), axis=1)
    if ok.sum() < 3:
        raise InputError("markers: fewer than 3 samples where all three markers are visible")
    V = np.vstack([u1[ok], u2[ok]])
    _, vecs = np.linalg.eigh(V.T @ V)
    n = vecs[:, 0]                                   # smallest principal component: normal
    up = _unit(vertical)
    down = -(up - (up @ n) * n)
    if np.linalg.norm(down) < 1e-6:
        raise InputError("markers: the motion plane is horizontal; the vertical is not in it")
    down = _unit(down)
    fwd = np.cross(n, down)
    if forward is not None:
        f = _unit(forward)
        if f @ fwd < 0:
            fwd, n = -fwd, -n

    def ang(u):
        return np.arctan2(u @ fwd, u @ down)

    phi1 = ang(u1)
    phi2 = wrap_angle(ang(u2) - phi1)
    if forward is None and np.nanmean(phi2[ok]) < 0:   # the elbow bends forward
        fwd, n = -fwd, -n
        phi1, phi2 = -phi1, -phi2
    phi1 = np.where(ok, phi1, np.nan)
    phi2 = np.where(ok, phi2, np.nan)
    (phi1, f1, l1), (phi2, f2, l2) = fill_short_gaps(phi1, max_gap), fill_short_gaps(phi2, max_gap)
    return phi1, phi2, {"normal": n, "forward": fwd, "down": down, "filled": max(f1, f2),
                        "missing": max(l1, l2)}


# ---- quaternions -----------------------------------------------------------------------
def _qmul(a, b):
    w1, x1, y1, z1 = np.moveaxis(a, -1, 0)
    w2, x2, y2, z2 = np.moveaxis(b, -1, 0)
    return np.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
                     w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                     w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2], axis=-1)


def _qconj(q):
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def _valid_quaternions(q):
    q = np.asarray(q, float)
    if q.ndim != 2 or q.shape[1] != 4:
        raise InputError("quaternions must be (T, 4) arrays (w, x, y, z)")
    norm = np.linalg.norm(q, axis=1)
    ok = np.isfinite(norm) & (np.abs(norm - 1.0) < 0.1)
    out = np.where(ok[:, None], q / np.where(norm > 0, norm, 1.0)[:, None], np.nan)
    return out, ok


def twist_angle(q, axis):
    """Rotation angle of q about ``axis`` (its twist), wrapped to ]-pi, pi]."""
    return wrap_angle(2.0 * np.arctan2(q[:, 1:] @ axis, q[:, 0]))


def estimate_hinge_axis(rel):
    """Principal direction of the rotation vectors of relative rotations (T, 4)."""
    ok = np.all(np.isfinite(rel), axis=1)
    r = rel[ok]
    r = r * np.sign(r[:, :1] + 1e-300)
    ang = 2 * np.arctan2(np.linalg.norm(r[:, 1:], axis=1), r[:, 0])
    v = r[:, 1:] / np.maximum(np.linalg.norm(r[:, 1:], axis=1), 1e-12)[:, None] * ang[:, None]
    if len(v) < 3 or np.max(np.abs(ang)) < 1e-3:
        raise InputError("quaternions: too little relative rotation to estimate the hinge axis")
    _, vecs = np.linalg.eigh(v.T @ v)
    a = vecs[:, -1]
    return a if a[np.argmax(np.abs(a))] > 0 else -a


def quaternions_on_grid(t, q, grid):
    """Orientations (T, 4) interpolated componentwise onto ``grid`` after making the sequence
    sign-continuous (q and -q are the same rotation), then renormalised; grid points next to
    an invalid row stay invalid (NaN).  Puts two systems' orientations on one time base."""
    q = np.asarray(q, float)
    t = np.asarray(t, float)
    norm = np.linalg.norm(np.nan_to_num(q), axis=1)
    ok = np.isfinite(q).all(axis=1) & (np.abs(norm - 1.0) < 0.1)
    if ok.sum() < 2:
        raise InputError("quaternions: fewer than two valid orientations")
    qq = q[ok].copy()
    flip = np.concatenate([[False], np.einsum("ij,ij->i", qq[1:], qq[:-1]) < 0])
    qq *= np.where(np.cumsum(flip) % 2 == 1, -1.0, 1.0)[:, None]
    out = np.column_stack([np.interp(grid, t[ok], qq[:, k]) for k in range(4)])
    out /= np.linalg.norm(out, axis=1)[:, None]
    bad = np.interp(grid, t, (~ok).astype(float)) > 0
    out[bad | (grid < t[0]) | (grid > t[-1])] = np.nan
    return out


def angles_from_quaternions(q1, q2, axis=None, max_gap: int = 10):
    """(phi1, phi2, info) from segment orientations (T, 4) for a hinge chain (see module)."""
    q1, ok1 = _valid_quaternions(q1)
    q2, ok2 = _valid_quaternions(q2)
    if q1.shape != q2.shape:
        raise InputError("the two segments' quaternions must have the same number of samples")
    ok = ok1 & ok2
    if not ok.any():
        raise InputError("quaternions: no sample where both orientations are valid")
    k0 = int(np.argmax(ok))
    rel = _qmul(_qconj(q1), q2)                    # segment 2 in segment-1 frame
    rel0 = rel[k0]
    rel = _qmul(rel, _qconj(np.broadcast_to(rel0, rel.shape)))
    n = estimate_hinge_axis(rel) if axis is None else _unit(axis)
    # phi1: segment 1's rotation since the first valid sample, about the axis in the world
    r1 = _qmul(q1, _qconj(np.broadcast_to(q1[k0], q1.shape)))
    R0 = _qmul(_qmul(q1[k0], np.concatenate([[0.0], n])), _qconj(q1[k0]))[1:]
    phi1 = twist_angle(r1, R0)
    phi2 = twist_angle(rel, n)
    phi1 = np.where(ok, phi1, np.nan)
    phi2 = np.where(ok, phi2, np.nan)
    phi1, f1, l1 = fill_short_gaps(np.unwrap(np.nan_to_num(phi1, nan=0.0)) * np.where(ok, 1, np.nan), max_gap)
    phi2, f2, l2 = fill_short_gaps(np.unwrap(np.nan_to_num(phi2, nan=0.0)) * np.where(ok, 1, np.nan), max_gap)
    return wrap_angle(phi1), wrap_angle(phi2), {"axis": n, "invalid": int((~ok).sum()),
                                                "filled": max(f1, f2), "missing": max(l1, l2)}


def angles_on_grid(t, phi, grid):
    """An angle series (NaN = missing) interpolated onto ``grid`` without crossing the
    +-pi seam (interpolated unwrapped, returned wrapped); grid points beside a missing
    sample or outside ``t`` stay missing."""
    t, phi, grid = (np.asarray(a, float) for a in (t, phi, grid))
    ok = np.isfinite(phi)
    if ok.sum() < 2:
        return np.full(grid.shape, np.nan)
    out = np.interp(grid, t[ok], np.unwrap(phi[ok]))
    bad = (np.interp(grid, t, (~ok).astype(float)) > 0) | (grid < t[0]) | (grid > t[-1])
    return np.where(bad, np.nan, wrap_angle(out))


def kinematics(phi1, phi2, rate: float, cutoff_hz: float = LOWPASS_HZ):
    """Truth states (T, 6) from angles on a uniform grid (NaN samples stay NaN)."""
    out = np.full((len(phi1), 6), np.nan)
    for k, phi in ((0, phi1), (3, phi2)):
        phi = np.asarray(phi, float)
        ok = np.isfinite(phi)
        if ok.sum() < 20:
            continue
        un = np.unwrap(np.interp(np.arange(len(phi)), np.flatnonzero(ok), phi[ok]))
        om, al = differentiate(un, rate, cutoff_hz)
        out[:, k] = np.where(ok, wrap_angle(un), np.nan)
        out[:, k + 1] = np.where(ok, om, np.nan)
        out[:, k + 2] = np.where(ok, al, np.nan)
    return out


def time_offset(a, b, rate: float, max_lag_s: float):
    """Seconds by which ``b`` lags ``a`` (b(t) ~ a(t - offset)), by normalised
    cross-correlation over lags within +-max_lag_s; returns (offset, peak correlation)."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    m = int(round(max_lag_s * rate))
    best, best_r = 0, -np.inf
    rs = {}
    for lag in range(-m, m + 1):
        if lag >= 0:
            x, y = a[:len(a) - lag], b[lag:]
        else:
            x, y = a[-lag:], b[:len(b) + lag]
        ok = np.isfinite(x) & np.isfinite(y)
        if ok.sum() < 10:
            continue
        x, y = x[ok] - x[ok].mean(), y[ok] - y[ok].mean()
        r = float(x @ y / np.sqrt((x @ x) * (y @ y) + 1e-300))
        rs[lag] = r
        if r > best_r:
            best, best_r = lag, r
    if not rs:
        raise InputError("time_offset: the signals do not overlap")
    frac = 0.0
    if best - 1 in rs and best + 1 in rs:
        y0, y1, y2 = rs[best - 1], rs[best], rs[best + 1]
        den = y0 - 2 * y1 + y2
        frac = 0.5 * (y0 - y2) / den if den != 0 else 0.0
    return (best + frac) / rate, best_r
