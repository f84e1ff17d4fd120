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
def test_walking_experiment_runs_and_reports_the_unit_defect():
    from limbkin.experiments.walking import run

    r = run(WALK, particles=300, methods=("c-erpf",))
    assert set(r["axes"]) == {"upper", "forearm"}
    s = r["IA"]["c-erpf"]["scores"]
    assert s["n"] > 200 and np.isfinite(list(s["score"].values())).all()
    # the forearm accelerometer fits far better than the 9.8-fold error a wrong unit would give
    assert r["axes"]["forearm"]["rms"] < 5.0
