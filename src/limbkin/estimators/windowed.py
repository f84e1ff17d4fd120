"""Long recordings in windows: bounded memory for the offline methods.

The offline smoothers keep the whole recording's history (the RBPF's regime paths, the
smoother's per-sample 6 x 6 matrices): ``map-smoother`` needs some 100 MiB per minute of
50 Hz recording, so a day of monitoring does not fit in memory at once.  Here a recording
is cut into *core* windows of ``window_s`` seconds (from its first time stamp); each is
estimated with ``overlap_s`` seconds of the recording added on either side (where there
are any), and only the core's rows are kept, so every sample is estimated exactly once and
none is dropped.  The overlap lets each run settle before its core begins and see past its
end (a smoother's estimate near the end of its data is a filter's).

Window k runs with seed ``seed + k``; the first starts from ``x0`` (if given), the others
from the default prior (no ground truth): windows are independent, so a lost track in one
does not carry into the next.  Peak memory is that of one window.  Same seed, same output.
"""
from __future__ import annotations

import numpy as np

from ..errors import InputError
from .results import FilterResult


def window_slices(time, window_s: float, overlap_s: float):
    """[(run, keep)] index slices: ``run`` the samples a window is estimated on, ``keep``
    its core (the rows kept, as positions into the whole recording)."""
    if not window_s > 0:
        raise InputError(f"window: expected a positive number of seconds, got {window_s}")
    if not overlap_s >= 0:
        raise InputError(f"window overlap: expected zero or more seconds, got {overlap_s}")
    t = np.asarray(time, float)
    core = np.floor((t - t[0]) / window_s).astype(np.int64)
    out = []
    starts = np.flatnonzero(np.diff(core, prepend=-1))          # first sample of each core
    ends = np.append(starts[1:], len(t))
    for lo, hi in zip(starts, ends):
        run_lo = int(np.searchsorted(t, t[lo] - overlap_s, side="left"))
        run_hi = int(np.searchsorted(t, t[hi - 1] + overlap_s, side="right"))
        out.append((slice(run_lo, run_hi), slice(int(lo), int(hi))))
    return out


def stitch(method: str, time, parts) -> FilterResult:
    """One FilterResult from [(FilterResult of a run, run slice, keep slice)]."""
    def rows(name):
        arrs = [getattr(r, name) for r, _, _ in parts]
        if any(a is None for a in arrs):
            return None
        return np.concatenate([a[k.start - run.start:k.stop - run.start]
                               for a, (_, run, k) in zip(arrs, parts)])

    first = parts[0][0]
    return FilterResult(method=method, time=np.asarray(time, float), mean=rows("mean"),
                        cov=rows("cov"), ess=rows("ess"), resampled=rows("resampled"),
                        loglik_increments=rows("loglik_increments"), n_missing=rows("n_missing"),
                        collapsed=rows("collapsed"), n_particles=first.n_particles,
                        regime_probs=rows("regime_probs"), minor_mode=rows("minor_mode"))


def estimate_windowed(run, time, Z, *, window_s: float, overlap_s: float = 10.0, seed: int = 0,
                      x0=None) -> FilterResult:
    """Estimate a recording window by window (module doc).

    ``run(time, Z, seed, x0)`` estimates one stretch and returns its FilterResult.
    """
    time, Z = np.asarray(time, float), np.asarray(Z, float)
    parts = [(run(time[rs], Z[rs], seed + k, x0 if k == 0 else None), rs, ks)
             for k, (rs, ks) in enumerate(window_slices(time, window_s, overlap_s))]
    return stitch(parts[0][0].method, time, parts)
