"""The study commands: simulate, evaluate, plot, reproduce, diagram, demo."""
from __future__ import annotations

import json
import sys
from pathlib import Path

from ..errors import InputError
from .common import MOTION_CHOICES, TRANSITIONS, fmt, nonnegative_float, positive_float, positive_int


def add_parsers(sub) -> dict:
    """Add this group's commands to ``sub``; returns {name: function}."""
    s = sub.add_parser("simulate", help="simulate a recording (paper §IV-A protocol)", **fmt(
        "Simulate sagittal arm motion (forearm only, straight arm, reaching; slow, intermediate, "
        "very fast) and the readings of a layout's sensors with Gaussian noise (Table 3)."))
    s.add_argument("--layout", default="I2A", help="preset (D2A, DA, IAG, I2A, IA) or layout .toml (default I2A)")
    s.add_argument("--seed", type=int, default=1, help="random seed for motion and noise (default 1)")
    s.add_argument("--duration", type=positive_float, default=50.0, help="seconds (default 50)")
    s.add_argument("--rate", type=positive_float, default=50.0, help="samples per second, Hz (default 50)")
    s.add_argument("-o", "--output", required=True, help="recording CSV to write (time, sensor columns)")
    s.add_argument("--truth", help="truth CSV to write (time, phi1 ... alpha2)")
    s.add_argument("--motion", default="protocol", choices=MOTION_CHOICES,
                   help="protocol (paper §V-A, default) | reaching (min-jerk moves between random "
                   "postures) | sinusoidal")

    v = sub.add_parser("evaluate", help="score an estimate against the truth", **fmt(
        "Per component: score = mean |error| / range of the truth (the paper's measure), RMSE, "
        "and the fraction of samples whose truth lies within ±1σ and ±2σ."))
    v.add_argument("estimate", help="estimate CSV")
    v.add_argument("truth", help="truth CSV with the same time stamps")
    v.add_argument("--json", action="store_true", help="print JSON instead of a table")

    r = sub.add_parser("reproduce", help="reproduce the paper's Table 4 or 5, or the generalisation protocol", **fmt(
        "Run the simulation study of §IV-C and print the table with the published numbers; "
        "--table generalisation scores the methods on motion families, geometries and layouts "
        "their fitted parts never saw (docs/generalisation.md)."))
    r.add_argument("--table", choices=("4", "5", "generalisation"), required=True,
                   help="4, 5 (the paper's), or generalisation")
    r.add_argument("--runs", type=positive_int, default=None,
                   help="simulated recordings per row (default 10; generalisation: 2 per cell)")
    r.add_argument("--particles", type=positive_int, default=None,
                   help="particles of every particle method (default: each method's own, `limbkin methods`)")
    r.add_argument("--seed", type=int, default=0, help="first run's seed (default 0)")
    r.add_argument("--duration", type=positive_float, default=None,
                   help="seconds per run (default 50; generalisation: 20)")
    r.add_argument("--workers", type=positive_int, help="parallel runs (default: all cores)")
    r.add_argument("--motion", default="protocol", choices=MOTION_CHOICES,
                   help="simulated motion: the paper's protocol (default), or free reaching / "
                   "sinusoidal arm motion (harder for the I2A upper-arm/elbow split)")
    r.add_argument("--methods", help="Table 5 rows, comma-separated METHOD, METHOD+human (with "
                   "the human-motion transition) or METHOD+human-reverting; default: ekf, c-ekf, erpf, c-erpf, "
                   "rbpf+human, rbpf+human-reverting, refit-filter+human, refit-filter+human-reverting, "
                   "refit-rbpf+human-reverting, refit-pool+human-reverting, rbpf-smoother+human, "
                   "map-smoother+human, lag-smoother+human")
    r.add_argument("--lag", type=nonnegative_float, default=None, metavar="SECONDS",
                   help="the lag-smoother rows' delay (default 2; 0: within a second)")
    r.add_argument("--json", help="also write the full results to this JSON file")

    pl = sub.add_parser("plot", help="plot an estimate with ±σ bands", **fmt(
        "Angles, velocities and accelerations of both segments with ±1σ and ±2σ bands, the "
        "truth overlaid when given."))
    pl.add_argument("estimate", help="estimate CSV")
    pl.add_argument("--truth", help="truth CSV")
    pl.add_argument("-o", "--output", required=True, help="image to write (.png, .svg, .pdf)")

    d = sub.add_parser("diagram", help="draw the chain's geometry and conventions", **fmt(
        "Draw the 2-link chain of paper Fig. 1 with the sensor axes and angle conventions."))
    d.add_argument("-o", "--output", required=True, help="image to write (.png, .svg)")

    dm = sub.add_parser("demo", help="the quick start: simulate I2A, reconstruct with the recommended method, score, plot",
                        **fmt("Simulate an I2A recording of reaching, reconstruct it with the offline "
                              "recommendation for I2A, print the scores and write the files and plot into a folder."))
    dm.add_argument("--out", default="limbkin-demo", help="folder to write into (default limbkin-demo)")
    dm.add_argument("--seed", type=int, default=1)

    return {"simulate": cmd_simulate, "evaluate": cmd_evaluate, "reproduce": cmd_reproduce, "plot": cmd_plot, "diagram": cmd_diagram, "demo": cmd_demo}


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

def aligned(est_path, truth_path):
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

    _, Xe, sd, Xt = aligned(a.estimate, a.truth)
    scores = evaluate(Xe, Xt, sd)
    print(json.dumps(scores, indent=2) if a.json else format_table(scores))

def cmd_reproduce(a):
    from ..errors import InputError
    from ..reproduce import format_reproduction, reproduce

    if a.table == "generalisation":
        a.runs, a.duration = a.runs or 2, a.duration or 20.0
        return _generalisation(a)
    a.table, a.runs, a.duration = int(a.table), a.runs or 10, a.duration or 50.0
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

def _generalisation(a):
    """``reproduce --table generalisation``: the protocol of :mod:`limbkin.evaluation`, on
    limbkin's and the held-out families at the Table 6 configuration-2 geometry (the full
    grid is experiments/generalisation.py's)."""
    from ..batch import process_pool
    from ..errors import InputError
    from ..evaluation import protocol as P
    from ..registry import METHODS
    from ..evaluation.report import format_tables

    methods = P.DEFAULT_METHODS
    if a.methods:
        methods = tuple(m.strip().lower() for m in a.methods.split(",") if m.strip())
        for m in methods:
            name, _, tr = m.partition("+")
            if name not in METHODS or (tr and tr not in TRANSITIONS[1:]):
                raise InputError(f"--methods: unknown method '{m}': expected METHOD or METHOD+TRANSITION "
                                 f"with METHOD one of {', '.join(METHODS)}")
    plan = P.Plan(geometries=("table6-2",), methods=methods, seeds=a.runs, duration=a.duration,
                  compare=() if a.methods else P.COMPARE_METHODS)
    log = (lambda s: print(s, file=sys.stderr, flush=True)) if sys.stderr.isatty() else None
    with process_pool(a.workers or 2) as pool:
        rows = P.run_protocol(plan, pool=pool, log=log)
    offline = [m for m, i in METHODS.items() if i.kind == "offline"]
    print(f"Generalisation protocol: I2A at Table 6 configuration 2, {a.runs} run(s) of {a.duration:g} s per "
          "cell (one per human subject)\n")
    print(format_tables(rows, offline))


def cmd_plot(a):
    from ..io import read_states
    from ..plotting import plot_estimate

    te, Xe, sd, title, Xt = *read_states(a.estimate, with_sd=True), Path(a.estimate).name, None
    if a.truth:
        from ..metrics import evaluate

        _, _, _, Xt = aligned(a.estimate, a.truth)
        s = evaluate(Xe, Xt, sd)["score"]
        title += "   score φ1 {phi1:.3f}  φ2 {phi2:.3f}  ω1 {omega1:.3f}  ω2 {omega2:.3f}".format(**s)
    plot_estimate(a.output, te, Xe, sd, Xt, title=title)
    print(f"wrote {a.output}")

def cmd_diagram(a):
    from ..plotting import plot_geometry

    plot_geometry(a.output)
    print(f"wrote {a.output}")

def cmd_demo(a):
    import time

    from ..api import recommend
    from ..io import write_recording, write_truth
    from ..metrics import evaluate, format_table
    from ..model import LimbModel
    from ..plotting import plot_estimate
    from ..simulate import simulate
    from .estimate import run_estimate

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    model = LimbModel.preset("I2A")
    rec = simulate(model, 50.0, 50.0, a.seed, motion="reaching")
    write_recording(out / "recording.csv", rec.time, rec.Z, rec.channels)
    write_truth(out / "truth.csv", rec.time, rec.truth)
    print(f"simulated {out / 'recording.csv'}: I2A (two forearm accelerometers), reaching, "
          f"50 s at 50 Hz, seed {a.seed}")
    r = recommend("I2A", "offline")
    t0 = time.perf_counter()
    res = run_estimate(out / "recording.csv", "I2A", out / "estimate.csv")
    dt = time.perf_counter() - t0
    print(f"reconstructed with {r.method} + {r.transition} (the offline recommendation for I2A) "
          f"in {dt:.1f} s, no ground truth used -> {out / 'estimate.csv'}")
    scores = evaluate(res.mean, rec.truth, res.sd)
    print(format_table(scores))
    plot_estimate(out / "estimate.png", res.time, res.mean, res.sd, rec.truth,
                  title=f"{r.method} on simulated I2A reaching (seed {a.seed})")
    print(f"plot: {out / 'estimate.png'}")
