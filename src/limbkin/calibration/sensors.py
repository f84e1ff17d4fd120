"""Calibration of the sensor geometry from a recording (paper §V-C: "the variable l ...
can be estimated as an additional variable during a first stage").

With a reference (:func:`calibrate_with_reference`): the recording's readings ``Z`` (model
axes as declared) and reference states ``X`` on the same time base are matched by least
squares (``scipy.optimize.least_squares``, robust soft-L1 loss) over

* ``L``, the length of segment 1 (if any sensor sits on segment 2),
* each accelerometer's distance ``l`` from its joint, and its extra in-plane tilt ``tau``
  (readings = R(-tau) h(x): a sensor turned by tau from the declared axes),

then each channel's noise variance is the variance of its residual.  Optionally the
reference is first shifted in time by the lag that best aligns the accelerometers'
magnitudes |z| with |h(x)| (:func:`limbkin.reference.time_offset`; magnitudes do not depend
on the tilt).

Of the reported uncertainty (:func:`calibrate_sd`): run an RBPF method on recordings with a
reference and store, in the model's regimes, the factors on its sds that make the +-1 sd
and +-2 sd bands hold the reference as often as a Gaussian's would
(:func:`limbkin.metrics.fit_sd_scale`).

Without a reference (:func:`calibrate_at_rest`): rest phases (windows where every
accelerometer's magnitude stays within 0.3 m/s^2 of g with small spread) give each
accelerometer's noise variance, and -- assuming the rest posture is the model's zero
(hanging, straight: phi1 = phi2 = 0, as at the start of a pendulum trial) -- its tilt, from
the direction of gravity.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import least_squares

from ..errors import InputError
from ..model import LimbModel
from ..model.kinematics import rotate
from ..reference import time_offset


@dataclass(frozen=True)
class Calibration:
    model: LimbModel                 # fitted geometry and noise variances
    tilts: dict                      # sensor name -> extra tilt (rad) to add to the declared one
    offset_s: float                  # reference time shift applied (s)
    rms: dict                        # channel -> residual RMS after the fit
    n_samples: int

    def report(self) -> str:
        lines = [f"calibration on {self.n_samples} samples, reference shifted by {self.offset_s * 1e3:.1f} ms",
                 f"  L = {self.model.upper_length:.4f} m"]
        for s in self.model.sensors:
            if s.kind == "accelerometer":
                lines.append(f"  {s.name}: distance {s.distance:.4f} m, extra tilt "
                             f"{np.degrees(self.tilts.get(s.name, 0.0)):.2f} deg, noise var {s.noise_var:.3g}")
            else:
                lines.append(f"  {s.name}: noise var {s.noise_var:.3g}")
        lines.append("  residual RMS: " + ", ".join(f"{c} {v:.3f}" for c, v in self.rms.items()))
        return "\n".join(lines)


def apply_tilts(Z, model: LimbModel, tilts: dict):
    """Readings (T, m) turned by fitted tilts into the model's axes (each accelerometer's
    two channels rotated by its tilt; see :func:`limbkin.model.kinematics.rotate`)."""
    Z = np.array(Z, float, copy=True)
    for s, sl in zip(model.sensors, model.sensor_slices):
        if s.kind == "accelerometer":
            Z[:, sl] = rotate(Z[:, sl], tilts.get(s.name, 0.0))
    return Z


def reference_at(t, tr, Xr, offset: float = 0.0):
    """Samples ``Xr`` (T_r, k) taken at times ``tr`` -- a reference's states, or any channels --
    at the times ``t - offset``: linear interpolation per column, NaN outside ``tr`` (a
    reference shifted by the time offset a calibration found, or moved onto a recording's
    time stamps)."""
    t = np.asarray(t, float)
    return np.column_stack([np.interp(t - offset, tr, Xr[:, k], left=np.nan, right=np.nan)
                            for k in range(Xr.shape[1])])


def calibrate_with_reference(model: LimbModel, t, Z, X, sync_max_s: float = 0.0) -> Calibration:
    t, Z, X = (np.asarray(a, float) for a in (t, Z, X))
    if Z.shape[0] != X.shape[0] or len(t) != Z.shape[0]:
        raise InputError("calibration: the recording and the reference must share one time base "
                         "(same number of samples)")
    acc = [i for i, s in enumerate(model.sensors) if s.kind == "accelerometer"]
    offset = 0.0
    if sync_max_s > 0 and acc:
        rate = 1.0 / float(np.median(np.diff(t)))
        col = model.sensor_slices[acc[0]].start
        meas = np.hypot(Z[:, col], Z[:, col + 1])
        pred_all = model.h(np.nan_to_num(X))
        pred = np.hypot(pred_all[:, col], pred_all[:, col + 1])
        pred[~np.all(np.isfinite(X), axis=1)] = np.nan
        offset, _ = time_offset(pred, meas, rate, sync_max_s)
        X = X if offset == 0.0 else reference_at(t, t, X, offset)
    ok = np.all(np.isfinite(X), axis=1) & np.all(np.isfinite(Z), axis=1)
    if ok.sum() < 20:
        raise InputError("calibration: fewer than 20 samples where the recording and the reference "
                         "are both valid")
    Xo, Zo = X[ok], Z[ok]
    has_fore = any(s.segment == "forearm" and s.kind == "accelerometer" for s in model.sensors)
    x0 = ([model.upper_length] if has_fore else []) + [model.sensors[i].distance for i in acc] + [0.0] * len(acc)
    lo = ([0.02] if has_fore else []) + [0.0] * len(acc) + [-np.pi] * len(acc)
    hi = ([2.0] if has_fore else []) + [2.0] * len(acc) + [np.pi] * len(acc)

    def unpack(p):
        k = 0
        L = model.upper_length
        if has_fore:
            L, k = p[0], 1
        d = p[k:k + len(acc)]
        tau = p[k + len(acc):]
        return L, d, tau

    def build(p):
        L, d, _ = unpack(p)
        sens = list(model.sensors)
        for j, i in enumerate(acc):
            sens[i] = replace(sens[i], distance=float(d[j]))
        return LimbModel(sensors=tuple(sens), upper_length=float(L), q=model.q, lower=model.lower,
                         upper=model.upper, gravity=model.gravity, name=model.name)

    cols = model.sensor_slices

    def predicted(p):
        """What the sensors read for the reference: h(x), turned by each fitted tilt."""
        m = build(p)
        _, _, tau = unpack(p)
        H = m.h(Xo)
        for j, i in enumerate(acc):
            H[:, cols[i]] = rotate(H[:, cols[i]], -tau[j])
        return m, H

    def residual(p):
        _, H = predicted(p)
        return np.concatenate([(Zo[:, cols[i]] - H[:, cols[i]]).ravel() for i in acc])

    if not acc:
        raise InputError("calibration with a reference needs at least one accelerometer")
    fit = least_squares(residual, np.array(x0, float), bounds=(lo, hi), loss="soft_l1", f_scale=1.0)
    m, H = predicted(fit.x)
    _, _, tau = unpack(fit.x)
    R = Zo - H
    var = np.maximum(np.var(R, axis=0), 1e-8)
    sens = list(m.sensors)
    for i, s in enumerate(sens):
        sens[i] = replace(s, noise_var=float(np.mean(var[cols[i]])))
    m = replace(m, sensors=tuple(sens))
    rms = dict(zip(model.channels, np.sqrt(np.mean(R**2, axis=0)).round(6).tolist()))
    return Calibration(m, {model.sensors[i].name: float(tau[j]) for j, i in enumerate(acc)},
                       float(offset), rms, int(ok.sum()))


def rest_windows(t, Z, model: LimbModel, window_s: float = 0.5, tol: float = 0.3):
    """Boolean mask of samples inside rest windows (see module notes)."""
    acc = [s for s in model.sensors if s.kind == "accelerometer"]
    if not acc:
        raise InputError("rest calibration needs at least one accelerometer")
    rate = 1.0 / float(np.median(np.diff(t)))
    w = max(3, int(round(window_s * rate)))
    if len(t) < w:
        return np.zeros(len(t), bool)
    mags = np.column_stack([np.hypot(Z[:, sl.start], Z[:, sl.start + 1])
                            for s, sl in zip(model.sensors, model.sensor_slices)
                            if s.kind == "accelerometer"])
    win = np.lib.stride_tricks.sliding_window_view(mags, w, axis=0)   # (T-w+1, k, w)
    still = (np.all(np.isfinite(win), axis=(1, 2)) & np.all(np.abs(win - model.gravity) < tol, axis=(1, 2))
             & np.all(np.nan_to_num(win).std(axis=2) < 0.1, axis=1))
    # a sample is at rest if any still window covers it
    return np.convolve(still.astype(float), np.ones(w))[:len(t)] > 0.5


def calibrate_at_rest(model: LimbModel, t, Z) -> Calibration:
    t, Z = np.asarray(t, float), np.asarray(Z, float)
    rest = rest_windows(t, Z, model)
    if rest.sum() < 10:
        raise InputError("calibration: no rest phase found (every accelerometer within 0.3 m/s^2 "
                         "of g, steady, for 0.5 s)")
    tilts, sens, rms = {}, list(model.sensors), {}
    for i, (s, sl) in enumerate(zip(model.sensors, model.sensor_slices)):
        Zr = Z[rest, sl]
        sens[i] = replace(s, noise_var=float(max(np.mean(np.var(Zr, axis=0)), 1e-8)))
        if s.kind == "accelerometer":
            mx, my = Zr[:, 0].mean(), Zr[:, 1].mean()
            # at the zero posture the model reads (-g, 0); a sensor turned by tau reads R(-tau)(-g, 0)
            tilts[s.name] = float(np.arctan2(my, -mx))
        for j, ch in enumerate(s.channels):
            rms[ch] = float(np.std(Zr[:, j]))
    return Calibration(replace(model, sensors=tuple(sens)), tilts, 0.0, rms, int(rest.sum()))


def layout_toml(cal: Calibration, source_doc: dict | None = None) -> str:
    """A layout TOML of the calibrated model; the raw-file mapping of ``source_doc`` (the
    original layout) is kept, with each accelerometer's tilt increased by the fitted one."""
    m = cal.model
    src_sensors = {s.get("name"): s for s in (source_doc or {}).get("sensors", [])}
    out = ["# written by limbkin calibrate", f"upper_length = {m.upper_length:.6g}",
           f"gravity = {m.gravity:.6g}"]
    rec = (source_doc or {}).get("recording")
    if rec:
        out.append("[recording]")
        for k, v in rec.items():
            out.append(f"{k} = {_toml_value(v)}")
    for s in m.sensors:
        out += ["[[sensors]]", f'name = "{s.name}"', f'type = "{s.kind}"', f'segment = "{s.segment}"']
        if s.kind == "accelerometer":
            out.append(f"distance = {s.distance:.6g}")
        out.append(f"noise_var = {s.noise_var:.6g}")
        srcs = src_sensors.get(s.name, {})
        for k in ("columns", "signs", "unit"):
            if k in srcs:
                out.append(f"{k} = {_toml_value(srcs[k])}")
        if s.kind == "accelerometer" and ("columns" in srcs or cal.tilts.get(s.name)):
            out.append(f"tilt = {float(srcs.get('tilt', 0.0)) + cal.tilts.get(s.name, 0.0):.6g}")
    out += ["[bounds]", f"lower = {_toml_value(list(m.lower))}", f"upper = {_toml_value(list(m.upper))}"]
    # a regime model is written whole (its moment-matched q alone would lose it)
    # (with the model's velocity reversion, in the regime table or next to q)
    if m.regimes is not None:
        out += [replace(m.regimes, kappa=m.kappa).as_toml()]
    else:
        out += ["[transition]", f"q = {_toml_value(list(m.q))}"]
        out += [f"kappa = {_toml_value(list(m.kappa))}"] if any(m.kappa) else []
    if m.posture is not None:
        out += ["[posture]", f"mean = [{m.posture.mean[0]!r}, {m.posture.mean[1]!r}]",
                f"sd = [{m.posture.sd[0]!r}, {m.posture.sd[1]!r}]"]
    return "\n".join(out) + "\n"


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\t", "\\t") + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return f"{v:.8g}" if isinstance(v, float) else str(v)


def calibrate_sd(model: LimbModel, recordings, methods=("rbpf", "rbpf-smoother"), seed: int = 0,
                 x0_from_reference: bool = False, seeds=None) -> dict:
    """The sd factors of ``methods`` on ``model``, {method: (6 factors)}, fitted on
    ``recordings`` ((time, Z, reference X) triples, reference NaN where unknown); pass one
    to an estimator as its ``sd_factors`` option (:mod:`limbkin.calibration.sd_factors`).

    Each method runs with its raw (uncalibrated) sd; the standardised errors
    |estimate - reference| / sd of all recordings, pooled, give the factor per state
    component (:func:`limbkin.metrics.fit_sd_scale`).  ``x0_from_reference``: start each run
    from the reference's first row (as the simulation study does).  Recording k runs with
    seed ``seeds[k]`` if given, else ``seed + k``.
    """
    from ..estimators import estimate
    from ..metrics import errors, fit_sd_scale

    if model.regimes is None:
        raise InputError("calibrate_sd: the model has no transition regimes (use --transition human "
                         "or a layout with [transition.regimes])")
    out = {}
    for meth in methods:
        ratios = []
        for k, (t, Z, X) in enumerate(recordings):
            X = np.asarray(X, float)
            res = estimate(meth, model, t, Z, seed=seed + k if seeds is None else seeds[k],
                           calibrated_sd=False,
                           x0=X[0] if x0_from_reference else None)
            with np.errstate(invalid="ignore", divide="ignore"):
                ratios.append(np.abs(errors(res.mean, X)) / res.sd)
        out[meth] = tuple(float(v) for v in fit_sd_scale(np.concatenate(ratios)))
    return out
