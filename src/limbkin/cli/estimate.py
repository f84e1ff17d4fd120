"""The estimating commands: estimate, batch, methods."""
from __future__ import annotations

import sys

from .. import registry
from .common import (count, estimator_args, estimator_options, fmt, nonnegative_float,
                     positive_float, positive_int, window)
from .common import progress as _progress


def screening_args(p):
    """The sensor ranges and the gap limit of the input screening (limbkin.health)."""
    g = p.add_argument_group("input screening (docs/health.md)")
    g.add_argument("--acc-range", type=positive_float, default=None, metavar="G",
                   help="accelerometers' full-scale range in g: readings at it are clipped and "
                        "not used (default 8)")
    g.add_argument("--gyro-range", type=positive_float, default=None, metavar="DEG_S",
                   help="gyroscopes' full-scale range in deg/s (default 2000)")
    g.add_argument("--max-gap", type=positive_float, default=None, metavar="SECONDS",
                   help="a time step longer than this restarts the estimate from the prior "
                        "(default 3)")


def screening(a):
    """ScreenSettings from the command line's screening options."""
    import math

    from ..health import ScreenSettings

    pairs = (("acc_range_g", a.acc_range), ("max_gap_s", a.max_gap),
             ("gyro_range", None if a.gyro_range is None else math.radians(a.gyro_range)))
    return ScreenSettings(**{k: v for k, v in pairs if v is not None})


def add_parsers(sub) -> dict:
    """Add this group's commands to ``sub``; returns {name: function}."""
    e = sub.add_parser("estimate", help="reconstruct the kinematics from a recording", **fmt(
        "Estimate angle, angular velocity and acceleration of both segments, with standard "
        "deviations, sample by sample."))
    e.add_argument("recording", help="recording CSV: time (s), then NAME_x, NAME_y (m/s^2) per "
                   "accelerometer and NAME (rad/s) per gyroscope")
    estimator_args(e, "random seed of the filter (default 0)")
    e.add_argument("--ess-threshold", type=float, default=None,
                   help="particle methods: resample when ESS < this fraction of the particles")
    e.add_argument("--resampling", default=None,
                   help="erpf, c-erpf, bootstrap: systematic | multinomial | stratified | residual")
    e.add_argument("--backend", default=None, help="numba (compiled, default) | numpy (reference)")
    e.add_argument("--init-from", help="truth CSV whose first row is the initial state x0; "
                   "without it the prior uses no ground truth (at rest, posture from the first sample)")
    e.add_argument("-o", "--output", required=True, help="estimate CSV to write")
    screening_args(e)

    bt = sub.add_parser("batch", help="reconstruct many recordings on a Dask cluster (docs/fleet.md)", **fmt(
        "Estimate many recordings on Dask distributed: an in-process cluster of --workers "
        "processes by default, a running `dask scheduler` with --scheduler.  Long recordings "
        "are cut into chunks (--chunk-hours, estimated with --chunk-overlap seconds of "
        "context).  Writes a Parquet dataset OUT/wearer=ID/day=YYYY-MM-DD/part-CHUNK.parquet "
        "and OUT/manifest.json; rerunning the same command skips the parts already complete "
        "(checked on disk) and redoes the rest.  The k-th recording uses seed SEED + k: a "
        "recording of one chunk gives the answers of `limbkin estimate --seed SEED+k`."))
    bt.add_argument("recordings", nargs="+", help="recording CSVs (same layout)")
    estimator_args(bt, "seed of the first recording (default 0)")
    where = bt.add_mutually_exclusive_group()
    where.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                       help="address of a running `dask scheduler` (default: a local cluster)")
    where.add_argument("--workers", type=positive_int,
                       help="worker processes of the local cluster (default: all cores)")
    bt.add_argument("--chunk-hours", type=positive_float, default=1.0, metavar="H",
                    help="cut recordings into chunks of this many hours (default 1)")
    bt.add_argument("--chunk-overlap", type=nonnegative_float, default=30.0, metavar="SECONDS",
                    help="context each chunk is estimated with before (and, lagged and "
                         "offline, after) its own samples (default 30)")
    bt.add_argument("--wearer", help="wearer ID of the recordings (default: each file's stem); "
                                     "several files of one wearer (e.g. one a day, in UNIX time) "
                                     "go under it, their parts named by the file stems")
    bt.add_argument("--start", metavar="ISO8601",
                    help="UTC time of time 0 for recordings not stamped in UNIX seconds "
                         "(default 2000-01-01T00:00:00Z)")
    bt.add_argument("-o", "--outdir", required=True, help="output folder (the Parquet dataset)")
    screening_args(bt)

    sub.add_parser("methods", help="list the methods, their options and the recommended ones", **fmt(
        "Print the method registry: name, kind (online / lagged / offline), the transitions it "
        "takes, its default particle count, whether it uses a posture prior, when to use it, its "
        "options with their defaults, and the method each mode uses per sensor group."))
    return {"estimate": cmd_estimate, "batch": cmd_batch, "methods": cmd_methods}


def run_estimate(recording, layout, out, *, mode="offline", method=None, transition=None,
                 particles=None, seed=0, init_from=None, window_s="auto", screening=None, **opts):
    """Read, estimate (the mode's recommended method, or ``method``) and write; returns the
    result."""
    from ..api import choose, estimate, read_recording
    from ..io import read_initial_state, write_estimate

    rec = read_recording(recording, layout)
    name, tr = choose(rec.model, mode, method, transition)
    if rec.model.posture is not None and not registry.METHODS[name].posture:
        print(f"limbkin: note: {name} does not use the layout's posture prior "
              f"(only {', '.join(registry.names(posture=True))} do)", file=sys.stderr)
    x0 = read_initial_state(init_from) if init_from else None
    res = estimate(rec, mode, method=name, transition=tr, n_particles=particles, seed=seed, x0=x0,
                   window_s=window_s, progress=_progress(len(rec.time), name), screening=screening,
                   **opts)
    write_estimate(out, res)
    return res

def cmd_estimate(a):
    res = run_estimate(a.recording, a.layout, a.output, mode=a.mode, method=a.method,
                       transition=a.transition, particles=a.particles, seed=a.seed,
                       init_from=a.init_from, window_s=window(a), screening=screening(a),
                       **estimator_options(a))
    extra = ""
    if res.is_particle:
        extra = (f"; mean ESS {res.ess.mean():.0f} of {res.n_particles}, resampled at "
                 f"{res.resampled.mean():.0%} of samples")
        if res.collapsed.any():
            extra += f"; {res.collapsed.sum()} samples collapsed (flagged)"
    if res.n_missing.any():
        extra += f"; {int((res.n_missing > 0).sum())} samples with channels not used (flagged)"
    if res.health is not None:
        counts = {k: v for k, v in res.health.counts().items()
                  if v and k not in ("missing", "collapsed")}
        if counts:
            extra += "; flagged: " + ", ".join(f"{v} {k}" for k, v in counts.items())
    print(f"wrote {a.output} ({len(res.time)} samples, {res.method}{extra}; "
          f"log-likelihood {res.loglik:.1f})")

def cmd_batch(a):
    from ..fleet import run_fleet

    r = run_fleet(a.recordings, a.layout, a.outdir, mode=a.mode, method=a.method,
                  transition=a.transition, n_particles=a.particles, seed=a.seed,
                  window_s=window(a), screening=screening(a), chunk_s=a.chunk_hours * 3600.0,
                  overlap_s=a.chunk_overlap, start=a.start, wearer=a.wearer,
                  scheduler=a.scheduler, workers=a.workers, progress=sys.stderr.isatty(),
                  **estimator_options(a))
    print(f"wrote {count(r.parts, 'part')} ({count(r.samples, 'sample')}) of "
          f"{count(len(a.recordings), 'recording')} to {a.outdir} ({r.method} + {r.transition}; "
          f"{count(r.computed, 'chunk')} estimated, {r.skipped:,} already complete; "
          f"{count(r.workers, 'worker')}, {r.wall_s:.1f} s)")

def cmd_methods(a):
    from ..api import MODES, recommend

    print(registry.method_table())
    print("\nrecommended (limbkin estimate --mode MODE):")
    for layout in ("DA", "I2A"):
        for mode in MODES:
            r = recommend(layout, mode)
            print(f"  {layout:<4}{mode:<8}{r.method} + {r.transition}: {r.why} ({r.evidence})")
