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
    ``n_missing`` (observation channels not used at that sample: missing, saturated or
    rejected); particle filters add ``ess`` (effective sample size) and ``resampled``
    (0/1), and ``collapsed`` (0/1, every weight vanished).  The health columns
    (:mod:`limbkin.health`): ``nis`` (window normalised innovation squared per channel,
    about 1 or less when the bands are honest), ``flags`` (the bits of
    ``limbkin.health.FLAG_BITS``), ``restart`` (0/1, first sample after a time gap:
    estimated afresh from the prior), ``saturated`` and ``rejected`` (channels clipped at
    the sensor's range, or impossible / stuck, not used), ``diverged`` (0/1, the window NIS
    beyond its chi-square 99.9 % quantile), ``floored`` (0/1, a sigma lifted to the floor),
    ``jump`` (0/1, the method's angle moved further than the bounds allow in one step: the
    report moves at the limit, the rest added to the variance)
    and, for particle methods, ``degenerate`` (0/1, ESS below 5 particles).

Every problem is an :class:`~limbkin.errors.InputError` naming the file, row (1-based line
number in the file, header = line 1) and column.
"""
from __future__ import annotations

import csv
import io
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import InputError
from ..model.kinematics import STATE_NAMES

SD_NAMES = tuple(f"{c}_sd" for c in STATE_NAMES)


#: the largest magnitude of a raw export's reading (m/s^2, rad/s; 10^4 g): beyond it no sensor
#: reads, and the mapping's rotation and resampling would overflow (a recording CSV's
#: readings are carried instead, and the health screening rejects them)
READING_LIMIT = 1e5
#: the largest magnitude of a time stamp (s; about 317 years): beyond it the time is not in
#: seconds, and the steps' arithmetic would overflow
TIME_LIMIT = 1e10


def read_rows(path, delimiter=","):
    """The cells of every row of a delimited text file (UTF-8, an optional BOM), blank lines
    included: row ``k`` is file line ``k + 1`` (a cell never holds a line break).  Cells keep
    their text but for leading blanks.  Every problem is an :class:`InputError` naming the
    file (and the line)."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: file not found")
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text file (expected UTF-8 text)") from None
    except OSError as e:
        raise InputError(f"{path}: cannot read ({e.strerror or e})") from None

    def reader():
        return csv.reader(io.StringIO(text, newline=""), delimiter=delimiter, skipinitialspace=True,
                          strict=True)
    try:
        rows = list(reader())
    except csv.Error as e:    # again row by row, for the line where the bad row starts
        err, r, line = e, reader(), 1
        try:
            for _ in r:
                line = r.line_num + 1
        except csv.Error as e2:
            err = e2
        raise InputError(f"{path}: row {line}: not a valid CSV row ({err})") from None
    if '"' in text:     # only a quoted cell can hold a line break
        for k, cells in enumerate(rows):
            if any("\n" in c or "\r" in c for c in cells):
                raise InputError(f"{path}: row {k + 1}: a quoted cell runs over several lines "
                                 "(a quote not closed?)")
    return rows


def is_blank(cells) -> bool:
    """A blank line (or one of blanks only): no sample, skipped."""
    return len(cells) <= 1 and not "".join(cells).strip()


def _read_table(path):
    """({column name: its cells as text}, in the header's order; the file line of each row)."""
    rows = read_rows(path)
    lengths = np.fromiter(map(len, rows), int, len(rows))
    holds = np.ones(len(rows), bool)      # the rows that hold cells (not blank)
    holds[[k for k in np.flatnonzero(lengths <= 1) if is_blank(rows[k])]] = False
    keep = np.flatnonzero(holds)
    if not keep.size:
        raise InputError(f"{path}: the file is empty (expected a header row and data rows)")
    header = [c.strip() for c in rows[keep[0]]]
    seen = set()
    for c in header:
        if c in seen:
            raise InputError(f"{path}: column {c!r} appears more than once in the header")
        seen.add(c)
    data = [rows[k] for k in keep[1:].tolist()]
    if not data:
        raise InputError(f"{path}: no data rows after the header")
    short_long = np.flatnonzero(np.fromiter(map(len, data), int, len(data)) != len(header))
    if short_long.size:
        k = short_long[0]
        raise InputError(f"{path}: row {keep[k + 1] + 1}: {len(data[k])} cells, but the header has "
                         f"{len(header)} columns (a missing value is an empty cell)")
    return dict(zip(header, zip(*data))), keep[1:] + 1


def _row(first_row, i: int) -> int:
    return int(first_row[i]) if np.ndim(first_row) else i + first_row


MISSING = frozenset({"", "nan", "na", "n/a"})


def parse_numbers(cells, path, column: str, first_row, allow_missing: bool) -> np.ndarray:
    """Text cells (one column, a sequence of str) as floats.  ``''``, ``nan``, ``na``,
    ``n/a`` are missing (NaN) if allowed; anything else unparsable, or infinite, is an error
    naming file, row (``first_row``: the file line of the first cell, or an array of every
    cell's line) and ``column`` (its description)."""
    raw = list(cells)
    vals = pd.to_numeric(pd.Series(raw, dtype=object), errors="coerce").to_numpy(float)
    empty = np.zeros(len(raw), bool)
    nan = np.flatnonzero(np.isnan(vals))
    empty[nan] = [raw[i].strip().lower() in MISSING for i in nan]
    for bad, what in ((np.isnan(vals) & ~empty, "expected a number"),
                      (np.isinf(vals), "expected a finite number"),
                      (empty if not allow_missing else np.zeros_like(empty), "value missing")):
        if bad.any():
            i = int(np.argmax(bad))
            got = "" if what == "value missing" else f", got {raw[i].strip()!r}"
            raise InputError(f"{path}: row {_row(first_row, i)}, column {column}: {what}{got}")
    return vals


def check_range(vals, path, column: str, first_row, limit: float, what: str):
    """Every finite value within +-``limit``; the error names the first row beyond it."""
    bad = np.abs(np.asarray(vals, float)) > limit
    if bad.any():
        i = int(np.argmax(bad))
        raise InputError(f"{path}: row {_row(first_row, i)}, column {column}: expected {what} of "
                         f"magnitude at most {limit:g}, got {vals[i]:g}")


def check_increasing(t, path, column: str, first_row):
    """Time stamps must increase strictly; the error names the first offending row."""
    d = np.diff(t)
    if (d <= 0).any():
        i = int(np.argmax(d <= 0)) + 1
        raise InputError(f"{path}: row {_row(first_row, i)}, column {column}: time must increase "
                         f"strictly ({t[i]} follows {t[i - 1]})")


def _numeric(table: dict, col: str, path, rows, allow_missing: bool, limit=None) -> np.ndarray:
    vals = parse_numbers(table[col], path, f"'{col}'", rows, allow_missing)
    if limit:
        check_range(vals, path, f"'{col}'", rows, *limit)
    return vals


def _time(table, path, rows) -> np.ndarray:
    first = next(iter(table))
    if first != "time":
        raise InputError(f"{path}: the first column must be 'time' (s), found {first!r}")
    t = _numeric(table, "time", path, rows, allow_missing=False, limit=(TIME_LIMIT, "a time in s"))
    check_increasing(t, path, "'time'", rows)
    return t


#: the missing-value spellings the fast reader knows (the strict one compares any case)
_FAST_MISSING = ["", "nan", "NaN", "NAN", "Nan", "na", "NA", "Na", "n/a", "N/A", "N/a", "n/A"]


def _fast_recording(path, channels):
    """(header, time, Z) of a recording CSV through pyarrow's parser, or None wherever the
    file is not plainly well formed (a duplicate or missing column, a cell it cannot read
    as a number, a short or long row, an infinite value, a bad time column, ...): then
    :func:`read_recording` reads it with the strict reader, whose message names the row.
    Why: the strict reader holds every cell as text (some 700 bytes per sample of a 7-column
    file), pyarrow the numbers only; where both read a file they give the same floats."""
    import pyarrow as pa
    import pyarrow.csv as pacsv

    try:
        with open(path, "rb") as f:
            head = f.readline(1 << 16).decode("utf-8-sig").strip()
    except (OSError, UnicodeDecodeError):
        return None
    header = [c.strip() for c in head.split(",")]
    if (not header or header[0] != "time" or len(set(header)) != len(header) or '"' in head
            or any(c not in header for c in channels)):
        return None
    cols = ["time", *channels]
    try:
        table = pacsv.read_csv(
            path, read_options=pacsv.ReadOptions(column_names=header, skip_rows=1),
            parse_options=pacsv.ParseOptions(newlines_in_values=False),
            convert_options=pacsv.ConvertOptions(   # other columns as text: UTF-8 checked
                column_types={c: pa.float64() if c in cols else pa.string() for c in header},
                null_values=_FAST_MISSING, quoted_strings_can_be_null=True))
    except (pa.ArrowException, OSError, UnicodeDecodeError):
        return None
    if table.num_rows == 0:
        return None
    t = table.column("time").to_numpy(zero_copy_only=False).astype(float)
    Z = np.column_stack([table.column(c).to_numpy(zero_copy_only=False).astype(float)
                         for c in channels])
    del table
    if (not np.all(np.isfinite(t)) or np.any(np.abs(t) > TIME_LIMIT) or np.any(np.diff(t) <= 0)
            or np.isinf(Z).any()):
        return None
    return header, t, Z


def read_recording(path, channels, warn=None):
    """Time (T,) and observations (T, m) ordered as ``channels``; NaN where missing.  A
    plainly well-formed file is read by pyarrow (:func:`_fast_recording`), anything else by
    the strict reader, which names the file, row and column of the problem."""
    warn = warn or (lambda msg: print(f"limbkin: warning: {msg}", file=sys.stderr))
    fast = _fast_recording(path, channels)
    if fast is not None:
        header, t, Z = fast
    else:
        t, Z, header = _strict_recording(path, channels)
    extra = [c for c in header[1:] if c not in channels]
    if extra:   # warnings after every check: an error comes alone
        warn(f"{path}: columns not in the layout are ignored: {', '.join(extra)}")
    n_miss = int(np.isnan(Z).sum())
    if n_miss:
        rows = int(np.isnan(Z).any(axis=1).sum())
        warn(f"{path}: {n_miss} missing values in {rows} rows: those channels are skipped "
             "there and the rows flagged in the output (n_missing)")
    return t, Z


def _strict_recording(path, channels):
    """:func:`read_recording`'s reading by the strict reader: (time, Z, header)."""
    table, rows = _read_table(path)
    t = _time(table, path, rows)
    missing = [c for c in channels if c not in table]
    if missing:
        raise InputError(f"{path}: column '{missing[0]}' missing: the layout expects "
                         f"{', '.join(channels)} (accelerometers NAME_x, NAME_y in m/s^2, "
                         "gyroscopes NAME in rad/s)")
    # a finite reading beyond any sensor's range is carried: the health screening flags it
    # 'rejected' and no estimator uses it (limbkin.health.screening)
    Z = np.column_stack([_numeric(table, c, path, rows, allow_missing=True) for c in channels])
    return t, Z, list(table)


def read_states(path, with_sd=False):
    """A truth or estimate CSV: time (T,), states (T, 6) and, if asked, sds (T, 6) or None."""
    table, rows = _read_table(path)
    t = _time(table, path, rows)
    for c in STATE_NAMES:
        if c not in table:
            raise InputError(f"{path}: column '{c}' missing: expected time, {', '.join(STATE_NAMES)}")
    X = np.column_stack([_numeric(table, c, path, rows, allow_missing=True) for c in STATE_NAMES])
    sd = None
    if with_sd and all(c in table for c in SD_NAMES):
        sd = np.column_stack([_numeric(table, c, path, rows, allow_missing=True) for c in SD_NAMES])
    return t, X, sd


def read_initial_state(path) -> np.ndarray:
    """First row of a truth CSV, as the initial state x0 (for ``--init-from``)."""
    _, X, _ = read_states(path)
    if not np.all(np.isfinite(X[0])):
        raise InputError(f"{path}: row 2 (the first data row) must hold six finite states")
    return X[0]


#: significant digits of the written floats, and the time column's resolution (s) kept
#: whatever its magnitude (UNIX seconds need 16 digits for microseconds)
DIGITS, TIME_RESOLUTION = 9, 1e-6


def _digits(time) -> int:
    """Significant digits for a frame whose time column is ``time``: ``DIGITS``, or more
    where the times are so large that 9 digits would lose ``TIME_RESOLUTION`` (a recording
    stamped in UNIX seconds written with 9 digits has 10 s steps)."""
    t = np.asarray(time, float)
    t = t[np.isfinite(t)]
    top = float(np.max(np.abs(t))) if t.size else 0.0
    if top <= 0.0:
        return DIGITS
    need = int(np.floor(np.log10(top))) + 1 - int(np.floor(np.log10(TIME_RESOLUTION)))
    return int(min(17, max(DIGITS, need)))


def _write(path, df: pd.DataFrame):
    path = Path(path)
    if path.parent and not path.parent.exists():
        raise InputError(f"{path}: folder {path.parent} does not exist")
    digits = _digits(df["time"]) if "time" in df.columns else DIGITS
    df.to_csv(path, index=False, float_format=f"%.{digits}g")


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
    h = result.health
    if h is not None:                     # limbkin.health: window NIS and the flags
        df["nis"] = h.nis
        df["flags"] = h.flags
        for name in ("restart", "saturated", "rejected", "diverged", "floored", "jump"):
            df[name] = np.asarray(getattr(h, name)).astype(int)
        if result.is_particle:
            df["degenerate"] = h.degenerate.astype(int)
    if result.minor_mode is not None:     # RBPF: mass of a second upper-arm-angle mode
        df["minor_mode"] = result.minor_mode
    if result.regime_probs is not None:   # jump-Markov models: P(regime k) per link
        for i, link in enumerate(("upper", "forearm")):
            for k in range(result.regime_probs.shape[2]):
                df[f"p_regime{k}_{link}"] = result.regime_probs[:, i, k]
    return df


def write_estimate(path, result):
    _write(path, estimate_frame(result))
