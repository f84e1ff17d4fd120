"""Results on the RepoIMU pendulum (Szczęsna et al., ICCVG 2016; data set RepoIMU, folder
Pendulum): Tests 03-05, three trials each, in the layout of the paper's Tables 7/8.

For each trial: the reference is computed from the Vicon quaternions of segments 1 and 2
(hinge about the IMU z axis, :func:`limbkin.reference.angles_from_quaternions`), on a 50 Hz
grid common to both segments' files; the IMU channels are read from each segment's file
with sample-and-hold detection onto the same grid (:func:`limbkin.io.raw.read_raw`).
Configurations: **DA** (accelerometers on segments 1 and 2), **IAG** (accelerometer and
gyroscope on segment 2), **IA** (one accelerometer on segment 2).  Geometry (L, distances),
mounting tilts and noise variances come from :func:`limbkin.calibration.calibrate_with_reference`
on the first trial (Test03 Trial 1), with the reference's time offset searched within
+-0.3 s; every trial then gets its own offset with that geometry.  Bounds suit a joint
bending both ways: phi in [-pi, pi], |omega| <= 25 rad/s, |alpha| <= 400 rad/s^2.  Filters
start from the default prior (no ground truth; the chain hangs at rest at the start).
Rows ``rbpf+fitted``, ``refit-filter+fitted``, ``refit-rbpf+fitted``, ``refit-pool+fitted``,
``rbpf-smoother+fitted``, ``map-smoother+fitted`` and ``lag-smoother+fitted`` (beyond the
paper; ``lag-smoother`` answering each sample 2-3 s late as it streams, the refit methods
at once) use jump-Markov
transition regimes fitted to the first trial's reference, like the geometry, and sd factors
fitted on that trial (:func:`limbkin.calibration.calibrate_sd`).  Rows ``...+posture`` add a
posture prior fitted to the same reference (:func:`limbkin.model.fit_posture`: the angles'
circular mean and sd), which the RBPF's updates, the smoothers' MAP fits and the refit
methods' fits and bridging C-EKF (and RBPF) use, and their own sd factors.
"""
from __future__ import annotations

import argparse
import shlex
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

if __package__ in (None, ""):   # run as a script: the repository root on the path
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from experiments.common import markdown_header  # noqa: E402
from limbkin.cli.common import positive_int
from limbkin.calibration import apply_tilts, calibrate_sd, calibrate_with_reference, reference_at
from limbkin.errors import InputError
from limbkin.estimators import PARTICLE_METHODS, estimate
from limbkin.io.raw import RawFormat, SensorMapping, read_raw
from limbkin.io.resample import uniform_grid
from limbkin.metrics import evaluate
from limbkin.model import LimbModel, Sensor, fit_posture, fit_regimes, with_posture, with_regimes
from limbkin.registry import METHODS
from limbkin.model.kinematics import STATE_NAMES
from limbkin.reference import angles_from_quaternions, kinematics, quaternions_on_grid

TRIALS = [(t, k) for t in ("03", "04", "05") for k in (1, 2, 3)]
RATE = 50.0
BOUNDS = ((-np.pi, -25.0, -400.0, -np.pi, -25.0, -400.0), (np.pi, 25.0, 400.0, np.pi, 25.0, 400.0))
Q = (1e-4, 1e-2, 100.0)   # the pendulum's accelerations are larger than an arm's
# columns of the RepoIMU files (1-based): time, quaternion w x y z, acc x y z, gyro x y z
ACC, GYR = (6, 7), (11,)
SIGNS = (-1.0, -1.0)      # sensor +x points up towards the pivot: the model's x points away


def _acc(name, segment):
    return Sensor(name, "accelerometer", segment, 0.15, 0.05)


CONFIGS = {
    "DA": (_acc("acc1", "upper"), _acc("acc2", "forearm")),
    "IAG": (_acc("acc2", "forearm"), Sensor("gyr2", "gyroscope", "forearm", 0.0, 1e-3)),
    "IA": (_acc("acc2", "forearm"),),
}
SEGMENT_OF = {"acc1": 1, "acc2": 2, "gyr2": 2}


def _read_quaternions(path):
    import pandas as pd

    df = pd.read_csv(path, sep=";", skiprows=2, header=None, engine="python")
    t = pd.to_numeric(df[0], errors="coerce").to_numpy(float)
    q = df[[1, 2, 3, 4]].apply(pd.to_numeric, errors="coerce").to_numpy(float)
    return t, q


def trial_data(folder, test, trial, config):
    """(model, grid, Z, truth) of one trial and configuration."""
    folder = Path(folder)
    files = {s: folder / f"Pendulum_Test{test}_Trial{trial}_Segment_{s}.csv" for s in (1, 2)}
    for f in files.values():
        if not f.exists():
            raise InputError(f"{f}: file not found")
    (t1, q1), (t2, q2) = _read_quaternions(files[1]), _read_quaternions(files[2])
    grid = uniform_grid(max(t1[0], t2[0]), min(t1[-1], t2[-1]), RATE)
    p1, p2, _ = angles_from_quaternions(quaternions_on_grid(t1, q1, grid), quaternions_on_grid(t2, q2, grid),
                                        axis=(0.0, 0.0, 1.0))
    truth = kinematics(p1, p2, RATE)
    model = LimbModel(sensors=CONFIGS[config], upper_length=0.2, q=Q * 2, lower=BOUNDS[0],
                      upper=BOUNDS[1], name=f"pendulum-{config}")
    cols = []
    for s in model.sensors:
        one = LimbModel(sensors=(s,), name=s.name)
        fmt = RawFormat(delimiter=";", header_rows=2, time_column=1, rate=RATE, max_gap=0.1,
                        sensors=(SensorMapping(s.name, s.kind, ACC if s.kind == "accelerometer" else GYR,
                                               SIGNS if s.kind == "accelerometer" else (1.0,),
                                               1.0, 0.0),))
        _, Zs, _ = read_raw(files[SEGMENT_OF[s.name]], fmt, one, warn=lambda m: None, grid=grid)
        cols.append(Zs)
    return model, grid, np.column_stack(cols), truth


PAPER_METHODS = ("ekf", "c-ekf", "erpf", "c-erpf")
NEW_METHODS = ("rbpf+fitted", "refit-filter+fitted", "refit-rbpf+fitted", "refit-pool+fitted",
               "rbpf-smoother+fitted", "map-smoother+fitted", "lag-smoother+fitted", "rbpf+posture",
               "refit-filter+posture", "refit-rbpf+posture", "refit-pool+posture",
               "rbpf-smoother+posture", "map-smoother+posture", "lag-smoother+posture")


def run(folder, particles=3000, methods=PAPER_METHODS + NEW_METHODS, configs=("DA", "IAG", "IA"),
        seed=0, progress=None):
    """{config: {"calibration": report, method: [scores per trial]}}.

    ``METHOD+fitted`` runs METHOD with jump-Markov regimes (k = 3) fitted by
    :func:`limbkin.model.fit_regimes` to the first trial's reference (the calibration trial);
    the RBPF methods' sd factors are fitted on that trial too (:func:`calibrate_sd`).
    ``METHOD+posture``: the same regimes plus the posture prior of that trial's reference
    (:func:`limbkin.model.fit_posture`), with sd factors fitted for that model.
    ``particles`` applies to the point-particle filters; the RBPF methods use their default.
    """
    results = {}
    for cfg in configs:
        first = trial_data(folder, *TRIALS[0], cfg)
        model, grid, Z, truth = first
        cal = calibrate_with_reference(model, grid, Z, truth, sync_max_s=0.3)
        cmodel = replace(cal.model, name=model.name)
        shifted = reference_at(grid, grid, truth, cal.offset_s)
        regimes = fit_regimes([(grid, shifted)], 3, name="pendulum")
        variants = {"fitted": with_regimes(cmodel, regimes),
                    "posture": with_posture(with_regimes(cmodel, regimes), fit_posture([(grid, shifted)]))}
        training = [(grid, apply_tilts(Z, cmodel, cal.tilts), shifted)]
        factors = {}   # the RBPF methods' sd factors, from the same calibration trial
        for v in variants:
            sd_methods = tuple(m.partition("+")[0] for m in methods if m.endswith("+" + v)
                               and "sd_factors" in METHODS[m.partition("+")[0]].options)
            if sd_methods:
                factors[v] = calibrate_sd(variants[v], training, sd_methods, seed=seed)
        results[cfg] = {"calibration": cal.report(), **{m: [] for m in methods}}
        for test, trial in TRIALS:
            _, g, Zt, Xt = first if (test, trial) == TRIALS[0] else trial_data(folder, test, trial, cfg)
            Zt = apply_tilts(Zt, cmodel, cal.tilts)
            off = calibrate_with_reference(cmodel, g, Zt, Xt, sync_max_s=0.3).offset_s
            Xs = reference_at(g, g, Xt, off)
            for meth in methods:
                name, _, variant = meth.partition("+")
                own = factors.get(variant, {}).get(name)
                res = estimate(name, variants.get(variant, cmodel), g, Zt,
                               n_particles=particles if name in PARTICLE_METHODS else None, seed=seed,
                               **({} if own is None else {"sd_factors": own}))
                results[cfg][meth].append(evaluate(res.mean, Xs, res.sd))
                if progress:
                    progress(f"{cfg} Test{test} Trial{trial} {meth}")
    return results


def mean_rows(results):
    """(config, method, mean scores (6,), mean +-1 sd coverage of phi1 and phi2) per row."""
    for cfg, r in results.items():
        for meth, runs in r.items():
            if meth == "calibration":
                continue
            sc = np.array([[x["score"][c] for c in STATE_NAMES] for x in runs]).mean(axis=0)
            cv = np.array([[x["cover1"]["phi1"], x["cover1"]["phi2"]] for x in runs]).mean(axis=0)
            yield cfg, meth, sc, cv


def format_results(results, particles) -> str:
    lines = [f"RepoIMU pendulum, Tests 03-05 (9 trials), {particles} particles: normalised error "
             "(mean over trials; paper's Tables 7/8 layout)",
             f"{'config':<7}{'method':<22}" + "".join(f"{c:>10}" for c in STATE_NAMES)
             + f"{'cover1 φ1':>11}{'cover1 φ2':>11}"]
    for cfg, meth, sc, cv in mean_rows(results):
        lines.append(f"{cfg:<7}{meth:<22}" + "".join(f"{v:>10.4f}" for v in sc)
                     + f"{cv[0]:>11.2f}{cv[1]:>11.2f}")
    lines.append("calibration (first trial):")
    for cfg, r in results.items():
        lines.append(f"[{cfg}] " + r["calibration"].replace("\n", "\n      "))
    return "\n".join(lines)


def format_markdown(results, particles, header="") -> str:
    """:func:`format_results`'s table as a Markdown page, after ``header``."""
    lines = [header,
             f"# RepoIMU pendulum, Tests 03-05 (9 trials), {particles} particles\n",
             "Normalised error, mean over trials (the paper's Tables 7/8 layout); cover1: the "
             "fraction of samples whose reference lies within the estimate's +-1 sd.\n",
             "| config | method | " + " | ".join(STATE_NAMES) + " | cover1 φ1 | cover1 φ2 |",
             "|---|---|" + "---:|" * (len(STATE_NAMES) + 2)]
    for cfg, meth, sc, cv in mean_rows(results):
        lines.append(f"| {cfg} | {meth} | " + " | ".join(f"{v:.4f}" for v in sc)
                     + f" | {cv[0]:.2f} | {cv[1]:.2f} |")
    lines.append("\n## Calibration (first trial)\n")
    for cfg, r in results.items():
        lines += [f"### {cfg}\n", "```", r["calibration"], "```\n"]
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python experiments/pendulum.py",
        description="Results on the RepoIMU pendulum (Tests 03-05), Table 7/8 layout: reference from "
                    "the Vicon quaternions, IMU channels from the sample-and-hold exports, geometry from "
                    "calibration on Test03 Trial 1, then DA, IAG and IA with EKF, C-EKF, ERPF and C-ERPF "
                    "on all 9 trials, and limbkin's RBPF methods with transition regimes (+fitted) and "
                    "also a posture prior (+posture) fitted on the calibration trial (data: Szczęsna "
                    "et al., ICCVG 2016, RepoIMU).")
    p.add_argument("--data", default="../shared/data/repoimu_pendulum",
                   help="folder with the Pendulum_TestXX_TrialN_Segment_K.csv files")
    p.add_argument("--particles", type=positive_int, default=3000)
    p.add_argument("--json", help="also write the per-trial scores to this JSON file")
    p.add_argument("--markdown", metavar="FILE", help="also write the table as a Markdown page")
    a = p.parse_args(argv)
    prog = None
    if sys.stderr.isatty():
        prog = lambda msg: print(f"  {msg}", file=sys.stderr)  # noqa: E731
    try:
        res = run(a.data, particles=a.particles, progress=prog)
    except InputError as e:
        print(f"{p.prog}: error: {e}", file=sys.stderr)
        return 2
    print(format_results(res, a.particles))
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1, default=float))
    if a.markdown:
        page = format_markdown(res, a.particles, markdown_header(shlex.join(["python", "experiments/pendulum.py", *(sys.argv[1:] if argv is None else argv)])))
        Path(a.markdown).write_text(page)
        print(f"wrote {a.markdown}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
