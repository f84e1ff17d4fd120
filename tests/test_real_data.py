"""Checks on the real recordings of ../shared/data; skipped, with the reason, where the data
folder is absent (as on a user's machine)."""
from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
PENDULUM = DATA / "repoimu_pendulum"
WALK = DATA / "warmerdam_pp003"
needs_pendulum = pytest.mark.skipif(not PENDULUM.exists(), reason=f"real data not here: {PENDULUM}")
needs_walk = pytest.mark.skipif(not WALK.exists(), reason=f"real data not here: {WALK}")


@needs_pendulum
def test_pendulum_pipeline_on_one_trial():
    from limbkin.calibration import calibrate_with_reference
    from limbkin.estimators import filter, make_filter
    from limbkin.experiments.pendulum import trial_data
    from limbkin.metrics import evaluate

    model, grid, Z, truth = trial_data(PENDULUM, "03", 1, "IAG")
    assert len(grid) > 1000 and np.isfinite(truth).all()
    assert np.isfinite(Z).mean() > 0.99                 # sample-and-hold resampling kept ~all
    cal = calibrate_with_reference(model, grid, Z, truth, sync_max_s=0.3)
    assert 0.05 < cal.model.upper_length < 0.5 and abs(cal.offset_s) < 0.3
    res = filter(make_filter("c-erpf", cal.model, n_particles=500, seed=0), grid, Z)
    s = evaluate(res.mean, truth, res.sd)["score"]
    assert s["phi2"] < 0.5 and s["omega2"] < 0.5       # it follows the swing


@needs_walk
def test_walking_markers_give_an_arm_plane():
    from limbkin.reference import angles_from_markers
    from limbkin.reference.readers import bids_time, marker, read_table

    f = next(WALK.glob("*tracksys-omc_motion.tsv"))
    df = read_table(f)
    t = bids_time(f, len(df))
    assert t[1] == pytest.approx(1 / 199.86, rel=1e-3)
    p1, p2, info = angles_from_markers(*(marker(df, n, f) for n in ("rSho", "rElbl", "rWrr")))
    ok = np.isfinite(p1)
    assert ok.mean() > 0.3
    # while walking the upper arm swings within about +-45 deg and the elbow stays flexed
    assert np.nanmax(np.abs(p1)) < 1.2 and np.nanmedian(p2) > 0


@needs_walk
def test_walking_imu_unit_defect_is_flagged_by_the_reader():
    """The export says m/s^2 but holds g: declaring m/s^2 (as the channel table does) warns."""
    from limbkin.io.raw import format_from_dict, read_raw

    doc = {"upper_length": 0.3, "recording": {"format": "bids"},
           "sensors": [{"name": "fa", "type": "accelerometer", "segment": "forearm",
                        "distance": 0.2, "noise_var": 0.05, "unit": "m/s^2",
                        "columns": ["rightForeArm_ACC_x", "rightForeArm_ACC_y"]}]}
    f = next(WALK.glob("*tracksys-imu_motion.tsv"))
    msgs = []
    t, Z, _ = read_raw(f, format_from_dict(doc, "walk"), _fa_model(), warn=msgs.append)
    assert any("looks like a reading in g" in m for m in msgs)
    assert t[1] == pytest.approx(1 / 199.87, rel=1e-3) and len(t) == len(Z)


def _fa_model():
    from limbkin.model import LimbModel, Sensor

    return LimbModel(sensors=(Sensor("fa", "accelerometer", "forearm", 0.2, 0.05),), name="walk")


@needs_walk
def test_walking_experiment_fits_the_forearm_imu_in_g():
    from limbkin.experiments.walking import run

    r = run(WALK, particles=300, methods=("c-erpf",))
    assert set(r["axes"]) == {"upper", "forearm"}
    s = r["IA"]["c-erpf"]["scores"]
    assert s["n"] > 200 and np.isfinite(list(s["score"].values())).all()
    # read as g, the forearm accelerometer's fit leaves ~2.4 m/s^2 of residual; read with the
    # channel table's m/s^2 the signal would be 9.8 times too small to fit at all
    assert r["axes"]["forearm"]["rms"] < 5.0


@needs_pendulum
@pytest.mark.slow
def test_pendulum_posture_prior_resolves_the_split_where_c_erpf_does_not():
    """IA (one accelerometer on segment 2), a trial other than the calibration one: with
    the regimes and the posture prior fitted on the calibration trial's reference, the
    map-smoother's angles beat C-ERPF's (README pendulum section: 0.07 / 0.06 against
    0.21 / 0.09 over the nine trials); without the prior it does not."""
    from dataclasses import replace

    from limbkin.calibration import apply_tilts, calibrate_with_reference, reference_at
    from limbkin.estimators import estimate
    from limbkin.experiments.pendulum import TRIALS, trial_data
    from limbkin.metrics import evaluate
    from limbkin.model import fit_posture, fit_regimes, with_posture, with_regimes

    model, grid, Z, truth = trial_data(PENDULUM, *TRIALS[0], "IA")
    cal = calibrate_with_reference(model, grid, Z, truth, sync_max_s=0.3)
    cm = replace(cal.model, name=model.name)
    ref = reference_at(grid, grid, truth, cal.offset_s)
    fitted = with_regimes(cm, fit_regimes([(grid, ref)], 3))
    posture = with_posture(fitted, fit_posture([(grid, ref)]))
    _, g, Zt, Xt = trial_data(PENDULUM, "04", 2, "IA")
    Zt = apply_tilts(Zt, cm, cal.tilts)
    off = calibrate_with_reference(cm, g, Zt, Xt, sync_max_s=0.3).offset_s
    Xs = reference_at(g, g, Xt, off)
    score = {}
    for name, meth, mdl in (("c-erpf", "c-erpf", cm), ("plain", "map-smoother", fitted),
                            ("posture", "map-smoother", posture)):
        res = estimate(meth, mdl, g, Zt, n_particles=3000 if meth == "c-erpf" else None, seed=0)
        score[name] = evaluate(res.mean, Xs, res.sd)["score"]
    for a in ("phi1", "phi2"):
        assert score["posture"][a] < score["c-erpf"][a], (a, score)
    assert score["posture"]["phi1"] < 0.6 * score["c-erpf"]["phi1"], score
    assert score["plain"]["phi1"] > score["posture"]["phi1"], score
