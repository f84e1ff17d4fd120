"""The ``limbkin`` command line.

Commands: simulate, estimate, batch, convert, evaluate, reproduce, plot, export, diagram, demo,
reference, calibrate, merge.  Every user mistake
is reported as one line ``limbkin: error: ...`` with exit status 2.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

CONVENTIONS = """\
conventions:
  state      phi1, omega1, alpha1, phi2, omega2, alpha2 (rad, rad/s, rad/s^2)
  phi1       upper-arm angle from the downward vertical: hanging = 0, forward flexion > 0
  phi2       elbow angle relative to the upper arm: straight = 0
  angles     wrapped to ]-pi, pi]
  sensors    x along the segment, away from its proximal joint; y = x turned +90 deg in
             the motion plane; accelerometers read specific force (at rest, hanging:
             x = -g, y = 0) in m/s^2; gyroscopes read rad/s
  layouts    presets D2A, DA, IAG, I2A (paper Table 2, geometry of Table 3) or a .toml file
"""

METHOD_HELP = ("ekf | c-ekf | erpf | c-erpf | bootstrap | rbpf (online filters; default c-erpf: the "
               "paper's constrained extended regularised particle filter; rbpf: Rao-Blackwellised "
               "PF over transition regimes, use with --transition human) | rbpf-smoother | "
               "map-smoother (offline, over the whole recording, with --transition human; "
               "map-smoother: best on I2A arm motion) | lag-smoother (streaming MAP fits, each "
               "sample answered --lag seconds late; with --transition human) | refit-filter (online: "
               "a C-EKF re-anchored by those fits every --every seconds, each sample answered at once; "
               "with --transition human) | refit-rbpf (online: an RBPF, --particles default 512, "
               "re-anchored by those fits where their split disagrees; with --transition human-reverting) | "
               "refit-pool (online: the equal-weight pool of refit-filter's and refit-rbpf's answers "
               "from one run, bands widened by their disagreement; with --transition human-reverting: "
               "the one online method measured within every figure on reaching and sinusoidal motion)")
MOTION_CHOICES = ("protocol", "reaching", "sinusoidal")
TRANSITIONS = ("layout", "human", "human-reverting")
TRANSITION_HELP = ("transition model: 'layout' (default: the layout's, the paper's Q for the presets) "
                   "or 'human' (hold / slow / moving regimes fitted to simulated arm motion; "
                   "what rbpf, rbpf-smoother and map-smoother are for) or 'human-reverting' "
                   "(human's regimes with velocity reversion: the best online figures, for "
                   "refit-pool, refit-filter, lag-smoother --lag 0 and, on reaching-like motion, rbpf; "
                   "not for the particle filters)")


def _estimator_args(p, seed_help):
    """The options every reconstructing command shares."""
    p.add_argument("--layout", default="I2A", help="preset or layout .toml (default I2A)")
    p.add_argument("--method", default="c-erpf", help=METHOD_HELP)
    p.add_argument("--particles", type=_positive_int, default=None,
                   help="particle count (default 3000; rbpf, rbpf-smoother, map-smoother 1024; refit-rbpf, refit-pool 512)")
    p.add_argument("--transition", default="layout", choices=TRANSITIONS, help=TRANSITION_HELP)
    p.add_argument("--seed", type=int, default=0, help=seed_help)
    p.add_argument("--window", type=_nonnegative_float, default=None, metavar="SECONDS",
                   help="estimate in windows of this many seconds (10 s of overlap each side, "
                        "every sample kept once; bounded memory): default 300 for the offline "
                        "methods (rbpf-smoother, map-smoother: ~100 MiB per minute otherwise), "
                        "the whole recording for the online filters; 0: the whole recording")
    p.add_argument("--lag", type=_nonnegative_float, default=None, metavar="SECONDS",
                   help="lag-smoother: answer each sample at least this many seconds late, at most "
                        "one second more (default 2; 0: within a second)")
    p.add_argument("--every", type=_positive_float, default=None, metavar="SECONDS",
                   help="lag-smoother, refit-filter, refit-rbpf, refit-pool: seconds between the fits of the "
                        "last 30 s (default 1 for lag-smoother, else 0.5; fewer fits cost less and answer worse)")
    p.add_argument("--regime-rounds", type=_nonnegative_int, default=None, metavar="N",
                   help="map-smoother, lag-smoother and the refit methods with regimes: rounds of the regime refinement "
                        "(each step's own Q from the regimes' posterior; default 1, 0: off; "
                        "README, 'Methods in brief')")
    p.add_argument("--raw-sd", action="store_true",
                   help="rbpf, rbpf-smoother, map-smoother, lag-smoother and the refit methods: report the method's own sd, without the motion "
                        "model's sd calibration factors (see README, 'Honest bands')")


def _fmt(description):
    return dict(description=description, epilog=CONVENTIONS,
                formatter_class=argparse.RawDescriptionHelpFormatter)


def _whole_number(least: int, what: str):
    """An argparse type: a whole number of at least ``least`` (``what`` names the range)."""
    def parse(s):
        try:
            v = int(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {s!r}") from None
        if v < least:
            raise argparse.ArgumentTypeError(f"expected {what}, got {v}")
        return v
    return parse


_positive_int = _whole_number(1, "a positive number")
_nonnegative_int = _whole_number(0, "zero or a positive whole number")


DEFAULT_OFFLINE_WINDOW = 300.0


def _window(a):
    """Seconds per window for ``estimate``/``batch`` (None: the whole recording)."""
    from ..estimators import OFFLINE_METHODS

    if a.window is None:
        return DEFAULT_OFFLINE_WINDOW if a.method.lower() in OFFLINE_METHODS else None
    return a.window or None


def _nonnegative_float(s):
    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {s!r}") from None
    if not v >= 0:
        raise argparse.ArgumentTypeError(f"expected zero or a positive number, got {v}")
    return v


def _smoother_options(a) -> dict:
    """--lag, --every and --regime-rounds as estimator options, only when given (the
    defaults live in FixedLagSmoother, RefitFilter and MAPSmoother)."""
    out = {} if a.lag is None else {"lag_s": a.lag}
    if getattr(a, "every", None) is not None:
        out["every_s"] = a.every
    if getattr(a, "regime_rounds", None) is not None:
        out["regime_rounds"] = a.regime_rounds
    return out


def _positive_float(s):
    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {s!r}") from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {v}")
    return v


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="limbkin", **_fmt(
        "Angular kinematics of a two-segment limb (upper arm + forearm) from accelerometers "
        "worn on the forearm (Villeneuve et al., IEEE Access 2017, and beyond)."))
    from .. import __version__

    p.add_argument("--version", action="version", version=f"limbkin {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    s = sub.add_parser("simulate", help="simulate a recording (paper §IV-A protocol)", **_fmt(
        "Simulate sagittal arm motion (forearm only, straight arm, reaching; slow, intermediate, "
        "very fast) and the readings of a layout's sensors with Gaussian noise (Table 3)."))
    s.add_argument("--layout", default="I2A", help="preset (D2A, DA, IAG, I2A) or layout .toml (default I2A)")
    s.add_argument("--seed", type=int, default=1, help="random seed for motion and noise (default 1)")
    s.add_argument("--duration", type=_positive_float, default=50.0, help="seconds (default 50)")
    s.add_argument("--rate", type=_positive_float, default=50.0, help="samples per second, Hz (default 50)")
    s.add_argument("-o", "--output", required=True, help="recording CSV to write (time, sensor columns)")
    s.add_argument("--truth", help="truth CSV to write (time, phi1 ... alpha2)")
    s.add_argument("--motion", default="protocol", choices=MOTION_CHOICES,
                   help="protocol (paper §V-A, default) | reaching (min-jerk moves between random "
                   "postures) | sinusoidal")

    e = sub.add_parser("estimate", help="reconstruct the kinematics from a recording", **_fmt(
        "Estimate angle, angular velocity and acceleration of both segments, with standard "
        "deviations, sample by sample."))
    e.add_argument("recording", help="recording CSV: time (s), then NAME_x, NAME_y (m/s^2) per "
                   "accelerometer and NAME (rad/s) per gyroscope")
    _estimator_args(e, "random seed of the filter (default 0)")
    e.add_argument("--ess-threshold", type=float, default=0.5,
                   help="resample when ESS < this fraction of the particles (default 0.5)")
    e.add_argument("--resampling", default="systematic",
                   help="systematic | multinomial | stratified | residual (default systematic)")
    e.add_argument("--backend", default="numba", help="numba (compiled, default) | numpy (reference)")
    e.add_argument("--init-from", help="truth CSV whose first row is the initial state x0; "
                   "without it the prior uses no ground truth (at rest, posture from the first sample)")
    e.add_argument("-o", "--output", required=True, help="estimate CSV to write")

    v = sub.add_parser("evaluate", help="score an estimate against the truth", **_fmt(
        "Per component: score = mean |error| / range of the truth (the paper's measure), RMSE, "
        "and the fraction of samples whose truth lies within ±1σ and ±2σ."))
    v.add_argument("estimate", help="estimate CSV")
    v.add_argument("truth", help="truth CSV with the same time stamps")
    v.add_argument("--json", action="store_true", help="print JSON instead of a table")

    r = sub.add_parser("reproduce", help="reproduce the paper's Table 4 or 5", **_fmt(
        "Run the simulation study of §IV-C and print the table with the published numbers."))
    r.add_argument("--table", type=int, choices=(4, 5), required=True)
    r.add_argument("--runs", type=_positive_int, default=10, help="simulated recordings (default 10)")
    r.add_argument("--particles", type=_positive_int, default=None,
                   help="particles of every particle method (default: 3000; RBPF methods 1024)")
    r.add_argument("--seed", type=int, default=0, help="first run's seed (default 0)")
    r.add_argument("--duration", type=_positive_float, default=50.0, help="seconds per run (default 50)")
    r.add_argument("--workers", type=_positive_int, help="parallel runs (default: all cores)")
    r.add_argument("--motion", default="protocol", choices=MOTION_CHOICES,
                   help="simulated motion: the paper's protocol (default), or free reaching / "
                   "sinusoidal arm motion (harder for the I2A upper-arm/elbow split)")
    r.add_argument("--methods", help="Table 5 rows, comma-separated METHOD, METHOD+human (with "
                   "the human-motion transition) or METHOD+human-reverting; default: ekf, c-ekf, erpf, c-erpf, "
                   "rbpf+human, rbpf+human-reverting, refit-filter+human, refit-filter+human-reverting, "
                   "refit-rbpf+human-reverting, refit-pool+human-reverting, rbpf-smoother+human, "
                   "map-smoother+human, lag-smoother+human")
    r.add_argument("--lag", type=_nonnegative_float, default=None, metavar="SECONDS",
                   help="the lag-smoother rows' delay (default 2; 0: within a second)")
    r.add_argument("--json", help="also write the full results to this JSON file")

    pl = sub.add_parser("plot", help="plot an estimate with ±σ bands", **_fmt(
        "Angles, velocities and accelerations of both segments with ±1σ and ±2σ bands, the "
        "truth overlaid when given."))
    pl.add_argument("estimate", help="estimate CSV")
    pl.add_argument("--truth", help="truth CSV")
    pl.add_argument("-o", "--output", required=True, help="image to write (.png, .svg, .pdf)")

    bt = sub.add_parser("batch", help="reconstruct many recordings at once on all cores", **_fmt(
        "Estimate several recordings together (one filter per recording, spread over the "
        "cores); the k-th recording uses seed SEED + k, and each result is identical to "
        "running `limbkin estimate` on it alone with that seed."))
    bt.add_argument("recordings", nargs="+", help="recording CSVs (same layout)")
    _estimator_args(bt, "seed of the first recording (default 0)")
    bt.add_argument("--workers", type=_positive_int, help="parallel filters (default: all cores)")
    bt.add_argument("-o", "--outdir", required=True,
                    help="folder for the estimates (NAME.est.csv for each NAME.csv)")

    ex = sub.add_parser("export", help="export estimated angles to OpenSim (.mot)", **_fmt(
        "Write phi1 and phi2 of an estimate (or truth) CSV as OpenSim coordinates "
        "arm_flex_<side> and elbow_flex_<side>, in degrees, in a .mot storage file."))
    ex.add_argument("estimate", help="estimate or truth CSV")
    ex.add_argument("--side", default="r", choices=("r", "l"), help="body side of the coordinates")
    ex.add_argument("-o", "--output", required=True, help=".mot file to write")

    cv = sub.add_parser("convert", help="read a raw export through a layout's mapping, write a recording CSV",
                        **_fmt("Read another system's CSV/TSV through the [recording] mapping of a "
                               "layout .toml (columns, signs, units, tilt, resampling; see README) and "
                               "write the recording CSV of the core format, with a repair report."))
    cv.add_argument("raw", help="raw CSV/TSV export")
    cv.add_argument("--layout", required=True, help="layout .toml with a [recording] table")
    cv.add_argument("-o", "--output", required=True, help="recording CSV to write")
    cv.add_argument("--report", help="JSON file for the repair summary")

    rf = sub.add_parser("reference", help="truth kinematics from motion capture (markers or quaternions)",
                        **_fmt("Write a truth CSV (phi1 ... alpha2) from motion capture: marker "
                               "trajectories (motion plane by PCA, paper §V-A) or segment "
                               "orientation quaternions of a hinge chain. Velocities and "
                               "accelerations: numerical differentiation + 8 Hz Butterworth."))
    rsub = rf.add_subparsers(dest="source", metavar="SOURCE")
    rsub.required = True
    mk = rsub.add_parser("markers", help="shoulder, elbow and wrist markers (CSV, TSV or BIDS motion TSV)")
    mk.add_argument("file", help="a C3D file, or a marker table: columns NAME_POS_x/y/z or "
                    "NAME_x/y/z; a BIDS *_motion.tsv takes its time base from its JSON / channels table")
    mk.add_argument("--shoulder", required=True)
    mk.add_argument("--elbow", required=True)
    mk.add_argument("--wrist", required=True)
    mk.add_argument("--time-column", default="time", help="time column (s) for non-BIDS tables")
    mk.add_argument("--vertical", default="0,0,1", help="the lab's upward direction (default 0,0,1)")
    mk.add_argument("--forward", help="a lab forward direction, to fix the plane's orientation")
    qt = rsub.add_parser("quaternions", help="segment orientations (w, x, y, z) of a hinge chain")
    qt.add_argument("upper", help="table with segment 1's orientation")
    qt.add_argument("forearm", help="table with segment 2's orientation (interpolated onto "
                    "segment 1's time stamps if they differ)")
    qt.add_argument("--delimiter", default=None, help="default: tab for .tsv, else comma")
    qt.add_argument("--header-rows", type=int, default=1)
    qt.add_argument("--time-column", type=int, default=1, help="1-based (default 1)")
    qt.add_argument("--columns", default="2,3,4,5", help="1-based columns of w, x, y, z (default 2,3,4,5)")
    qt.add_argument("--axis", help="hinge axis in segment 1's frame, e.g. 0,0,1 (default: estimated)")
    qt.add_argument("--flip", action="store_true", help="reverse the sign of both angles")
    for sp in (mk, qt):
        sp.add_argument("--rate", type=_positive_float, help="output rate, Hz (default: the source's)")
        sp.add_argument("--max-gap", type=int, default=10, help="longest gap filled, in source samples")
        sp.add_argument("-o", "--output", required=True, help="truth CSV to write")

    cb = sub.add_parser("calibrate", help="fit geometry, tilts and noise; write a layout .toml", **_fmt(
        "Fit L, each accelerometer's distance and mounting tilt, and every channel's noise "
        "variance from a recording with a reference (least squares); without a reference, "
        "tilts and noise from rest phases (rest posture assumed hanging, straight)."))
    cb.add_argument("recording", help="recording CSV, or a raw export the layout maps")
    cb.add_argument("--layout", required=True, help="preset or layout .toml (the starting values)")
    cb.add_argument("--reference", help="truth CSV (phi1 ... alpha2), interpolated onto the recording's times")
    cb.add_argument("--sync", type=float, default=0.0,
                    help="also find the reference's time offset within +-SYNC seconds")
    cb.add_argument("--reference-out", help="also write the reference shifted by the offset found "
                    "(on the recording's times), for evaluating estimates against it")
    cb.add_argument("--fit-q", action="store_true", help="with --reference: also set the transition "
                    "variances q to their maximum-likelihood values on the reference trajectory")
    cb.add_argument("--fit-posture", action="store_true", help="with --reference: also write a "
                    "posture prior (the reference angles' circular mean and sd; used by rbpf, "
                    "rbpf-smoother and map-smoother, limbkin.model.posture)")
    cb.add_argument("-o", "--output", required=True, help="calibrated layout .toml to write")

    mg = sub.add_parser("merge", help="merge recording CSVs of different sensors onto one time base",
                        **_fmt("Merge recording CSVs (e.g. one per IMU, each from `limbkin convert`) "
                               "into one: the first file's time stamps are the time base; every "
                               "other file's channels are interpolated onto it, and samples farther "
                               "than --max-gap from that file's own samples are missing."))
    mg.add_argument("recordings", nargs="+", help="recording CSVs with distinct channel names")
    mg.add_argument("--max-gap", type=_positive_float, default=0.1, help="seconds (default 0.1)")
    mg.add_argument("-o", "--output", required=True, help="merged recording CSV")

    d = sub.add_parser("diagram", help="draw the chain's geometry and conventions", **_fmt(
        "Draw the 2-link chain of paper Fig. 1 with the sensor axes and angle conventions."))
    d.add_argument("-o", "--output", required=True, help="image to write (.png, .svg)")

    dm = sub.add_parser("demo", help="the quick start: simulate I2A, reconstruct with C-ERPF, score, plot",
                        **_fmt("Simulate an I2A recording, reconstruct it with C-ERPF, print the "
                               "scores and write the files and plot into a folder."))
    dm.add_argument("--out", default="limbkin-demo", help="folder to write into (default limbkin-demo)")
    dm.add_argument("--seed", type=int, default=1)
    dm.add_argument("--particles", type=_positive_int, default=3000)
    return p


# ---- commands ---------------------------------------------------------------------------
def _progress(total, desc):
    if not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return lambda it: tqdm(it, total=total, desc=desc, unit="sample", leave=False, file=sys.stderr)


def cmd_simulate(a):
    from ..io import write_recording, write_truth
    from ..model import LimbModel
    from ..simulate import simulate

    model = LimbModel.load(a.layout)
    rec = simulate(model, a.duration, a.rate, a.seed, motion=a.motion)
    write_recording(a.output, rec.time, rec.Z, rec.channels)
    if a.truth:
        write_truth(a.truth, rec.time, rec.truth)
    print(f"wrote {a.output} ({len(rec.time)} samples, {', '.join(rec.channels)})"
          + (f" and {a.truth}" if a.truth else ""))


def _is_core_recording(path, channels) -> bool:
    """True if the file's header is the core recording format (time, then the channels):
    such a file is read as a recording even when the layout also maps raw exports."""
    try:
        with open(path, newline="") as fh:
            head = [c.strip() for c in fh.readline().split(",")]
    except OSError:
        return False
    return bool(head) and head[0] == "time" and set(channels) <= set(head)


def load_recording(recording, layout, report=None):
    """The model and (time, Z) of a recording: the core CSV format, or a raw file read
    through the layout's [recording] mapping (repair summary printed, and saved as JSON to
    ``report`` if given)."""
    from ..io import read_recording
    from ..io.raw import format_from_toml, read_raw
    from ..model import LimbModel

    model = LimbModel.load(layout)
    fmt = format_from_toml(layout) if str(layout).lower().endswith(".toml") else None
    if fmt is None or _is_core_recording(recording, model.channels):
        return model, read_recording(recording, model.channels)
    t, Z, reports = read_raw(recording, fmt, model)
    summary = {}
    for name, rep in reports.items():
        if rep is not None:
            print(f"limbkin: {rep.summary(name)}", file=sys.stderr)
            summary[name] = rep.as_dict()
    if report:
        Path(report).write_text(json.dumps({"recording": str(recording), "rate": fmt.rate,
                                            "samples": len(t), "sensors": summary}, indent=1))
    return model, (t, Z)


def _with_transition(model, transition):
    """The model with the transition chosen on the command line."""
    if transition in (None, "layout"):
        return model
    from ..model import with_regimes
    from ..model.regimes import BUILTIN

    return with_regimes(model, BUILTIN[transition])


def _note_unused_posture(model, method):
    """One line on stderr when the layout carries a posture prior the method ignores."""
    from ..estimators import POSTURE_METHODS

    if model.posture is not None and method.lower() not in POSTURE_METHODS:
        print(f"limbkin: note: {method} does not use the layout's posture prior "
              f"(only {', '.join(POSTURE_METHODS)} do)", file=sys.stderr)


def run_estimate(recording, layout, method, particles, seed, out, init_from=None,
                 transition="layout", **opts):
    from ..estimators import estimate
    from ..io import read_initial_state, write_estimate

    model, (t, Z) = load_recording(recording, layout)
    model = _with_transition(model, transition)
    _note_unused_posture(model, method)
    x0 = read_initial_state(init_from) if init_from else None
    res = estimate(method, model, t, Z, n_particles=particles, seed=seed, x0=x0,
                   progress=_progress(len(t), method), **opts)
    write_estimate(out, res)
    return res


def cmd_estimate(a):
    res = run_estimate(a.recording, a.layout, a.method, a.particles, a.seed, a.output, a.init_from,
                       a.transition, ess_threshold=a.ess_threshold, resampling_scheme=a.resampling,
                       backend=a.backend, calibrated_sd=not a.raw_sd, window_s=_window(a),
                       **_smoother_options(a))
    extra = ""
    if res.is_particle:
        extra = (f"; mean ESS {res.ess.mean():.0f} of {res.n_particles}, resampled at "
                 f"{res.resampled.mean():.0%} of samples")
        if res.collapsed.any():
            extra += f"; {res.collapsed.sum()} samples collapsed (flagged)"
    if res.n_missing.any():
        extra += f"; {int((res.n_missing > 0).sum())} samples with missing channels (flagged)"
    print(f"wrote {a.output} ({len(res.time)} samples, {res.method}{extra}; "
          f"log-likelihood {res.loglik:.1f})")


def _aligned(est_path, truth_path):
    import numpy as np

    from ..errors import InputError
    from ..io import read_states

    te, Xe, sd = read_states(est_path, with_sd=True)
    tt, Xt, _ = read_states(truth_path)
    idx = np.searchsorted(tt, te)
    idx = np.clip(idx, 0, len(tt) - 1)
    lo = np.clip(idx - 1, 0, len(tt) - 1)
    near = np.where(np.abs(tt[lo] - te) < np.abs(tt[idx] - te), lo, idx)
    bad = np.abs(tt[near] - te) > 1e-6 * max(1.0, float(np.abs(te).max()))
    if bad.any():
        i = int(np.argmax(bad))
        raise InputError(f"{est_path}: row {i + 2}: time {te[i]} has no matching time in {truth_path}")
    return te, Xe, sd, Xt[near]


def cmd_evaluate(a):
    from ..metrics import evaluate, format_table

    _, Xe, sd, Xt = _aligned(a.estimate, a.truth)
    scores = evaluate(Xe, Xt, sd)
    print(json.dumps(scores, indent=2) if a.json else format_table(scores))


def cmd_reproduce(a):
    from ..errors import InputError
    from ..reproduce import format_reproduction, reproduce

    prog = None
    if sys.stderr.isatty():
        from tqdm import tqdm

        prog = lambda futs: tqdm(futs, desc=f"table {a.table}", unit="run", file=sys.stderr, leave=False)  # noqa: E731
    methods = None
    if a.methods:
        from ..estimators import METHODS

        methods = [m.strip().lower() for m in a.methods.split(",") if m.strip()]
        bad = [m for m in methods if m.split("+")[0] not in METHODS
               or m.split("+")[1:] not in ([], *([t] for t in TRANSITIONS[1:]))]
        if bad:
            raise InputError(f"--methods: unknown method '{bad[0]}': expected some of {', '.join(METHODS)}")
    res = reproduce(a.table, runs=a.runs, particles=a.particles, seed=a.seed, duration=a.duration,
                    workers=a.workers, progress=prog, motion=a.motion, methods=methods, lag_s=a.lag)
    print(format_reproduction(a.table, res, a.runs, a.particles, a.motion, a.lag))
    if a.json:
        def conv(o):
            return o.tolist() if hasattr(o, "tolist") else o
        Path(a.json).write_text(json.dumps({k: {"mean": {m: conv(v) for m, v in r["mean"].items()},
                                                "sd": {m: conv(v) for m, v in r["sd"].items()},
                                                "runs": r["runs"]} for k, r in res.items()}, indent=1))


def cmd_plot(a):
    from ..io import read_states
    from ..plotting import plot_estimate

    te, Xe, sd, title, Xt = *read_states(a.estimate, with_sd=True), Path(a.estimate).name, None
    if a.truth:
        from ..metrics import evaluate

        _, _, _, Xt = _aligned(a.estimate, a.truth)
        s = evaluate(Xe, Xt, sd)["score"]
        title += "   score φ1 {phi1:.3f}  φ2 {phi2:.3f}  ω1 {omega1:.3f}  ω2 {omega2:.3f}".format(**s)
    plot_estimate(a.output, te, Xe, sd, Xt, title=title)
    print(f"wrote {a.output}")


def cmd_batch(a):
    from ..batch import run_batch
    from ..errors import InputError
    from ..io import write_estimate
    from ..model import LimbModel

    model = _with_transition(LimbModel.load(a.layout), a.transition)
    _note_unused_posture(model, a.method)
    outdir = Path(a.outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    names = [Path(r).stem for r in a.recordings]
    if len(set(names)) != len(names):
        raise InputError("batch: recordings must have distinct file names (outputs are NAME.est.csv)")
    jobs = [(model, *load_recording(r, a.layout)[1]) for r in a.recordings]
    prog = None
    if sys.stderr.isatty():
        from tqdm import tqdm

        prog = lambda futs: tqdm(futs, desc="batch", unit="recording", file=sys.stderr, leave=False)  # noqa: E731
    results = run_batch(jobs, a.method, n_particles=a.particles, seed=a.seed, workers=a.workers,
                        progress=prog, calibrated_sd=not a.raw_sd, window_s=_window(a),
                        **_smoother_options(a))
    for name, res in zip(names, results):
        write_estimate(outdir / f"{name}.est.csv", res)
    print(f"wrote {len(results)} estimates to {outdir} ({results[0].method}, seeds "
          f"{a.seed}..{a.seed + len(results) - 1})")


def cmd_convert(a):
    from ..errors import InputError
    from ..io import write_recording

    if not str(a.layout).lower().endswith(".toml"):
        raise InputError(f"--layout: convert needs a layout .toml with a [recording] table, got {a.layout!r}")
    model, (t, Z) = load_recording(a.raw, a.layout, report=a.report)
    write_recording(a.output, t, Z, model.channels)
    print(f"wrote {a.output} ({len(t)} samples, {', '.join(model.channels)})"
          + (f" and {a.report}" if a.report else ""))


def _vec3(text, what):
    from ..errors import InputError

    try:
        v = [float(x) for x in text.split(",")]
    except ValueError:
        v = []
    if len(v) != 3:
        raise InputError(f"{what}: expected three comma-separated numbers, got {text!r}")
    return v


def cmd_reference(a):
    import numpy as np

    from ..errors import InputError
    from ..io import write_truth
    from ..io.csvfiles import check_increasing
    from ..io.resample import uniform_grid
    from ..reference import angles_from_markers, angles_from_quaternions, angles_on_grid, kinematics
    from ..reference.readers import bids_time, marker, numeric, read_table

    if a.source == "markers" and a.file.lower().endswith(".c3d"):
        from ..reference.readers import read_c3d

        t, pts = read_c3d(a.file)
        for n in (a.shoulder, a.elbow, a.wrist):
            if n not in pts:
                raise InputError(f"{a.file}: no marker {n!r} (labels: {', '.join(pts)})")
        S, E, W = (pts[n] for n in (a.shoulder, a.elbow, a.wrist))
    elif a.source == "markers":
        df = read_table(a.file)
        if a.file.endswith("_motion.tsv"):
            t = bids_time(a.file, len(df))
        elif a.time_column in df.columns:
            t = numeric(df[a.time_column])
        else:
            raise InputError(f"{a.file}: no time column {a.time_column!r} (not a BIDS *_motion.tsv)")
        S, E, W = (marker(df, n, a.file) for n in (a.shoulder, a.elbow, a.wrist))
    if a.source == "markers":
        p1, p2, info = angles_from_markers(S, E, W, _vec3(a.vertical, "--vertical"),
                                           _vec3(a.forward, "--forward") if a.forward else None,
                                           a.max_gap)
        extra = f"plane normal {np.round(info['normal'], 3).tolist()}"
    else:
        tabs = [read_table(f, a.delimiter, a.header_rows) for f in (a.upper, a.forearm)]
        cols = [int(c) - 1 for c in a.columns.split(",")]
        if len(cols) != 4:
            raise InputError(f"--columns: expected four column numbers (w, x, y, z), got {a.columns!r}")
        t, t2 = (numeric(tab.iloc[:, a.time_column - 1]) for tab in tabs)
        q1, q2 = (numeric(tab.iloc[:, cols]) for tab in tabs)
        if len(t) != len(t2) or np.nanmax(np.abs(t - t2)) > 1e-9:
            from ..reference import quaternions_on_grid

            q2 = quaternions_on_grid(t2, q2, t)   # segment 2 onto segment 1's time stamps
        p1, p2, info = angles_from_quaternions(q1, q2, _vec3(a.axis, "--axis") if a.axis else None,
                                               a.max_gap)
        if a.flip:
            p1, p2 = -p1, -p2
        extra = (f"hinge axis {np.round(info['axis'], 3).tolist()}, {info['invalid']} invalid "
                 "orientations")
    check_increasing(t, a.upper if a.source == "quaternions" else a.file, "time", 1)
    rate = a.rate or 1.0 / float(np.median(np.diff(t)))
    grid = uniform_grid(t[0], t[-1], rate)
    X = kinematics(angles_on_grid(t, p1, grid), angles_on_grid(t, p2, grid), rate)
    write_truth(a.output, grid, X)
    print(f"wrote {a.output} ({len(grid)} samples at {rate:.2f} Hz; {extra}; {info['filled']} "
          f"samples filled across short gaps, {info['missing']} left missing)")


def cmd_calibrate(a):
    import tomllib

    import numpy as np

    from dataclasses import replace

    from ..calibration import calibrate_at_rest, calibrate_with_reference, layout_toml, reference_at
    from ..errors import InputError
    from ..io import read_states

    model, (t, Z) = load_recording(a.recording, a.layout)
    if a.reference:
        tr, Xr, _ = read_states(a.reference)
        cal = calibrate_with_reference(model, t, Z, reference_at(t, tr, Xr), sync_max_s=a.sync)
        Xs = reference_at(t, tr, Xr, cal.offset_s)   # the reference shifted by the offset found
        if a.reference_out:
            from ..io import write_truth

            write_truth(a.reference_out, t, Xs)
        if a.fit_q:
            from ..model import fit_transition_q, with_q

            q = fit_transition_q([(t, Xs)], kappa=model.kappa)
            cal = replace(cal, model=with_q(cal.model, q))
            print("transition q (ML on the reference): " + ", ".join(f"{v:.3g}" for v in q))
        if a.fit_posture:
            from ..model import fit_posture, with_posture

            post = fit_posture([(t, Xs)])
            cal = replace(cal, model=with_posture(cal.model, post))
            print(f"posture prior (reference): phi1 {post.mean[0]:.3f} +- {post.sd[0]:.3f} rad, "
                  f"phi2 {post.mean[1]:.3f} +- {post.sd[1]:.3f} rad")
    else:
        if a.fit_q or a.fit_posture:
            raise InputError(f"{'--fit-q' if a.fit_q else '--fit-posture'} needs --reference "
                             "(the states it fits)")
        cal = calibrate_at_rest(model, t, Z)
    doc = tomllib.loads(Path(a.layout).read_text()) if str(a.layout).lower().endswith(".toml") else None
    Path(a.output).write_text(layout_toml(cal, doc))
    print(cal.report())
    print(f"wrote {a.output}")


def cmd_merge(a):
    import numpy as np

    from ..errors import InputError
    from ..io import read_recording, write_recording
    from ..io.resample import to_uniform

    base_t, names, cols = None, [], []
    for path in a.recordings:
        with open(path) as fh:
            header = [c.strip() for c in fh.readline().split(",")]
        chans = header[1:]
        dup = set(chans) & set(names)
        if dup:
            raise InputError(f"{path}: channel {sorted(dup)[0]!r} also comes from an earlier file")
        t, Z = read_recording(path, chans, warn=lambda m: None)
        if base_t is None:
            base_t = t
            cols.append(Z)
        else:
            cols.append(to_uniform(t, Z, base_t, a.max_gap, holds=False)[0])
        names += chans
    Z = np.column_stack(cols)
    write_recording(a.output, base_t, Z, names)
    miss = int(np.isnan(Z).any(axis=1).sum())
    print(f"wrote {a.output} ({len(base_t)} samples, {', '.join(names)}; {miss} with missing channels)")


def cmd_export(a):
    from ..io import read_states, write_mot

    t, X, _ = read_states(a.estimate)
    write_mot(a.output, t, X[:, 0], X[:, 3], side=a.side, name=Path(a.estimate).stem)
    print(f"wrote {a.output} ({len(t)} rows: arm_flex_{a.side}, elbow_flex_{a.side}, degrees)")


def cmd_diagram(a):
    from ..plotting import plot_geometry

    plot_geometry(a.output)
    print(f"wrote {a.output}")


def cmd_demo(a):
    import time

    from ..io import write_recording, write_truth
    from ..metrics import evaluate, format_table
    from ..model import LimbModel
    from ..plotting import plot_estimate
    from ..simulate import simulate

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    model = LimbModel.preset("I2A")
    rec = simulate(model, 50.0, 50.0, a.seed)
    write_recording(out / "recording.csv", rec.time, rec.Z, rec.channels)
    write_truth(out / "truth.csv", rec.time, rec.truth)
    print(f"simulated {out / 'recording.csv'}: I2A (two forearm accelerometers), 50 s at 50 Hz, seed {a.seed}")
    t0 = time.perf_counter()
    res = run_estimate(out / "recording.csv", "I2A", "c-erpf", a.particles, 0, out / "estimate.csv")
    dt = time.perf_counter() - t0
    print(f"reconstructed with C-ERPF, {a.particles} particles, in {dt:.1f} s "
          f"({len(rec.time) / 50.0 / dt:.1f}x real time, no ground truth used) -> {out / 'estimate.csv'}")
    scores = evaluate(res.mean, rec.truth, res.sd)
    print(format_table(scores))
    plot_estimate(out / "estimate.png", res.time, res.mean, res.sd, rec.truth,
                  title="C-ERPF on simulated I2A data (seed {})".format(a.seed))
    print(f"plot: {out / 'estimate.png'}")


COMMANDS = {"simulate": cmd_simulate, "estimate": cmd_estimate, "evaluate": cmd_evaluate,
            "reproduce": cmd_reproduce, "plot": cmd_plot, "diagram": cmd_diagram, "demo": cmd_demo,
            "batch": cmd_batch, "export": cmd_export, "convert": cmd_convert,
            "reference": cmd_reference, "calibrate": cmd_calibrate,
            "merge": cmd_merge}


def main(argv=None) -> int:
    from ..errors import InputError

    parser = build_parser()
    a = parser.parse_args(argv)
    try:
        COMMANDS[a.command](a)
    except InputError as e:
        print(f"limbkin: error: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into e.g. `head`
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as e:  # unreadable / unwritable paths named by the user
        print(f"limbkin: error: {e.filename or ''}: {e.strerror or e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("limbkin: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
