"""Irregular, sample-and-hold recordings onto one uniform time base, with nothing hidden.

Real exports often log a sensor on another system's clock: each row repeats the sensor's
last value until a new one arrives (sample-and-hold), the clock is irregular, and rows can
be missing or invalid.  The estimators need one value per channel on a uniform grid, with
missing values marked.  This module provides the two generic steps:

1. :func:`update_instants` -- the rows at which a sensor's value really changed (a new
   sample): row 0, and every row where any of the sensor's channels differs from the row
   before.  A sensor's channels (e.g. x, y, z of one accelerometer) are judged together, so
   a value that happens to repeat on one axis does not hide a sample.  Rows holding a
   non-finite value are invalid: they are never update instants and never interpolated
   from.  The time of a sample is the time of the row where it first appears.
2. :func:`to_uniform` -- linear interpolation of the samples onto a uniform grid, marking as
   missing (NaN) every grid point farther than ``max_gap`` seconds from the nearest sample
   on either side, and every grid point outside the recording.

Both return counts of what they found or changed (a :class:`RepairReport`), so a caller
can print and save a summary: nothing is dropped silently.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..errors import InputError


@dataclass(frozen=True)
class RepairReport:
    rows: int                 # rows in the source
    invalid_rows: int         # rows with a non-finite value in one of the channels
    samples: int              # distinct samples (update instants)
    median_interval_s: float  # median time between samples: the sensor's real period
    max_interval_s: float     # longest time between consecutive samples
    grid_points: int          # points of the uniform grid
    grid_missing: int         # grid points marked missing (gaps, outside the recording)

    def as_dict(self):
        return asdict(self)

    def summary(self, name="sensor") -> str:
        return (f"{name}: {self.rows} rows, {self.invalid_rows} invalid, {self.samples} real samples "
                f"(median period {self.median_interval_s * 1e3:.1f} ms, longest "
                f"{self.max_interval_s * 1e3:.1f} ms); {self.grid_points} grid points, "
                f"{self.grid_missing} marked missing")


def update_instants(values) -> np.ndarray:
    """Row indices (sorted) where a sensor's value is new; see the module notes."""
    V = np.asarray(values, float)
    if V.ndim == 1:
        V = V[:, None]
    valid = np.all(np.isfinite(V), axis=1)
    rows = np.flatnonzero(valid)
    if rows.size == 0:
        return rows
    Vv = V[rows]
    changed = np.any(Vv[1:] != Vv[:-1], axis=1)
    return np.concatenate([rows[:1], rows[1:][changed]])


def uniform_grid(t0: float, t1: float, rate: float) -> np.ndarray:
    """Times t0, t0 + 1/rate, ... <= t1."""
    if not rate > 0:
        raise InputError(f"rate: expected a positive number of samples per second, got {rate}")
    n = int(np.floor((t1 - t0) * rate + 1e-9)) + 1
    # never past t1 (round-off in t0 + k / rate would put the last point 1e-15 s after it)
    return np.minimum(t0 + np.arange(n) / rate, t1)


def to_uniform(time, values, grid, max_gap: float, holds: bool = True):
    """Samples of a sensor interpolated onto ``grid``; (values (G, k), report).

    ``max_gap`` (s): a grid point needs a sample within that distance on both sides, else it
    is missing (NaN).  Choose it from the sensor's period, e.g. 2.5 periods.  ``holds``: the
    rows are sample-and-hold (only rows where the value changes are samples); with False
    every valid row is a sample (e.g. a recording already on its own uniform grid).
    """
    t = np.asarray(time, float)
    V = np.asarray(values, float)
    squeeze = V.ndim == 1
    if squeeze:
        V = V[:, None]
    if t.shape[0] != V.shape[0]:
        raise InputError("time and values must have one row each per sample")
    if np.any(np.diff(t) <= 0):
        i = int(np.argmax(np.diff(t) <= 0)) + 1
        raise InputError(f"time must increase strictly: row {i} ({t[i]}) follows {t[i - 1]}")
    grid = np.asarray(grid, float)
    idx = update_instants(V) if holds else np.flatnonzero(np.all(np.isfinite(V), axis=1))
    invalid = int(np.sum(~np.all(np.isfinite(V), axis=1)))
    out = np.full((grid.size, V.shape[1]), np.nan)
    if idx.size >= 2:
        ts = t[idx]
        for c in range(V.shape[1]):
            out[:, c] = np.interp(grid, ts, V[idx, c])
        right = np.searchsorted(ts, grid, side="left")
        inside = (grid >= ts[0]) & (grid <= ts[-1])
        r = np.clip(right, 1, ts.size - 1)
        bracket = ts[r] - ts[r - 1]
        exact = np.isin(grid, ts)
        ok = inside & ((bracket <= max_gap) | exact)
        out[~ok] = np.nan
        d = np.diff(ts)
        med, mx = float(np.median(d)), float(np.max(d))
    else:
        med = mx = float("nan")
    report = RepairReport(rows=int(t.size), invalid_rows=invalid, samples=int(idx.size),
                          median_interval_s=med, max_interval_s=mx, grid_points=int(grid.size),
                          grid_missing=int(np.isnan(out).any(axis=1).sum()))
    return (out[:, 0] if squeeze else out), report
