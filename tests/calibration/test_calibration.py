"""Calibration recovers known geometry on simulated data (noise, a misplaced, turned sensor)."""
import numpy as np
import pytest

from limbkin.calibration import calibrate_at_rest, calibrate_with_reference, layout_toml
from limbkin.errors import InputError
from limbkin.model import LimbModel, Sensor, model_from_toml
from limbkin.simulate import simulate


def turned(Z2, tau):
    c, s = np.cos(tau), np.sin(tau)          # readings of a sensor turned by tau: R(-tau) f
    return np.column_stack([c * Z2[:, 0] + s * Z2[:, 1], -s * Z2[:, 0] + c * Z2[:, 1]])


def test_geometry_tilt_and_noise_recovered_with_a_reference():
    true = LimbModel(sensors=(Sensor("a1", "accelerometer", "forearm", 0.13, 0.0036),
                              Sensor("a2", "accelerometer", "forearm", 0.27, 0.0036)),
                     upper_length=0.33, name="true")
    rec = simulate(true, 40.0, 50.0, seed=2)
    Z = rec.Z.copy()
    Z[:, 2:4] = turned(Z[:, 2:4], 0.12)       # a2 mounted 6.9 deg off
    declared = LimbModel.preset("I2A")        # L 0.30, distances 0.10 / 0.25
    cal = calibrate_with_reference(declared, rec.time, Z, rec.truth)
    m = cal.model
    assert m.upper_length == pytest.approx(0.33, abs=0.01)
    assert m.sensors[0].distance == pytest.approx(0.13, abs=0.01)
    assert m.sensors[1].distance == pytest.approx(0.27, abs=0.01)
    assert cal.tilts["acc22"] == pytest.approx(0.12, abs=0.01)
    assert abs(cal.tilts["acc21"]) < 0.01
    for s in m.sensors:
        assert s.noise_var == pytest.approx(0.0036, rel=0.15)
    assert "L = 0.33" in cal.report()


def test_reference_time_offset_is_found_and_removed():
    m = LimbModel.preset("I2A")
    rec = simulate(m, 30.0, 50.0, seed=3)
    shift = 0.08                              # the reference lags the sensors by 80 ms
    X = np.column_stack([np.interp(rec.time - shift, rec.time, rec.truth[:, k]) for k in range(6)])
    cal = calibrate_with_reference(m, rec.time, rec.Z, X, sync_max_s=0.5)
    assert cal.offset_s == pytest.approx(-shift, abs=0.01)
    assert cal.model.sensors[1].distance == pytest.approx(0.25, abs=0.01)


def test_rest_calibration_gives_tilt_and_noise(tmp_path):
    m = LimbModel.preset("I2A")
    n = 500
    Z = np.tile([-m.gravity, 0.0, -m.gravity, 0.0], (n, 1))
    Z[:, 2:4] = turned(Z[:, 2:4], -0.2)
    Z += np.random.default_rng(0).normal(scale=0.05, size=Z.shape)
    cal = calibrate_at_rest(m, np.arange(n) * 0.02, Z)
    assert cal.tilts["acc22"] == pytest.approx(-0.2, abs=0.01)
    assert cal.model.sensors[0].noise_var == pytest.approx(0.0025, rel=0.2)
    text = layout_toml(cal)
    (tmp_path / "c.toml").write_text(text)
    again = model_from_toml(tmp_path / "c.toml")
    assert again.sensors[0].noise_var == pytest.approx(cal.model.sensors[0].noise_var, rel=1e-5)


def test_no_rest_phase_is_an_input_error():
    m = LimbModel.preset("I2A")
    rec = simulate(m, 10.0, 50.0, seed=1)
    Z = rec.Z + 3.0
    with pytest.raises(InputError, match="no rest phase"):
        calibrate_at_rest(m, rec.time, Z)


def test_sd_calibration_fitted_on_one_recording_holds_on_another():
    """Readings 9x noisier than the model says (sd 3x): the RBPF's raw bands are too narrow;
    factors fitted by calibrate_sd on training seeds bring the +-1 sd coverage of a held-out
    seed closer to the nominal 68 %, and the factors are above 1."""
    from dataclasses import replace

    from limbkin.calibration import calibrate_sd
    from limbkin.estimators import estimate
    from limbkin.metrics import errors
    from limbkin.model import with_regimes
    from limbkin.model.regimes import HUMAN, Regimes

    model = with_regimes(LimbModel.preset("I2A"), Regimes(HUMAN.q, HUMAN.switch))
    noisy = replace(model, sensors=tuple(replace(s, noise_var=9 * s.noise_var) for s in model.sensors))
    recs = [simulate(noisy, 10.0, 50.0, seed=s, motion="reaching") for s in (31, 32, 33)]
    fitted = calibrate_sd(model, [(r.time, r.Z, r.truth) for r in recs[:2]], ("rbpf",),
                          x0_from_reference=True)
    f = np.array(fitted["rbpf"])
    assert np.all(f[[0, 3]] > 1.0)
    held = recs[2]
    kw = dict(n_particles=None, seed=5, x0=held.truth[0])
    cal = estimate("rbpf", model, held.time, held.Z, sd_factors=fitted["rbpf"], **kw)
    raw = estimate("rbpf", model, held.time, held.Z, **kw)
    cover = [np.mean(np.abs(errors(r.mean, held.truth)[:, [0, 3]]) <= r.sd[:, [0, 3]], axis=0)
             for r in (cal, raw)]
    assert np.all(np.abs(cover[0] - 0.683) < np.abs(cover[1] - 0.683)), cover
    with pytest.raises(InputError, match="no transition regimes"):
        calibrate_sd(LimbModel.preset("I2A"), [(held.time, held.Z, held.truth)])


def test_human_sd_factors_are_fitted_on_each_methods_own_training_runs(monkeypatch):
    """fit_human_sd_scale trains each method on its own motions (METHOD_MOTIONS) and seeds
    (METHOD_SEEDS: lag-smoother and the refit methods on 1000-1011, the others on TRAINING_SEEDS), one recording
    per (motion, seed) simulated with that seed and run with it; ``seeds`` given overrides
    the seeds of every method.  calibrate_sd is replaced by a recorder (the fit itself is
    tested above), so this checks which runs each method's factors come from."""
    import experiments.sd_calibration as sc
    from limbkin.model.regimes import HUMAN

    calls, sims = [], []
    real_simulate = sc.simulate

    def fake_calibrate(model, recordings, methods, x0_from_reference, seeds):
        assert x0_from_reference
        calls.append((methods, list(seeds)))
        return {methods[0]: (1.0,) * 6}

    def short_simulate(sensors, duration, rate, seed, motion):
        sims.append((motion, seed))
        return real_simulate(sensors, 1.0, rate, seed=seed, motion=motion)

    monkeypatch.setattr(sc, "calibrate_sd", fake_calibrate)
    monkeypatch.setattr(sc, "simulate", short_simulate)
    sc.fit_human_sd_scale(HUMAN)
    got = {m[0]: s for m, s in calls}
    assert set(got) == set(sc.SD_SCALE_METHODS)
    assert got["lag-smoother"] == [s for _ in ("reaching", "sinusoidal") for s in range(1000, 1012)]
    assert got["refit-filter"] == got["lag-smoother"] == got["refit-rbpf"] == got["refit-pool"]
    assert got["map-smoother"] == [s for _ in ("reaching", "sinusoidal") for s in (1000, 1001, 1002, 1003)]
    assert got["rbpf"] == [s for _ in sc.MOTION_KINDS for s in (1000, 1001, 1002, 1003)]
    assert len(sims) == len(set(sims))            # each recording simulated once
    calls.clear()
    sc.fit_human_sd_scale(HUMAN, seeds=(7, 8))
    assert {m[0]: s for m, s in calls}["lag-smoother"] == [7, 8, 7, 8]
