"""The summary commands: summarize and features."""
from __future__ import annotations

import sys

from .common import fmt, nonnegative_float, nonnegative_int, positive_float


def add_parsers(sub) -> dict:
    """Add this group's commands to ``sub``; returns {name: function}."""
    s = sub.add_parser("summarize", help="daily summaries per wearer from a batch output folder", **fmt(
        "One row per wearer and day from OUT/wearer=<ID>/day=<YYYY-MM-DD>/part-*.parquet: range "
        "of motion, posture time, movements (count, duration, speed, SPARC smoothness), active "
        "and GMAC-style functional-use minutes, and for wearers <person>-L / <person>-R the use "
        "and magnitude ratios; from the confident samples only, each with its sd over "
        "trajectories drawn from the bands (docs/summaries.md)."))
    s.add_argument("folder", help="a `limbkin batch` output folder")
    s.add_argument("-o", "--output", required=True, help="table to write: .parquet or .csv")
    add_summary_options(s)
    s.add_argument("--dominant", choices=("L", "R"), default="R",
                   help="dominant arm of the bilateral ratios (default R)")
    f = sub.add_parser("features", help="activity features per time window, for a classifier", **fmt(
        "One row per window of --window seconds every --step seconds of each wearer-day of "
        "OUT/wearer=<ID>/day=<YYYY-MM-DD>/part-*.parquet: per angle (shoulder phi1, elbow phi2) "
        "mean, sd, min, max, range, 5/50/95th percentiles, dominant frequency and power in "
        "0-0.5, 0.5-3 and 3-8 Hz (Welch); per rate mean |omega|, rms, peak; per acceleration "
        "rms; mean joint speed, the fraction of the window in movements (the summaries' "
        "definition) and the shoulder-elbow correlation; from the confident samples only, each "
        "with its sd over trajectories drawn from the bands.  A window with too few confident "
        "samples is kept with valid = False and empty features.  Written beside the "
        "estimates, OUT/_features/wearer=<ID>/day=<YYYY-MM-DD>/part-0.parquet, or to -o "
        "(docs/features.md)."))
    f.add_argument("folder", help="a `limbkin batch` output folder")
    f.add_argument("-o", "--output", help="one table to write instead: .parquet or .csv "
                   "(default: OUT/_features/, partitioned as the estimates)")
    f.add_argument("--window", type=positive_float, default=5.0, metavar="SECONDS",
                   help="window length (default 5 s)")
    f.add_argument("--step", type=positive_float, default=None, metavar="SECONDS",
                   help="hop between window starts (default: the window, no overlap)")
    f.add_argument("--min-confident", type=positive_float, default=0.5, metavar="FRACTION",
                   help="a window is valid with at least this fraction of window/dt samples "
                   "confident (default 0.5)")
    add_summary_options(f)
    return {"summarize": cmd_summarize, "features": cmd_features}


def add_summary_options(s) -> None:
    """Add the options of the summaries' confidence and draws to parser ``s`` (summarize and
    report share them): --sd-threshold, --draws, --corr-time, --seed."""
    s.add_argument("--sd-threshold", type=positive_float, default=0.25, metavar="RAD",
                   help="a confident sample has phi1_sd and phi2_sd at most this (default 0.25 rad)")
    s.add_argument("--draws", type=nonnegative_int, default=16,
                   help="trajectories drawn from the bands for the _sd columns (default 16; 0: none)")
    s.add_argument("--corr-time", type=nonnegative_float, default=1.0, metavar="SECONDS",
                   help="correlation time of the drawn errors, AR(1) (default 1 s)")
    s.add_argument("--seed", type=int, default=0, help="seed of the draws (default 0)")


def cmd_summarize(a):
    from ..summary import SummarySettings, summarize, write
    from ..summary.daily import check_output

    s = SummarySettings(sd_threshold=a.sd_threshold, draws=a.draws, corr_time_s=a.corr_time,
                        seed=a.seed, dominant=a.dominant)
    check_output(a.output)        # before the work, not after

    def progress(done, total, p):
        print(f"\r{done}/{total} wearer-days", end="", file=sys.stderr, flush=True)

    table = summarize(a.folder, s, progress=progress if sys.stderr.isatty() else None)
    write(table, a.output)
    if sys.stderr.isatty():
        print(file=sys.stderr)
    meta = " ".join(f"{k} {table[k].iloc[0]}" for k in ("method", "layout") if k in table)
    print(f"{len(table)} wearer-days{' (' + meta + ')' if meta else ''}; confident: phi sd <= "
          f"{a.sd_threshold} rad; {a.draws} draws, AR(1) {a.corr_time} s")
    cols = ["wearer", "day", "n_confident", "n_samples", "active_min", "gmac_min", "n_movements",
            "sparc_median", "use_ratio"]
    print(table[cols].to_string(index=False, float_format=lambda x: f"{x:.2f}"))
    print(f"wrote {a.output} ({table.shape[1]} columns)")



def cmd_features(a):
    from ..summary import SummarySettings
    from ..summary.daily import check_output, write
    from ..summary.features import FeatureSettings, write_beside, features

    fs = FeatureSettings(window_s=a.window, step_s=a.step if a.step is not None else a.window,
                         min_confident=a.min_confident,
                         summary=SummarySettings(sd_threshold=a.sd_threshold, draws=a.draws,
                                                 corr_time_s=a.corr_time, seed=a.seed))
    fs.check()
    if a.output:
        check_output(a.output)    # before the work, not after

    def progress(done, total, p):
        print(f"\r{done}/{total} wearer-days", end="", file=sys.stderr, flush=True)

    show = progress if sys.stderr.isatty() else None
    if a.output:
        table = features(a.folder, fs, progress=show)
        write(table, a.output)
        target = a.output
    else:
        target, table = write_beside(a.folder, fs, progress=show)
    if sys.stderr.isatty():
        print(file=sys.stderr)
    meta = " ".join(f"{k} {table[k].iloc[0]}" for k in ("method", "layout") if k in table)
    print(f"{len(table)} windows of {fs.window_s:g} s every {fs.step_s:g} s"
          f"{' (' + meta + ')' if meta else ''}; valid: >= {fs.min_confident:g} of the window "
          f"confident (phi sd <= {a.sd_threshold} rad); {a.draws} draws, AR(1) {a.corr_time} s")
    g = table.groupby(["wearer", "day"], sort=False)
    per_day = g.agg(windows=("window", "size"), valid=("valid", "sum"), partial=("partial", "sum"),
                    move_fraction=("move_fraction", "mean"),
                    shoulder_mean_deg=("shoulder_mean_deg", "mean"),
                    shoulder_dom_freq_hz=("shoulder_dom_freq_hz", "median")).reset_index()
    print(per_day.to_string(index=False, float_format=lambda x: f"{x:.2f}"))
    print(f"wrote {target} ({len(table)} rows, {table.shape[1]} columns)")
