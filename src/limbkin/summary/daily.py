"""One row per wearer and day from a batch output folder (``limbkin summarize``).

The input is the Parquet dataset ``limbkin batch`` writes::

    OUT/wearer=<ID>/day=<YYYY-MM-DD>/part-*.parquet     (time, utc, the states, their _sd,
    OUT/manifest.json                                   n_missing, flags, nis)

Each wearer-day's parts are joined and ordered by time (a repeated time stamp is kept
once).  Its nominal step dt is the median step; a step longer than 2.5 dt is a break of the
time base.  Only the confident samples (:func:`limbkin.summary.metrics.confident`: phi1_sd
and phi2_sd at most ``sd_threshold``, no flag but the benign ones) enter the metrics of
:mod:`limbkin.summary.metrics`; each sample stands for dt of time.  Every metric is computed
on the estimate (the reported value) and on ``draws`` trajectories sampled from its bands
(:mod:`limbkin.summary.bands`); ``<metric>_sd`` is the sample standard deviation over the
draws.  The draws of a wearer-day come from ``SeedSequence([seed, crc32(wearer), day])``,
so the same folder and seed give the same table in any order.

Bilateral wearers: the wearer IDs ``<person>-L`` and ``<person>-R`` are the left and right
arm of one person; on a day both have, both rows carry the use ratio and magnitude ratio
(:func:`limbkin.summary.metrics.bilateral`) of the non-dominant arm to the ``dominant``
one, draw k of one arm paired with draw k of the other.

Bad input (no such folder, no partitions, an unreadable part, a missing or mistyped column,
no confident sample anywhere) raises :class:`~limbkin.errors.InputError` naming the file
and column.
"""
from __future__ import annotations

import datetime as _dt
import json
import re
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..health.monitor import FLAG_BITS
from .bands import ar1, correlation
from .metrics import METRICS, SummarySettings, bilateral, confident, day_metrics, make_epochs

#: the columns read from each part (the batch output has more: alpha1, alpha2, their sd,
#: n_missing, nis)
USED = ("time", "utc", "phi1", "omega1", "phi2", "omega2",
        "phi1_sd", "omega1_sd", "phi2_sd", "omega2_sd", "flags")
GAP_STEPS = 2.5
BILATERAL = ("use_ratio", "magnitude_ratio")
SIDE = re.compile(r"^(?P<person>.+)-(?P<side>[LR])$")


@dataclass(frozen=True)
class Partition:
    """One wearer-day of the dataset: its ``wearer`` ID, ``day`` and part files."""

    wearer: str
    day: _dt.date
    files: tuple


def partitions(out: Path) -> list[Partition]:
    """The wearer-days under ``out``, sorted by wearer and day."""
    out = Path(out)
    if not out.is_dir():
        raise InputError(f"{out}: no such folder (expected a `limbkin batch` output folder)")
    found = []
    for wd in sorted(out.glob("wearer=*")):
        if not wd.is_dir():
            continue
        wearer = wd.name[len("wearer="):]
        if not wearer:
            raise InputError(f"{wd}: empty wearer ID (expected wearer=<ID>)")
        for dd in sorted(wd.glob("day=*")):
            text = dd.name[len("day="):]
            try:
                day = _dt.date.fromisoformat(text)
            except ValueError:
                raise InputError(f"{dd}: day {text!r} is not a date (expected day=YYYY-MM-DD)") from None
            files = tuple(sorted(dd.glob("part-*.parquet")))
            if files:
                found.append(Partition(wearer, day, files))
    if not found:
        raise InputError(f"{out}: no wearer=<ID>/day=<YYYY-MM-DD>/part-*.parquet files "
                         "(expected a `limbkin batch` output folder)")
    return found


def manifest(out: Path) -> dict:
    """The method and layout of ``out/manifest.json`` (empty when there is none)."""
    path = Path(out) / "manifest.json"
    if not path.exists():
        return {}
    try:
        m = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(m, dict):
        raise InputError(f"{path}: expected a JSON object")
    return {k: str(m[k]) for k in ("method", "layout") if m.get(k) is not None}


def read_part(path: Path) -> dict:
    """The :data:`USED` columns of one part as numpy arrays (utc as int64 ns)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        schema = pq.read_schema(path)
    except (pa.ArrowInvalid, OSError) as e:
        raise InputError(f"{path}: not a readable Parquet file ({e})") from None
    for c in USED:
        if c not in schema.names:
            raise InputError(f"{path}: missing column {c!r} (a `limbkin batch` part has "
                             f"{', '.join(USED)}, ...)")
    table = pq.read_table(path, columns=list(USED))
    cols = {}
    for c in USED:
        typ = table.schema.field(c).type
        arr = table.column(c)
        if c == "utc":
            if not pa.types.is_timestamp(typ):
                raise InputError(f"{path}: column 'utc' is {typ}, expected timestamp[ns, tz=UTC]")
            arr = arr.cast(pa.timestamp("ns", tz=typ.tz))
            cols[c] = arr.cast(pa.int64()).to_numpy(zero_copy_only=False)
        elif c == "flags":
            if not pa.types.is_integer(typ):
                raise InputError(f"{path}: column 'flags' is {typ}, expected int64 flag bits")
            cols[c] = arr.fill_null(0).to_numpy(zero_copy_only=False).astype(np.int64)
        else:
            if not (pa.types.is_floating(typ) or pa.types.is_integer(typ)):
                raise InputError(f"{path}: column {c!r} is {typ}, expected float64")
            cols[c] = np.asarray(arr.to_numpy(zero_copy_only=False), float)
    if len(cols["time"]) and table.column("utc").null_count:
        raise InputError(f"{path}: column 'utc' has empty cells")
    return cols


def read_day(p: Partition) -> dict:
    """The wearer-day's parts joined, time-ordered, each time stamp once."""
    parts = [read_part(f) for f in p.files]
    cols = {c: np.concatenate([q[c] for q in parts]) for c in USED}
    if not np.isfinite(cols["time"]).all():
        raise InputError(f"{p.files[0].parent}: column 'time' has empty or non-finite cells")
    order = np.argsort(cols["time"], kind="stable")
    t = cols["time"][order]
    keep = np.r_[True, np.diff(t) > 0]
    return {c: v[order][keep] for c, v in cols.items()}


def _seed(s: SummarySettings, wearer: str, day: _dt.date) -> np.random.SeedSequence:
    return np.random.SeedSequence([s.seed, zlib.crc32(wearer.encode()), day.toordinal()])


def excluding_bits(s: SummarySettings) -> int:
    """The flag bits that keep a sample out of the summaries: every flag of
    :data:`FLAG_BITS` but ``s.benign_flags``."""
    bad = 0
    for name, bit in FLAG_BITS.items():
        if name not in s.benign_flags:
            bad |= bit
    return bad


def summarize_day(cols: dict, s: SummarySettings, rng: np.random.Generator):
    """The metrics of one wearer-day (``cols``: :data:`USED` arrays, time-ordered).

    Returns (row, epochs): ``row`` holds each metric of :data:`~limbkin.summary.metrics.METRICS`,
    its ``_sd`` over the draws, n_samples, n_confident and n_flagged_<flag>; ``epochs`` the
    per-trajectory epoch arrays for :func:`~limbkin.summary.metrics.bilateral` (the estimate
    first, then each draw), None without confident samples."""
    t = cols["time"]
    n = len(t)
    row = {"n_samples": n}
    for name, bit in FLAG_BITS.items():
        row[f"n_flagged_{name}"] = int(np.count_nonzero(cols["flags"] & bit))
    steps = np.diff(t)
    dt = float(np.median(steps)) if n > 1 else np.nan
    bad = excluding_bits(s)
    finite = np.ones(n, bool)
    for c in ("phi1", "phi2", "omega1", "omega2"):
        finite &= np.isfinite(cols[c])
    conf = confident(cols["phi1_sd"], cols["phi2_sd"], cols["flags"], finite, s.sd_threshold, bad)
    if not np.isfinite(dt):
        conf[:] = False
    row["n_confident"] = int(np.count_nonzero(conf))
    row["dt_s"] = dt
    empty = {m: np.nan for m in METRICS} | {f"{m}_sd": np.nan for m in METRICS}
    if not conf.any():
        return row | empty, None

    tbreak = np.r_[True, steps > GAP_STEPS * dt]
    starts = np.flatnonzero(tbreak)
    idx = np.flatnonzero(conf)
    brk = np.r_[True, (np.diff(idx) > 1) | tbreak[idx[1:]]]
    ep = make_epochs(cols["utc"][idx], dt, s.epoch_s)
    values = {c: cols[c][idx] for c in ("phi1", "phi2", "omega1", "omega2")}
    sds = {c: cols[f"{c}_sd"][idx] for c in ("phi1", "phi2", "omega1", "omega2")}

    est, speed, active = day_metrics(values["phi1"], values["phi2"], values["omega1"],
                                     values["omega2"], brk, dt, ep, s)
    epochs = [(ep.key, ep.valid, speed, active)]
    rho = correlation(dt, s.corr_time_s)
    drawn = {m: [] for m in METRICS}
    for _ in range(s.draws):
        e = ar1(rng, 4, n, starts, rho)[:, idx]
        x = {c: values[c] + np.nan_to_num(sds[c]) * e[j] for j, c in enumerate(values)}
        m, sp, ac = day_metrics(x["phi1"], x["phi2"], x["omega1"], x["omega2"], brk, dt, ep, s)
        for k in METRICS:
            drawn[k].append(m[k])
        epochs.append((ep.key, ep.valid, sp, ac))
    for k in METRICS:
        row[k], row[f"{k}_sd"] = corrected(est[k], drawn[k])
    return row, epochs


def corrected(value: float, draws) -> tuple[float, float]:
    """A metric's reported value and sd from its value m(x) on the estimate and m(x_k) on
    the K draws.

    The draws scatter the trajectory around the estimate as the estimate's errors scatter
    it around the truth.  A linear metric (a mean) is then off the truth by about the
    draws' spread, sd_k m(x_k).  A nonlinear one is also shifted: the noise widens a day's
    distribution of angles, spreads a perfectly still hold over a band of angles, adds
    speed to a still arm.  The same shift happens again from the estimate to the draws,
    b = mean_k m(x_k) - m(x), but its sign from the truth to the estimate depends on the
    truth's fine structure (which side of a hold a percentile falls), so it is carried as
    an error of unknown sign rather than subtracted::

        value = m(x),   sd = sqrt( sd_k m(x_k)^2 + b^2 )

    Returns (value, sd); with fewer than 2 finite draws, (m(x), NaN)."""
    d = np.asarray(draws, float)
    d = d[np.isfinite(d)]
    if len(d) < 2 or not np.isfinite(value):
        return value, np.nan
    return float(value), float(np.hypot(np.std(d, ddof=1), d.mean() - value))


def summarize(out, settings: SummarySettings | None = None, progress=None):
    """The daily summary table (a pandas DataFrame) of the batch output folder ``out``
    (module doc).  ``progress``: optional callable(done, total, partition)."""
    import pandas as pd

    s = settings or SummarySettings()
    if s.dominant not in ("L", "R"):
        raise InputError(f"dominant: expected L or R, got {s.dominant!r}")
    parts = partitions(Path(out))
    meta = manifest(Path(out))
    rows, epochs = [], {}
    for i, p in enumerate(parts):
        rng = np.random.default_rng(_seed(s, p.wearer, p.day))
        row, ep = summarize_day(read_day(p), s, rng)
        side = SIDE.match(p.wearer)
        rows.append({"wearer": p.wearer, "person": side["person"] if side else p.wearer,
                     "side": side["side"] if side else "", "day": p.day.isoformat()} | row)
        epochs[(p.wearer, p.day)] = ep
        if progress:
            progress(i + 1, len(parts), p)
    if not any(r["n_confident"] for r in rows):
        raise InputError(f"{out}: no confident samples in any wearer-day (phi1_sd and phi2_sd "
                         f"at most {s.sd_threshold} rad, no flag but {', '.join(s.benign_flags)}); "
                         "a larger --sd-threshold admits more")
    for r in rows:
        for k in BILATERAL:
            r[k] = r[f"{k}_sd"] = np.nan
    by_key = {(r["wearer"], r["day"]): r for r in rows}
    nd_side = "L" if s.dominant == "R" else "R"
    for r in rows:
        if r["side"] != s.dominant:
            continue
        day = _dt.date.fromisoformat(r["day"])
        other = f"{r['person']}-{nd_side}"
        ep_d, ep_nd = epochs.get((r["wearer"], day)), epochs.get((other, day))
        if ep_d is None or ep_nd is None:
            continue
        pairs = [bilateral(*a, *b, s.epoch_s, s.magnitude_floor) for a, b in zip(ep_nd, ep_d)]
        vals = np.asarray(pairs, float)
        for j, k in enumerate(BILATERAL):
            value, sd = corrected(vals[0, j], vals[1:, j])
            for target in (r, by_key[(other, r["day"])]):
                target[k], target[f"{k}_sd"] = value, sd
    table = pd.DataFrame(rows)
    table["sd_threshold"] = s.sd_threshold
    table["draws"] = s.draws
    table["corr_time_s"] = s.corr_time_s
    for k, v in meta.items():
        table[k] = v
    metric_cols = []
    for k in METRICS + BILATERAL:
        metric_cols += [k, f"{k}_sd"]
    head = ["wearer", "person", "side", "day"]
    count_cols = ["n_samples", "n_confident"] + [f"n_flagged_{f}" for f in FLAG_BITS]
    rest = [c for c in table.columns if c not in head + metric_cols + count_cols]
    return table[head + metric_cols + count_cols + rest]


def check_output(path) -> str:
    """The output's format, "parquet" or "csv", from its suffix; an InputError for any other
    name or a folder that does not exist."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".parquet", ".csv"):
        raise InputError(f"{path}: expected a .parquet or .csv file name")
    if not path.parent.is_dir():
        raise InputError(f"{path}: folder {path.parent} does not exist")
    return suffix[1:]


def write(table, path) -> None:
    """Write ``table`` as Parquet (``.parquet``) or CSV (``.csv``), by the suffix."""
    if check_output(path) == "parquet":
        table.to_parquet(path, index=False)
    else:
        table.to_csv(path, index=False)
