"""Activity features per time window, for a classifier (``limbkin features``).

The input is the ``limbkin batch`` output folder the daily summaries read
(:mod:`limbkin.summary.daily`: the same partitions, the same reader, the same nominal step
dt and breaks, the same confident samples).  Each wearer-day is cut into windows of
``window_s`` seconds every ``step_s`` seconds of the recording's ``time``, from the
wearer-day's first sample (:func:`plan_windows`); every window is one row of
:data:`HEAD` columns, then each feature of :data:`FEATURES` and its ``_sd``, then the
settings.  Only the window's confident samples enter its features; a window with fewer
than ``min_confident`` x (window_s / dt) of them is kept with ``valid`` False and NaN
features.  docs/features.md defines every column and its source.

Uncertainty.  Every feature is computed on the estimate and on ``draws`` trajectories
sampled from the bands exactly as the summaries do (:func:`limbkin.summary.bands.ar1`
errors over the whole wearer-day, restarted at each break, one independent channel per
state; here the six states, the accelerations too); ``<feature>_sd`` combines the draws'
spread and their shift from the estimate by the summaries' rule
(:func:`limbkin.summary.daily.corrected`, vectorised in :func:`corrected_many`).  The draws
of a wearer-day come from ``SeedSequence([seed, crc32(wearer), day])``.

The movement intensity ``move_fraction`` uses the summaries' movement definition
(:func:`limbkin.summary.metrics.movements` on v = sqrt(omega1^2 + omega2^2) over the
wearer-day's confident samples, so a movement may span windows).

Bad input (the summaries' cases, and a missing or mistyped alpha column) raises
:class:`~limbkin.errors.InputError` naming the file and column.
"""
from __future__ import annotations

import os
import shutil
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..health.monitor import FLAG_BITS
from .bands import ar1, correlation
from .daily import GAP_STEPS, Partition, manifest, partitions, read_day
from .metrics import DEG, SummarySettings, confident, movements

#: the states, in the order the draws' channels take them
STATES = ("phi1", "omega1", "alpha1", "phi2", "omega2", "alpha2")
#: the columns read besides those of :data:`limbkin.summary.daily.USED`
EXTRA = ("alpha1", "alpha2", "alpha1_sd", "alpha2_sd")
#: the spectral bands (Hz, lower edge included, upper excluded) of the angles' power
BANDS = ((0.0, 0.5), (0.5, 3.0), (3.0, 8.0))
#: Welch segment length (s); a shorter window is one segment
WELCH_SEGMENT_S = 5.0
#: windows computed at once (bounds the temporaries: BLOCK x samples per window each)
BLOCK = 1024
#: the folder, inside the batch output, the features are written to by default (the
#: leading "_" keeps it out of Arrow's / Spark's discovery of OUT's own dataset)
FOLDER = "_features"
JOINTS = (("shoulder", "phi1", "omega1", "alpha1"), ("elbow", "phi2", "omega2", "alpha2"))


def _band_name(lo: float, hi: float) -> str:
    return f"{lo:g}_{hi:g}hz".replace(".", "p")


def _feature_names() -> tuple:
    names = []
    for joint, *_ in JOINTS:
        names += [f"{joint}_{k}_deg" for k in ("mean", "sd", "min", "max", "range",
                                               "p05", "p50", "p95")]
    for joint, *_ in JOINTS:
        names += [f"{joint}_omega_absmean_deg_s", f"{joint}_omega_rms_deg_s",
                  f"{joint}_omega_peak_deg_s"]
    names += [f"{joint}_alpha_rms_deg_s2" for joint, *_ in JOINTS]
    names += ["speed_mean_deg_s", "move_fraction"]
    for joint, *_ in JOINTS:
        names += [f"{joint}_dom_freq_hz"] + [f"{joint}_power_{_band_name(lo, hi)}_deg2"
                                             for lo, hi in BANDS]
    names += ["shoulder_elbow_corr"]
    return tuple(names)


#: the feature columns, in output order (each followed by its ``_sd``)
FEATURES = _feature_names()
#: the columns before the features, in order
HEAD = ("wearer", "day", "window", "t_start", "t_end", "utc_start", "utc_end", "partial",
        "valid", "n_samples", "n_confident", "flagged_fraction")
#: the settings columns after the features, in order (then ``method``, ``layout`` when the
#: manifest names them)
TAIL = ("window_s", "step_s", "dt_s", "sd_threshold", "min_confident", "draws", "corr_time_s")


@dataclass(frozen=True)
class FeatureSettings:
    """Windows of ``window_s`` seconds every ``step_s`` seconds; a window is ``valid`` with
    at least ``min_confident`` x window_s / dt confident samples.  ``summary`` holds the
    confidence threshold, benign flags, movement thresholds and the draws (``draws``,
    ``corr_time_s``, ``seed``) shared with the daily summaries."""

    window_s: float = 5.0
    step_s: float = 5.0
    min_confident: float = 0.5
    summary: SummarySettings = field(default_factory=SummarySettings)

    def check(self) -> None:
        if not (np.isfinite(self.window_s) and self.window_s > 0):
            raise InputError(f"window: expected a positive number of seconds, got {self.window_s}")
        if not (np.isfinite(self.step_s) and self.step_s > 0):
            raise InputError(f"step: expected a positive number of seconds, got {self.step_s}")
        if not 0 < self.min_confident <= 1:
            raise InputError("min-confident: expected a fraction in ]0, 1], got "
                             f"{self.min_confident}")


def read_extra(p: Partition) -> dict:
    """The :data:`EXTRA` columns of the wearer-day ``p``, ordered and de-duplicated as
    :func:`limbkin.summary.daily.read_day` orders its columns."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    parts = []
    for path in p.files:
        schema = pq.read_schema(path)      # readable: read_day has read it
        for c in EXTRA:
            if c not in schema.names:
                raise InputError(f"{path}: missing column {c!r} (the features need the "
                                 f"accelerations: {', '.join(EXTRA)})")
            typ = schema.field(c).type
            if not (pa.types.is_floating(typ) or pa.types.is_integer(typ)):
                raise InputError(f"{path}: column {c!r} is {typ}, expected float64")
        table = pq.read_table(path, columns=["time", *EXTRA])
        parts.append({c: np.asarray(table.column(c).to_numpy(zero_copy_only=False), float)
                      for c in ("time", *EXTRA)})
    t = np.concatenate([q["time"] for q in parts])
    order = np.argsort(t, kind="stable")
    keep = np.r_[True, np.diff(t[order]) > 0]
    return {c: np.concatenate([q[c] for q in parts])[order][keep] for c in EXTRA}


def plan_windows(span_s: float, window_s: float, step_s: float, tol: float = 0.0):
    """Window starts (s from the first sample) over samples spanning ``span_s`` seconds
    (the last sample's offset plus dt), and which of them are partial.

    The full windows start at k step_s for k = 0 .. K-1 with k step_s + window_s <= span_s;
    one partial window follows when samples after the last full window's end are left and
    the next start falls before the span's end (a span shorter than one window is one
    partial window).  Times within ``tol`` (besides 1e-9 of the window) are equal.
    Returns (starts (K,), partial (K,) bool)."""
    tol = tol + 1e-9 * max(window_s, step_s)
    n_full = 0
    if span_s >= window_s - tol:
        n_full = int(np.floor((span_s - window_s + tol) / step_s)) + 1
    starts = list(np.arange(n_full) * step_s)
    last_end = (n_full - 1) * step_s + window_s if n_full else 0.0
    if last_end < span_s - tol and n_full * step_s < span_s - tol:
        starts.append(n_full * step_s)
    partial = np.zeros(len(starts), bool)
    partial[n_full:] = True
    return np.asarray(starts, float), partial


def corrected_many(value, draws):
    """:func:`limbkin.summary.daily.corrected` of each column: ``value`` (K,) the feature on
    the estimate, ``draws`` (D, K) on the draws; returns (value (K,), sd (K,)),
    sd = sqrt(sd_k^2 + (mean_k - value)^2) over the finite draws, NaN with fewer than 2."""
    d = np.asarray(draws, float)
    value = np.asarray(value, float)
    if d.shape[0] < 2:
        return value, np.full(value.shape, np.nan)
    ok = np.isfinite(d)
    m = ok.sum(axis=0)
    dev = np.where(ok, d - value, 0.0)          # from the value: draws all equal to it give 0
    with np.errstate(invalid="ignore", divide="ignore"):
        shift = dev.sum(axis=0) / m
        var = np.where(ok, (dev - shift) ** 2, 0.0).sum(axis=0) / (m - 1)
        sd = np.hypot(np.sqrt(var), shift)
    return value, np.where((m >= 2) & np.isfinite(value), sd, np.nan)


@dataclass(frozen=True)
class Windows:
    """The windows of one wearer-day as a gather matrix: ``idx`` (K, W) sample indices
    (row k's first ``n`` [k] entries are the window's samples, in time order, the rest
    padding), ``use`` (K, W) the confident ones, ``count`` (K,) their number, ``valid``
    (K,), ``regular`` (K,) windows whose samples are all confident and contiguous (no
    break), ``dt`` the nominal step."""

    idx: np.ndarray
    use: np.ndarray
    n: np.ndarray
    count: np.ndarray
    valid: np.ndarray
    regular: np.ndarray
    dt: float

    def rows(self, sl: slice) -> "Windows":
        """The windows of rows ``sl``."""
        return Windows(self.idx[sl], self.use[sl], self.n[sl], self.count[sl], self.valid[sl],
                       self.regular[sl], self.dt)


def _percentiles(X, use, count, qs):
    """Percentiles ``qs`` (numpy's linear rule) of each row's ``use`` entries."""
    s = np.sort(np.where(use, X, np.inf), axis=1)
    c = np.maximum(count, 1)
    with np.errstate(invalid="ignore"):         # inf - inf in the empty rows (not valid)
        return [_interpolated(s, c, q) for q in qs]


def _interpolated(s, c, q):
    """Percentile ``q`` of each row of ``s`` (sorted; its first ``c`` entries count)."""
    pos = q / 100.0 * (c - 1)
    lo = np.floor(pos).astype(int)
    hi = np.minimum(lo + 1, c - 1)
    a = np.take_along_axis(s, lo[:, None], 1)[:, 0]
    b = np.take_along_axis(s, hi[:, None], 1)[:, 0]
    return a + (b - a) * (pos - lo)


def _spectra(series, dt: float):
    """Welch PSD (Hann, segments of min(n, WELCH_SEGMENT_S / dt) samples, half overlap,
    mean removed per segment) of ``series`` (..., n): returns (f, psd)."""
    from scipy.signal import welch

    n = series.shape[-1]
    nps = int(min(n, max(4, round(WELCH_SEGMENT_S / dt))))
    return welch(series, fs=1.0 / dt, window="hann", nperseg=nps, noverlap=nps // 2,
                 detrend="constant", scaling="density", axis=-1)


def _spectral_features(f, psd):
    """Dominant frequency and band powers of each PSD row: returns (dom (R,), powers
    (len(BANDS), R))."""
    df = f[1] - f[0]
    eps = 1e-6 * df                     # a bin on an edge goes up, whatever dt's rounding
    top = psd[..., 1:].max(axis=-1)
    dom = np.where(top > 0, f[1 + np.argmax(psd[..., 1:], axis=-1)], np.nan)
    nyq = f[-1]
    powers = []
    for lo, hi in BANDS:
        sel = (f >= lo - eps) & (f < hi - eps)
        p = psd[..., sel].sum(axis=-1) * df if lo < nyq else np.full(psd.shape[:-1], np.nan)
        powers.append(p)
    return dom, powers


def window_features(x: dict, moving, t, w: Windows) -> dict:
    """Every feature of :data:`FEATURES` (each (K,)) of one trajectory ``x`` ({state: (n,)},
    rad, rad/s, rad/s^2) with its movement mask ``moving`` (n,) over the windows ``w``;
    NaN for the windows that are not valid."""
    K = len(w.count)
    c = np.maximum(w.count, 1)
    use = w.use
    out = {}

    def gather(a):
        return a[w.idx]

    def mean(X):
        return np.where(use, X, 0.0).sum(axis=1) / c

    angles = {}
    for joint, phi, omega, alpha in JOINTS:
        X = gather(x[phi])
        angles[joint] = X
        mu = mean(X)
        sd = np.sqrt(np.where(use, (X - mu[:, None]) ** 2, 0.0).sum(axis=1) / c)
        lo = np.where(use, X, np.inf).min(axis=1)
        hi = np.where(use, X, -np.inf).max(axis=1)
        p05, p50, p95 = _percentiles(X, use, w.count, (5, 50, 95))
        for k, v in (("mean", mu), ("sd", sd), ("min", lo), ("max", hi), ("range", hi - lo),
                     ("p05", p05), ("p50", p50), ("p95", p95)):
            out[f"{joint}_{k}_deg"] = v / DEG
    for joint, phi, omega, alpha in JOINTS:
        W = np.abs(gather(x[omega]))
        out[f"{joint}_omega_absmean_deg_s"] = mean(W) / DEG
        out[f"{joint}_omega_rms_deg_s"] = np.sqrt(mean(W * W)) / DEG
        out[f"{joint}_omega_peak_deg_s"] = np.where(use, W, 0.0).max(axis=1) / DEG
    for joint, phi, omega, alpha in JOINTS:
        A = gather(x[alpha])
        out[f"{joint}_alpha_rms_deg_s2"] = np.sqrt(mean(A * A)) / DEG
    out["speed_mean_deg_s"] = mean(np.hypot(gather(x["omega1"]), gather(x["omega2"]))) / DEG
    out["move_fraction"] = mean(gather(moving).astype(float))

    # the spectra: regular windows as they are (grouped by length), the other valid ones
    # linearly interpolated onto the dt grid between their first and last confident sample
    dom = np.full((2, K), np.nan)
    power = np.full((len(BANDS), 2, K), np.nan)
    both = np.stack([angles["shoulder"], angles["elbow"]]) / DEG       # (2, K, W) deg
    reg = w.valid & w.regular
    for length in np.unique(w.n[reg]):
        rows = np.flatnonzero(reg & (w.n == length))
        if length < 4:
            continue
        fr, psd = _spectra(both[:, rows, :length], w.dt)
        d, p = _spectral_features(fr, psd)
        dom[:, rows] = d
        for b in range(len(BANDS)):
            power[b][:, rows] = p[b]
    tw = t[w.idx]
    for r in np.flatnonzero(w.valid & ~w.regular):
        tc = tw[r][use[r]]
        length = int(round((tc[-1] - tc[0]) / w.dt)) + 1
        if length < 4:
            continue
        grid = tc[0] + w.dt * np.arange(length)
        series = np.stack([np.interp(grid, tc, both[j, r][use[r]]) for j in range(2)])
        fr, psd = _spectra(series, w.dt)
        d, p = _spectral_features(fr, psd)
        dom[:, r] = d
        for b in range(len(BANDS)):
            power[b][:, r] = p[b]
    for j, (joint, *_) in enumerate(JOINTS):
        out[f"{joint}_dom_freq_hz"] = dom[j]
        for b, (lo, hi) in enumerate(BANDS):
            out[f"{joint}_power_{_band_name(lo, hi)}_deg2"] = power[b][j]

    a, b = angles["shoulder"], angles["elbow"]
    ma, mb = mean(a), mean(b)
    da, db = np.where(use, a - ma[:, None], 0.0), np.where(use, b - mb[:, None], 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        r = (da * db).sum(axis=1) / np.sqrt((da * da).sum(axis=1) * (db * db).sum(axis=1))
    out["shoulder_elbow_corr"] = np.where(np.isfinite(r), np.clip(r, -1, 1), np.nan)
    for k in FEATURES:
        out[k] = np.where(w.valid, out[k], np.nan)
    return out


def _moving(x: dict, idx, brk, dt: float, s: SummarySettings, n: int):
    """The summaries' movement mask (n,): the confident samples ``idx`` inside a movement
    of v = sqrt(omega1^2 + omega2^2) (:func:`limbkin.summary.metrics.movements`)."""
    v = np.hypot(x["omega1"][idx], x["omega2"][idx])
    ms, me = movements(v, brk, dt, s.move_speed, s.hold_min_s, s.move_min_s)
    inside = np.zeros(len(idx), bool)
    if len(ms):
        d = np.zeros(len(idx) + 1, int)
        np.add.at(d, ms, 1)
        np.add.at(d, me, -1)
        inside = np.cumsum(d[:-1]) > 0
    moving = np.zeros(n, bool)
    moving[idx[inside]] = True
    return moving


def day_features(cols: dict, fs: FeatureSettings, rng: np.random.Generator) -> dict:
    """The feature columns of one wearer-day (``cols``: read_day's arrays and
    :data:`EXTRA`, time-ordered): {column: (K,) array} for the :data:`HEAD` columns but
    wearer and day, each feature and its ``_sd``, and ``dt_s``."""
    s = fs.summary
    t = cols["time"]
    n = len(t)
    if n == 0:                         # parts without rows: no window
        empty = {c: np.zeros(0) for c in HEAD[2:]} | {"dt_s": np.zeros(0)}
        return empty | {c: np.zeros(0) for k in FEATURES for c in (k, f"{k}_sd")}
    steps = np.diff(t)
    dt = float(np.median(steps)) if n > 1 else np.nan
    rel = t - t[0]
    if np.isfinite(dt) and dt > 0:
        tol = 0.5 * dt                 # time stamps' jitter and rounding (UNIX seconds)
        starts, partial = plan_windows(rel[-1] + dt, fs.window_s, fs.step_s, tol)
    else:
        starts, partial = np.zeros(1), np.ones(1, bool)
        tol = 0.0
    a = np.searchsorted(rel, starts - tol)
    b = np.searchsorted(rel, starts + fs.window_s - tol)
    K = len(starts)
    nwin = b - a
    W = max(1, int(nwin.max()))
    j = np.arange(W)
    inwin = j[None, :] < nwin[:, None]
    idx = np.minimum(a[:, None] + j[None, :], n - 1)

    bad = 0
    for name, bit in FLAG_BITS.items():
        if name not in s.benign_flags:
            bad |= bit
    finite = np.ones(n, bool)
    for c in STATES:
        finite &= np.isfinite(cols[c])
    conf = confident(cols["phi1_sd"], cols["phi2_sd"], cols["flags"], finite, s.sd_threshold, bad)
    if not np.isfinite(dt):
        conf[:] = False
    flagged = (cols["flags"] & bad) != 0
    use = inwin & conf[idx]
    count = use.sum(axis=1)
    need = np.ceil(fs.min_confident * fs.window_s / dt - 1e-9) if np.isfinite(dt) else np.inf
    valid = count >= max(2.0, need)
    tbreak = np.r_[True, steps > GAP_STEPS * dt]
    cb = np.r_[0, np.cumsum(tbreak)]
    breaks_inside = cb[b] - cb[np.minimum(a + 1, b)]
    regular = (count == nwin) & (breaks_inside == 0)
    w = Windows(idx, use, nwin, count, valid, regular, dt)

    cf = np.r_[0, np.cumsum(flagged)]
    with np.errstate(invalid="ignore", divide="ignore"):
        frac_flagged = np.where(nwin > 0, (cf[b] - cf[a]) / nwin, np.nan)
    utc0 = int(cols["utc"][0])
    row = {"window": np.arange(K), "t_start": t[0] + starts, "t_end": t[0] + starts + fs.window_s,
           "utc_start": utc0 + np.round(starts * 1e9).astype(np.int64),
           "utc_end": utc0 + np.round((starts + fs.window_s) * 1e9).astype(np.int64),
           "partial": partial, "valid": valid, "n_samples": nwin, "n_confident": count,
           "flagged_fraction": frac_flagged}

    x = {c: cols[c] for c in STATES}
    cidx = np.flatnonzero(conf)
    brk = np.r_[True, (np.diff(cidx) > 1) | tbreak[cidx[1:]]] if len(cidx) else np.zeros(0, bool)

    def features(traj):        # in blocks of windows: bounded temporaries on a long day
        moving = _moving(traj, cidx, brk, dt, s, n)
        blocks = [window_features(traj, moving, t, w.rows(slice(i, i + BLOCK)))
                  for i in range(0, K, BLOCK)]
        return {k: np.concatenate([b[k] for b in blocks]) for k in FEATURES}

    est = features(x)
    drawn = {k: [] for k in FEATURES}
    if valid.any():
        rho = correlation(dt, s.corr_time_s)
        bstarts = np.flatnonzero(tbreak)
        for _ in range(s.draws):
            e = ar1(rng, len(STATES), n, bstarts, rho)
            for i, c in enumerate(STATES):      # in place: the draw x + sd e
                e[i] *= np.nan_to_num(cols[f"{c}_sd"])
                e[i] += x[c]
            f = features({c: e[i] for i, c in enumerate(STATES)})
            del e                               # before the next draw's allocation
            for k in FEATURES:
                drawn[k].append(f[k])
    for k in FEATURES:
        if len(drawn[k]) >= 2:
            row[k], row[f"{k}_sd"] = corrected_many(est[k], np.stack(drawn[k]))
        else:
            row[k], row[f"{k}_sd"] = est[k], np.full(K, np.nan)
    row["dt_s"] = np.full(K, dt)
    return row


def _seed(s: SummarySettings, wearer: str, day) -> np.random.SeedSequence:
    return np.random.SeedSequence([s.seed, zlib.crc32(wearer.encode()), day.toordinal()])


def feature_days(out, settings: FeatureSettings | None = None, progress=None):
    """Yield (partition, DataFrame) per wearer-day of the batch output folder ``out``, each
    frame in the column order of :func:`columns` (module doc)."""
    import pandas as pd

    fs = settings or FeatureSettings()
    fs.check()
    s = fs.summary
    parts = partitions(Path(out))
    meta = manifest(Path(out))
    for i, p in enumerate(parts):
        cols = read_day(p) | read_extra(p)
        row = day_features(cols, fs, np.random.default_rng(_seed(s, p.wearer, p.day)))
        K = len(row["window"])
        frame = {"wearer": [p.wearer] * K, "day": [p.day.isoformat()] * K} | row
        frame |= {"window_s": fs.window_s, "step_s": fs.step_s, "sd_threshold": s.sd_threshold,
                  "min_confident": fs.min_confident, "draws": s.draws,
                  "corr_time_s": s.corr_time_s} | meta
        df = pd.DataFrame(frame)
        for c in ("utc_start", "utc_end"):
            df[c] = pd.to_datetime(df[c], unit="ns", utc=True)
        if progress:
            progress(i + 1, len(parts), p)
        yield p, df[columns(meta)]


def columns(meta: dict | None = None) -> list:
    """The table's columns in order: :data:`HEAD`, each feature and its ``_sd``,
    :data:`TAIL`, then the manifest's ``method`` and ``layout`` where it names them."""
    feats = []
    for k in FEATURES:
        feats += [k, f"{k}_sd"]
    return [*HEAD, *feats, *TAIL, *(k for k in ("method", "layout") if k in (meta or {}))]


def features(out, settings: FeatureSettings | None = None, progress=None):
    """The whole feature table (a pandas DataFrame) of the batch output folder ``out``."""
    return _checked(out, [df for _, df in feature_days(out, settings, progress)], settings)


def _checked(out, frames, settings):
    """The frames joined; an InputError when no window of any wearer-day is valid."""
    import pandas as pd

    table = pd.concat(frames, ignore_index=True)
    if not table["valid"].any():
        fs = settings or FeatureSettings()
        raise InputError(f"{out}: no window with enough confident samples (at least "
                         f"{fs.min_confident:g} of the window's samples with phi1_sd and phi2_sd "
                         f"at most {fs.summary.sd_threshold} rad, no flag but "
                         f"{', '.join(fs.summary.benign_flags)}); a larger --sd-threshold or "
                         "a smaller --min-confident admits more")
    return table


def write_beside(out, settings: FeatureSettings | None = None, progress=None) -> tuple:
    """Write the features of ``out`` as ``out/_features/wearer=<ID>/day=<DATE>/part-0.parquet``
    (the partition columns wearer and day in the path, as in the estimates' parts), built in
    a hidden folder and put in place of the last run's at the end.  Returns (folder, the
    whole table)."""
    out = Path(out)
    final = out / FOLDER
    tmp = out / f".{FOLDER}.tmp-{os.getpid()}"
    old = out / f".{FOLDER}.old-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    frames = []
    try:
        for p, df in feature_days(out, settings, progress):
            folder = tmp / f"wearer={p.wearer}" / f"day={p.day.isoformat()}"
            folder.mkdir(parents=True, exist_ok=True)
            df.drop(columns=["wearer", "day"]).to_parquet(folder / "part-0.parquet", index=False)
            frames.append(df)
        table = _checked(out, frames, settings)
        if final.exists():
            os.replace(final, old)
        os.replace(tmp, final)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.rmtree(old, ignore_errors=True)
    return final, table
