"""The simulator (§IV-A): motion inside human ranges, readings = model + noise of R."""
import numpy as np
import pytest

from limbkin.errors import InputError
from limbkin.model import LimbModel
from limbkin.simulate import simulate


@pytest.mark.parametrize("seed", range(5))
def test_truth_stays_inside_C(seed):
    m = LimbModel.preset("I2A")
    rec = simulate(m, 50.0, 50.0, seed)
    assert len(rec.time) == 2500 and rec.time[1] == pytest.approx(0.02)
    assert m.in_bounds(rec.truth).all()
    # it moves: every kinematic variable spans a real range, and fast phases exist
    assert np.ptp(rec.truth[:, 0]) > 0.8 and np.ptp(rec.truth[:, 3]) > 1.0
    assert np.abs(rec.truth[:, 4]).max() > 4.0


def test_readings_are_model_plus_gaussian_noise_of_R(preset):
    rec = simulate(preset, 50.0, 50.0, seed=2)
    r = (rec.Z - preset.h(rec.truth)) / np.sqrt(preset.R_diag)
    n = r.size
    chi2 = np.sum(r**2)
    assert abs(chi2 - n) < 5 * np.sqrt(2 * n)   # chi-square(n): mean n, sd sqrt(2n)
    assert abs(r.mean()) < 5 / np.sqrt(n)


def test_same_seed_same_motion_across_layouts_and_runs():
    a = simulate(LimbModel.preset("I2A"), 30.0, 50.0, 9)
    b = simulate(LimbModel.preset("D2A"), 30.0, 50.0, 9)
    c = simulate(LimbModel.preset("I2A"), 30.0, 50.0, 9)
    d = simulate(LimbModel.preset("I2A"), 30.0, 50.0, 10)
    np.testing.assert_array_equal(a.truth, b.truth)
    np.testing.assert_array_equal(a.Z, c.Z)
    assert not np.array_equal(a.truth, d.truth)


def test_rate_and_duration_are_settable():
    rec = simulate(LimbModel.preset("IAG"), 10.0, 100.0, 1)
    assert len(rec.time) == 1000 and rec.channels == ("acc22_x", "acc22_y", "gyr2")
    with pytest.raises(InputError):
        simulate(LimbModel.preset("IAG"), 0.1, 50.0, 1)


def test_velocities_are_the_derivatives_of_the_angles():
    rec = simulate(LimbModel.preset("I2A"), 50.0, 50.0, 3)
    for k in (0, 3):
        d = np.gradient(rec.truth[:, k], rec.time)
        # low-passed derivative: close to the raw one except at the sharpest turns
        assert np.median(np.abs(d - rec.truth[:, k + 1])) < 0.05


@pytest.mark.parametrize("duration", [1.0, 2.0, 5.0, 10.0, 17.0, 30.0])
def test_short_recordings_stay_inside_C_too(duration):
    m = LimbModel.preset("I2A")
    for seed in range(3):
        rec = simulate(m, duration, 50.0, seed)
        assert m.in_bounds(rec.truth).all(), (duration, seed)


@pytest.mark.parametrize("motion", ["reaching", "sinusoidal"])
@pytest.mark.parametrize("seed", range(4))
def test_reaching_and_sinusoidal_motion_stay_inside_C_and_move_both_joints(motion, seed):
    m = LimbModel.preset("I2A")
    rec = simulate(m, 50.0, 50.0, seed, motion=motion)
    assert m.in_bounds(rec.truth).all()
    assert np.ptp(rec.truth[:, 0]) > 0.3 and np.ptp(rec.truth[:, 3]) > 0.3
    # both joints move at once (reaching moves them together; sinusoids run throughout)
    both = (np.abs(rec.truth[:, 1]) > 0.2) & (np.abs(rec.truth[:, 4]) > 0.2)
    assert both.mean() > 0.1
    again = simulate(m, 50.0, 50.0, seed, motion=motion)
    np.testing.assert_array_equal(rec.truth, again.truth)


def test_reaching_has_holds_and_sinusoidal_has_none():
    m = LimbModel.preset("I2A")
    still = {}
    for motion in ("reaching", "sinusoidal"):
        X = simulate(m, 50.0, 50.0, 3, motion=motion).truth
        still[motion] = np.mean((np.abs(X[:, 1]) < 0.05) & (np.abs(X[:, 4]) < 0.05))
    assert still["reaching"] > 0.2 and still["sinusoidal"] < 0.05


def test_unknown_motion_is_an_input_error():
    with pytest.raises(InputError, match="motion: expected one of protocol, reaching, sinusoidal"):
        simulate(LimbModel.preset("I2A"), 5.0, 50.0, 1, motion="walking")


def test_too_short_a_recording_is_an_input_error_not_a_traceback():
    with pytest.raises(InputError, match="at least 16 samples"):
        simulate(LimbModel.preset("I2A"), 0.3, 50.0, 1)          # 15 samples
    assert len(simulate(LimbModel.preset("I2A"), 0.32, 50.0, 1).time) == 16
