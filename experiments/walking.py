"""Results on one person walking (Warmerdam et al., Sensors 2021; BIDS example
motion_systemvalidation, participant pp003, task obstacleHigh).

Reference: right shoulder, lateral elbow and wrist markers (Qualisys, BIDS motion TSV) ->
:func:`limbkin.reference.angles_from_markers` at 50 Hz.  Sensors: the right upper-arm and
forearm IMUs' accelerometers (Noraxon, BIDS motion TSV), read in g although the channel
table says m/s^2 (the reader's unit check flags it).  The IMUs' axes relative to the arm's
plane are not documented: for each accelerometer the pair of axes (and handedness) whose
calibration against the reference leaves the smallest residual is used, the in-plane tilt,
distance and L come from :func:`limbkin.calibration.calibrate_with_reference`, and the two
systems (no common clock; 7.98 s and 7.23 s long) are aligned by the offset that
calibration finds (searched within +-1.5 s).  Configurations: IA (forearm accelerometer) and
DA (upper arm + forearm).  Methods: the paper's filters run raw, and the distal-only
recommendations under ``human-adl`` (and the ``human`` parts they replaced) through
:func:`limbkin.estimate`, each started from the prior, with their fitted sd factors.  What limits it: the shoulder is not fixed (the walker's trunk
accelerates the whole arm, which the model attributes to the joints), the arm moves out of
one plane, and the recording is short (7 s).
"""
from __future__ import annotations

import argparse
import shlex
import sys
from dataclasses import replace
from itertools import product
from pathlib import Path

import numpy as np

if __package__ in (None, ""):   # run as a script: the repository root on the path
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from experiments.common import markdown_header  # noqa: E402
from limbkin.cli.common import positive_int
from limbkin.calibration import apply_tilts, calibrate_with_reference, reference_at
from limbkin.errors import InputError
from limbkin.api import Recording, estimate
from limbkin.estimators import PARTICLE_METHODS, filter, make_filter
from limbkin.registry import METHODS as REGISTRY
from limbkin.io.raw import G0
from limbkin.metrics import evaluate
from limbkin.model import LimbModel, Sensor
from limbkin.model.kinematics import STATE_NAMES
from limbkin.reference import angles_from_markers, angles_on_grid, kinematics
from limbkin.reference.readers import bids_time, marker, read_table

RATE = 50.0
SENSORS = {"upper": "rightUpperArm", "forearm": "rightForeArm"}


def load(folder):
    folder = Path(folder)
    omc = next(folder.glob("*tracksys-omc_motion.tsv"))
    imu = next(folder.glob("*tracksys-imu_motion.tsv"))
    dm, di = read_table(omc), read_table(imu)
    tm, ti = bids_time(omc, len(dm)), bids_time(imu, len(di))
    p1, p2, info = angles_from_markers(*(marker(dm, n, omc) for n in ("rSho", "rElbl", "rWrr")))
    grid = np.arange(0.0, ti[-1], 1.0 / RATE)
    ref = kinematics(angles_on_grid(tm, p1, grid), angles_on_grid(tm, p2, grid), RATE)
    acc = {seg: reference_at(grid, ti, di[[f"{name}_ACC_{a}" for a in "xyz"]].to_numpy(float) * G0)
           for seg, name in SENSORS.items()}
    return grid, ref, acc


def _best_axes(segment, A, grid, ref, L0=0.30):
    """The in-plane axes (pair, handedness) of a 3-axis accelerometer that fit best."""
    best = None
    for (i, j), sgn in product(((0, 1), (0, 2), (1, 2)), (1.0, -1.0)):
        s = Sensor("acc", "accelerometer", segment, 0.2, 0.05)
        m = LimbModel(sensors=(s,), upper_length=L0, name="probe")
        Z = np.column_stack([A[:, i], sgn * A[:, j]])
        try:
            cal = calibrate_with_reference(m, grid, Z, ref, sync_max_s=1.5)
        except InputError:  # too few valid samples for this candidate: skip it
            continue
        r = float(np.mean(list(cal.rms.values())))
        if best is None or r < best[0]:
            best = (r, (i, j, sgn), cal)
    return best


def run(folder, particles=3000, methods=("ekf", "c-ekf", "erpf", "c-erpf"), seed=0):
    grid, ref, acc = load(folder)
    axes = {seg: _best_axes(seg, acc[seg], grid, ref) for seg in SENSORS}
    out = {"axes": {seg: {"axes": "xyz"[a[1][0]] + ("+" if a[1][2] > 0 else "-") + "xyz"[a[1][1]],
                          "rms": a[0], "offset_s": a[2].offset_s} for seg, a in axes.items()}}
    for cfg, segs in (("IA", ("forearm",)), ("DA", ("upper", "forearm"))):
        sensors, cols = [], []
        for seg in segs:
            i, j, sgn = axes[seg][1]
            sensors.append(Sensor(f"acc_{seg}", "accelerometer", seg, 0.2, 0.05))
            cols += [acc[seg][:, i], sgn * acc[seg][:, j]]
        model = LimbModel(sensors=tuple(sensors), upper_length=0.30, name=f"walk-{cfg}")
        Z = np.column_stack(cols)
        # the systems' offset: the forearm's (its fit is the tighter), refined within +-0.1 s
        off0 = axes["forearm"][2].offset_s
        ref0 = reference_at(grid, grid, ref, off0)
        cal = calibrate_with_reference(model, grid, Z, ref0, sync_max_s=0.1)
        cal = replace(cal, offset_s=cal.offset_s + off0)
        # rotate by the fitted tilts (two channels per accelerometer), shift the reference
        Z = apply_tilts(Z, model, cal.tilts)
        X = reference_at(grid, grid, ref, cal.offset_s)
        cm = replace(cal.model, name=model.name)
        out[cfg] = {"calibration": cal.report()}
        for meth in methods:
            name, _, transition = meth.partition("+")
            if transition:      # a recommended method: the product path, health checks included
                res = estimate(Recording(grid, Z, cm), REGISTRY[name].kind, method=name,
                               transition=transition, seed=seed)
            else:
                n = particles if meth in PARTICLE_METHODS else None
                res = filter(make_filter(meth, cm, n_particles=n, seed=seed), grid, Z)
            out[cfg][meth] = {"scores": evaluate(res.mean, X, res.sd), "result": res, "truth": X}
    return out


#: the paper's filters, run raw; and the distal-only recommendations (``human-adl``, fitted on
#: people) beside the ``human`` ones they replaced, through :func:`limbkin.estimate`
PAPER_METHODS = ("ekf", "c-ekf", "erpf", "c-erpf")
RECOMMENDED = ("map-smoother+human-adl", "lag-smoother+human-adl", "refit-pool+human-adl-reverting",
               "map-smoother+human", "lag-smoother+human", "refit-pool+human-reverting")
CONFIGS, METHODS = ("IA", "DA"), PAPER_METHODS + RECOMMENDED
W = max(map(len, METHODS)) + 1      # the method column of the printed table


def format_results(r, particles) -> str:
    """The table of :func:`run`'s results (all of :data:`METHODS` run)."""
    lines = [f"walking person (pp003, obstacleHigh), right arm, {particles} particles: normalised error",
             "accelerometer axes chosen: " + ", ".join(f"{k} {v['axes']} (residual {v['rms']:.2f} m/s^2)"
                                                       for k, v in r["axes"].items()),
             f"{'config':<7}{'method':<{W}}" + "".join(f"{c:>10}" for c in STATE_NAMES)
             + f"{'cover1 φ1':>11}{'cover1 φ2':>11}"]
    for cfg in CONFIGS:
        for meth in METHODS:
            s = r[cfg][meth]["scores"]
            lines.append(f"{cfg:<7}{meth:<{W}}" + "".join(f"{s['score'][c]:>10.3f}" for c in STATE_NAMES)
                         + f"{s['cover1']['phi1']:>11.2f}{s['cover1']['phi2']:>11.2f}")
    for cfg in CONFIGS:
        lines.append(f"[{cfg}] " + r[cfg]["calibration"].replace("\n", "\n      "))
    return "\n".join(lines)


def format_markdown(r, particles, header="") -> str:
    """:func:`format_results`'s table as a Markdown page, after ``header``."""
    lines = [header,
             f"# Walking person (pp003, obstacleHigh), right arm, {particles} particles\n",
             "Normalised error; cover1: the fraction of samples whose reference lies within the "
             "estimate's +-1 sd.  Accelerometer axes chosen: "
             + ", ".join(f"{k} {v['axes']} (residual {v['rms']:.2f} m/s^2)" for k, v in r["axes"].items())
             + ".\n",
             "| config | method | " + " | ".join(STATE_NAMES) + " | cover1 φ1 | cover1 φ2 |",
             "|---|---|" + "---:|" * (len(STATE_NAMES) + 2)]
    for cfg in CONFIGS:
        for meth in METHODS:
            s = r[cfg][meth]["scores"]
            lines.append(f"| {cfg} | {meth} | " + " | ".join(f"{s['score'][c]:.3f}" for c in STATE_NAMES)
                         + f" | {s['cover1']['phi1']:.2f} | {s['cover1']['phi2']:.2f} |")
    lines.append("\n## Calibration\n")
    for cfg in CONFIGS:
        lines += [f"### {cfg}\n", "```", r[cfg]["calibration"], "```\n"]
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python experiments/walking.py",
        description="Results on the walking person (BIDS, markers + IMUs), exploratory: right arm of "
                    "participant pp003 walking over obstacles (Warmerdam et al., Sensors 2021; BIDS "
                    "motion): marker reference, accelerometer axes and geometry by calibration, "
                    "systems aligned by the calibration's offset; IA and DA with EKF, C-EKF, ERPF "
                    "and C-ERPF, and the recommended methods under human-adl and human.")
    p.add_argument("--data", default="../shared/data/warmerdam_pp003", help="the BIDS folder")
    p.add_argument("--particles", type=positive_int, default=3000)
    p.add_argument("--plot", help="write the IA C-ERPF estimate against the reference to this image")
    p.add_argument("--markdown", metavar="FILE", help="also write the table as a Markdown page")
    a = p.parse_args(argv)
    try:
        r = run(a.data, particles=a.particles, methods=METHODS)
    except InputError as e:
        print(f"{p.prog}: error: {e}", file=sys.stderr)
        return 2
    print(format_results(r, a.particles))
    if a.plot:
        from limbkin.plotting import plot_estimate

        res, X = r["IA"]["c-erpf"]["result"], r["IA"]["c-erpf"]["truth"]
        plot_estimate(a.plot, res.time, res.mean, res.sd, X,
                      title="walking, right arm, IA (forearm accelerometer), C-ERPF vs markers")
        print(f"wrote {a.plot}")
    if a.markdown:
        page = format_markdown(r, a.particles, markdown_header(shlex.join(["python", "experiments/walking.py", *(sys.argv[1:] if argv is None else argv)])))
        Path(a.markdown).write_text(page)
        print(f"wrote {a.markdown}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
