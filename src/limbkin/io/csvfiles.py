"""The public file formats: recording, truth and estimate CSV.

Recording CSV
    Header row; first column ``time`` (s, finite, strictly increasing); then per sensor of
    the layout: accelerometer ``NAME_x``, ``NAME_y`` (m/s^2, specific force in the sensor's
    axes), gyroscope ``NAME`` (rad/s).  Column order after ``time`` is free.  An empty cell
    or ``nan`` marks a missing value: it is carried through (the estimators predict without
    that channel) and counted in the estimate's ``n_missing`` column.  Columns the layout
    does not use are reported and ignored.

Truth CSV
    ``time, phi1, omega1, alpha1, phi2, omega2, alpha2`` (rad, rad/s, rad/s^2).

Estimate CSV
    The truth columns, then ``phi1_sd ... alpha2_sd`` (standard deviations), then
    ``n_missing`` (observation channels missing at that sample); particle filters add
    ``ess`` (effective sample size) and ``resampled`` (0/1), and ``collapsed`` (0/1, every
    weight vanished).

Every problem is an :class:`~limbkin.errors.InputError` naming the file, row (1-based line
number in the file, header = line 1) and column.
"""
from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import InputError
from ..model.kinematics import STATE_NAMES

SD_NAMES = tuple(f"{c}_sd" for c in STATE_NAMES)


def _read_table(path) -> pd.DataFrame:
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: file not found")
    try:
        df = pd.read_csv(path, dtype=str, keep_default_na=False, skipinitialspace=True)
    except pd.errors.EmptyDataError:
        raise InputError(f"{path}: the file is empty (expected a header row and data rows)") from None
    except pd.errors.ParserError as e:
        raise InputError(f"{path}: not a valid CSV table ({e})") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text CSV file") from None
    with open(path, newline="") as fh:
        header = [c.strip() for c in next(csv.reader(fh), [])]
    seen = set()
    for c in header:
        if c in seen:
            raise InputError(f"{path}: column '{c}' appears more than once in the header")
        seen.add(c)
    df.columns = [str(c).strip() for c in df.columns]
    if len(df) == 0:
        raise InputError(f"{path}: no data rows after the header")
    return df


def parse_numbers(cells: pd.Series, path, column: str, first_row: int,
                  allow_missing: bool) -> np.ndarray:
    """Text cells (one column) as floats.  ``''``, ``nan``, ``na``, ``n/a`` are missing (NaN)
    if allowed; anything else unparsable, or infinite, is an error naming file, row
    (``first_row`` is the file line of the first cell) and ``column`` (its description)."""
    raw = cells.str.strip()
    vals = pd.to_numeric(raw, errors="coerce").to_numpy(float)
    empty = raw.str.lower().isin(["", "nan", "na", "n/a"]).to_numpy()
    for bad, what in ((np.isnan(vals) & ~empty, "expected a number"),
                      (np.isinf(vals), "expected a finite number"),
                      (empty if not allow_missing else np.zeros_like(empty), "value missing")):
        if bad.any():
            i = int(np.argmax(bad))
            got = "" if what == "value missing" else f", got {raw.iloc[i]!r}"
            raise InputError(f"{path}: row {i + first_row}, column {column}: {what}{got}")
    return vals


def check_increasing(t, path, column: str, first_row: int):
    """Time stamps must increase strictly; the error names the first offending row."""
    d = np.diff(t)
    if (d <= 0).any():
        i = int(np.argmax(d <= 0)) + 1
        raise InputError(f"{path}: row {i + first_row}, column {column}: time must increase "
                         f"strictly ({t[i]} follows {t[i - 1]})")


def _numeric(df: pd.DataFrame, col: str, path, allow_missing: bool) -> np.ndarray:
    return parse_numbers(df[col], path, f"'{col}'", 2, allow_missing)


def _time(df, path) -> np.ndarray:
    if df.columns[0] != "time":
        raise InputError(f"{path}: the first column must be 'time' (s), found '{df.columns[0]}'")
    t = _numeric(df, "time", path, allow_missing=False)
    check_increasing(t, path, "'time'", 2)
    return t


def read_recording(path, channels, warn=None):
    """Time (T,) and observations (T, m) ordered as ``channels``; NaN where missing."""
    warn = warn or (lambda msg: print(f"limbkin: warning: {msg}", file=sys.stderr))
    df = _read_table(path)
    t = _time(df, path)
    missing = [c for c in channels if c not in df.columns]
    if missing:
        raise InputError(f"{path}: column '{missing[0]}' missing: the layout expects "
                         f"{', '.join(channels)} (accelerometers NAME_x, NAME_y in m/s^2, "
                         "gyroscopes NAME in rad/s)")
    extra = [c for c in df.columns[1:] if c not in channels]
    if extra:
        warn(f"{path}: columns not in the layout are ignored: {', '.join(extra)}")
    Z = np.column_stack([_numeric(df, c, path, allow_missing=True) for c in channels])
    n_miss = int(np.isnan(Z).sum())
    if n_miss:
        rows = int(np.isnan(Z).any(axis=1).sum())
        warn(f"{path}: {n_miss} missing values in {rows} rows: those channels are skipped "
             "there and the rows flagged in the output (n_missing)")
    return t, Z


def read_states(path, with_sd=False):
    """A truth or estimate CSV: time (T,), states (T, 6) and, if asked, sds (T, 6) or None."""
    df = _read_table(path)
    t = _time(df, path)
    for c in STATE_NAMES:
        if c not in df.columns:
            raise InputError(f"{path}: column '{c}' missing: expected time, {', '.join(STATE_NAMES)}")
    X = np.column_stack([_numeric(df, c, path, allow_missing=True) for c in STATE_NAMES])
    sd = None
    if with_sd and all(c in df.columns for c in SD_NAMES):
        sd = np.column_stack([_numeric(df, c, path, allow_missing=True) for c in SD_NAMES])
    return t, X, sd


def read_initial_state(path) -> np.ndarray:
    """First row of a truth CSV, as the initial state x0 (for ``--init-from``)."""
    _, X, _ = read_states(path)
    if not np.all(np.isfinite(X[0])):
        raise InputError(f"{path}: row 2 (the first data row) must hold six finite states")
    return X[0]


def _write(path, df: pd.DataFrame):
    path = Path(path)
    if path.parent and not path.parent.exists():
        raise InputError(f"{path}: folder {path.parent} does not exist")
    df.to_csv(path, index=False, float_format="%.9g")


def write_recording(path, time, Z, channels):
    df = pd.DataFrame(np.asarray(Z), columns=list(channels))
    df.insert(0, "time", np.asarray(time))
    _write(path, df)


def write_truth(path, time, X):
    df = pd.DataFrame(np.asarray(X), columns=list(STATE_NAMES))
    df.insert(0, "time", np.asarray(time))
    _write(path, df)


def estimate_frame(result) -> pd.DataFrame:
    df = pd.DataFrame(result.mean, columns=list(STATE_NAMES))
    df.insert(0, "time", result.time)
    for c, col in zip(SD_NAMES, result.sd.T):
        df[c] = col
    df["n_missing"] = result.n_missing
    if result.is_particle:
        df["ess"] = result.ess
        df["resampled"] = result.resampled.astype(int)
        df["collapsed"] = result.collapsed.astype(int)
    if result.minor_mode is not None:     # RBPF: mass of a second upper-arm-angle mode
        df["minor_mode"] = result.minor_mode
    if result.regime_probs is not None:   # jump-Markov models: P(regime k) per link
        for i, link in enumerate(("upper", "forearm")):
            for k in range(result.regime_probs.shape[2]):
                df[f"p_regime{k}_{link}"] = result.regime_probs[:, i, k]
    return df


def write_estimate(path, result):
    _write(path, estimate_frame(result))
