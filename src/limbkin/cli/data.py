"""The data commands: convert, merge, reference (truth from motion capture), calibrate, export."""
from __future__ import annotations

import sys
from pathlib import Path

from ..api import read_recording
from ..errors import InputError
from .common import fmt, positive_float


def add_parsers(sub) -> dict:
    """Add this group's commands to ``sub``; returns {name: function}."""
    cv = sub.add_parser("convert", help="read a raw export through a layout's mapping, write a recording CSV",
                        **fmt("Read another system's CSV/TSV through the [recording] mapping of a "
                               "layout .toml (columns, signs, units, tilt, resampling; see docs/conventions.md) and "
                               "write the recording CSV of the core format, with a repair report."))
    cv.add_argument("raw", help="raw CSV/TSV export")
    cv.add_argument("--layout", required=True, help="layout .toml with a [recording] table")
    cv.add_argument("-o", "--output", required=True, help="recording CSV to write")
    cv.add_argument("--report", help="JSON file for the repair summary")

    rf = sub.add_parser("reference", help="truth kinematics from motion capture (markers or quaternions)",
                        **fmt("Write a truth CSV (phi1 ... alpha2) from motion capture: marker "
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
        sp.add_argument("--rate", type=positive_float, help="output rate, Hz (default: the source's)")
        sp.add_argument("--max-gap", type=int, default=10, help="longest gap filled, in source samples")
        sp.add_argument("-o", "--output", required=True, help="truth CSV to write")

    cb = sub.add_parser("calibrate", help="fit geometry, tilts and noise; write a layout .toml", **fmt(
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
                        **fmt("Merge recording CSVs (e.g. one per IMU, each from `limbkin convert`) "
                               "into one: the first file's time stamps are the time base; every "
                               "other file's channels are interpolated onto it, and samples farther "
                               "than --max-gap from that file's own samples are missing."))
    mg.add_argument("recordings", nargs="+", help="recording CSVs with distinct channel names")
    mg.add_argument("--max-gap", type=positive_float, default=0.1, help="seconds (default 0.1)")
    mg.add_argument("-o", "--output", required=True, help="merged recording CSV")

    ex = sub.add_parser("export", help="export estimated angles to OpenSim (.mot)", **fmt(
        "Write phi1 and phi2 of an estimate (or truth) CSV as OpenSim coordinates "
        "arm_flex_<side> and elbow_flex_<side>, in degrees, in a .mot storage file."))
    ex.add_argument("estimate", help="estimate or truth CSV")
    ex.add_argument("--side", default="r", choices=("r", "l"), help="body side of the coordinates")
    ex.add_argument("-o", "--output", required=True, help=".mot file to write")

    return {"convert": cmd_convert, "reference": cmd_reference, "calibrate": cmd_calibrate, "merge": cmd_merge, "export": cmd_export}


def cmd_convert(a):
    from ..errors import InputError
    from ..io import write_recording

    if not str(a.layout).lower().endswith(".toml"):
        raise InputError(f"--layout: convert needs a layout .toml with a [recording] table, got {a.layout!r}")
    rec = read_recording(a.raw, a.layout, report=a.report)
    model, t, Z = rec.model, rec.time, rec.Z
    write_recording(a.output, t, Z, model.channels)
    print(f"wrote {a.output} ({len(t)} samples, {', '.join(model.channels)})"
          + (f" and {a.report}" if a.report else ""))

def vec3(text, what):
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
        p1, p2, info = angles_from_markers(S, E, W, vec3(a.vertical, "--vertical"),
                                           vec3(a.forward, "--forward") if a.forward else None,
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
        p1, p2, info = angles_from_quaternions(q1, q2, vec3(a.axis, "--axis") if a.axis else None,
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

    rec = read_recording(a.recording, a.layout)
    model, t, Z = rec.model, rec.time, rec.Z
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
