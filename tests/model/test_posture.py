"""The posture prior (limbkin.model.posture) and its place in the MAP fits.

Exact answer where one exists: on the linear-Gaussian gyroscope model a posture prior is two
more linear observations per sample (phi1 = mu1, phi2 = mu2 with variances sd^2), so the
IEKS / map-smoother must equal an independent textbook Kalman + RTS smoother run on the
augmented observations.  The fit is checked statistically (fixed seed, tolerances from the
Monte Carlo error), across the +-pi wrap.
"""
import math

import numpy as np
import pytest

from limbkin.calibration import layout_toml
from limbkin.errors import InputError
from limbkin.estimators import MAPSmoother
from limbkin.estimators.smoothing import ieks, map_cost
from limbkin.model import LimbModel, Posture, fit_posture, with_posture
from limbkin.model.kinematics import wrap_angle
from limbkin.model.limb import model_from_dict

from helpers.linear import X0, gyro_model, simulate_linear, textbook_kalman
from helpers.runs import MU, SD, posture_rows
from helpers.textbook import loose_box, textbook_rts


@pytest.mark.parametrize("seed", [0, 1])
def test_posture_in_the_map_fit_is_two_more_linear_observations(seed):
    plain = loose_box(gyro_model())
    m = with_posture(plain, Posture(MU, SD))
    t, Z = simulate_linear(m, seed)
    ref_m, ref_P = textbook_rts(m, Z, posture_rows(MU, SD))
    X, P, _ = ieks(m, t, Z, np.tile(X0, (len(t), 1)), X0, m.Q, iterations=25)
    np.testing.assert_allclose(X, ref_m, atol=1e-7)
    np.testing.assert_allclose(P, ref_P, rtol=1e-5, atol=1e-12)
    res = MAPSmoother(m, 8, seed=0, x0=X0).smooth(t, Z)
    np.testing.assert_allclose(res.mean, ref_m, atol=1e-6)
    # the prior matters here (the test can fail): without it the answer is elsewhere
    Xp, _, _ = ieks(plain, t, Z, np.tile(X0, (len(t), 1)), X0, plain.Q, iterations=25)
    assert np.max(np.abs(Xp[:, 0] - ref_m[:, 0])) > 100 * 1e-7


def test_map_cost_adds_the_wrapped_posture_term():
    m = LimbModel.preset("I2A")
    pm = with_posture(m, Posture((3.0, -3.1), (0.2, 0.4)))
    rng = np.random.default_rng(3)
    X = m.project(rng.normal(size=(40, 6)) * 0.1 + [1.0, 0, 0, 1.5, 0, 0])
    X[:, 0] = rng.uniform(-math.pi, math.pi, 40)            # across the wrap
    t = np.arange(40) * 0.02
    Z = m.h(X) + rng.normal(size=(40, m.n_obs)) * 0.05
    extra = 0.0
    for row in X:                                            # independent loop, explicit wrap
        for k, (mu, sd) in zip((0, 3), ((3.0, 0.2), (-3.1, 0.4))):
            d = (row[k] - mu + math.pi) % (2 * math.pi) - math.pi
            extra += 0.5 * d * d / sd**2
    assert map_cost(pm, t, Z, X, X[0], m.Q) == pytest.approx(map_cost(m, t, Z, X, X[0], m.Q) + extra,
                                                              rel=1e-12)


def test_fit_posture_recovers_mean_and_sd_across_the_wrap():
    rng = np.random.default_rng(11)
    n = 20000
    X = np.zeros((n, 6))
    X[:, 0] = rng.normal(0.3, 0.2, n)
    X[:, 3] = wrap_angle(rng.normal(math.pi - 0.05, 0.1, n))   # straddles +-pi
    X[::97, 0] = np.nan                                       # missing reference samples skipped
    p = fit_posture([(np.arange(n) * 0.02, X[: n // 2]), (np.arange(n) * 0.02, X[n // 2:])])
    se_mean = np.array([0.2, 0.1]) / math.sqrt(n)             # Monte Carlo standard errors
    se_sd = np.array([0.2, 0.1]) / math.sqrt(2 * n)
    assert abs(p.mean[0] - 0.3) < 4 * se_mean[0]
    assert abs(wrap_angle(p.mean[1] - (math.pi - 0.05))) < 4 * se_mean[1]
    assert abs(p.sd[0] - 0.2) < 4 * se_sd[0] and abs(p.sd[1] - 0.1) < 4 * se_sd[1]


def test_posture_validation_and_layout_round_trip():
    with pytest.raises(InputError, match="sd"):
        Posture((0.0, 0.0), (0.1, 0.0))
    with pytest.raises(InputError, match="two finite"):
        Posture((0.0, float("nan")), (0.1, 0.1))
    with pytest.raises(InputError, match="never moves"):
        fit_posture([(None, np.zeros((5, 6)))])
    doc = {"upper_length": 0.3, "sensors": [{"name": "a", "type": "accelerometer", "segment": "forearm",
                                             "distance": 0.2, "noise_var": 0.01}],
           "posture": {"mean": [0.1, 1.2], "sd": [0.3, 0.4]}}
    m = model_from_dict(doc)
    assert m.posture.mean == (0.1, 1.2) and m.posture.sd == (0.3, 0.4)
    bad = dict(doc, posture={"mean": [0.1, 1.2], "spread": [0.3, 0.4]})
    with pytest.raises(InputError, match="posture: unknown key 'spread'"):
        model_from_dict(bad)
    bad = dict(doc, posture={"mean": [0.1], "sd": [0.3, 0.4]})
    with pytest.raises(InputError, match=r"posture.mean: expected two numbers"):
        model_from_dict(bad)

    import tomllib
    from limbkin.calibration import Calibration

    cal = Calibration(m, {}, 0.0, {}, 0)
    again = model_from_dict(tomllib.loads(layout_toml(cal)))
    assert again.posture == m.posture


def test_rbpf_with_posture_is_the_kalman_filter_with_the_prior_rows():
    from limbkin.estimators import RBPF, RBPFSmoother, filter

    m = with_posture(loose_box(gyro_model()), Posture(MU, SD))
    t, Z = simulate_linear(m, 0)
    mean, cov, ll = textbook_kalman(m, Z, posture_rows(MU, SD))
    for backend in ("numba", "numpy"):
        res = filter(RBPF(m, 16, seed=1, x0=X0, backend=backend), t, Z)
        np.testing.assert_allclose(res.mean, mean, rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(res.cov, cov, rtol=1e-8, atol=1e-12)
        assert res.loglik == pytest.approx(ll, rel=1e-9)      # the data's, not the prior's
    ref_m, ref_P = textbook_rts(m, Z, posture_rows(MU, SD))
    sm = RBPFSmoother(m, 8, seed=0, x0=X0, lineages=2, iterations=25).smooth(t, Z)
    np.testing.assert_allclose(sm.mean, ref_m, atol=1e-6)
    np.testing.assert_allclose(sm.cov, ref_P, rtol=1e-5, atol=1e-10)


def test_rbpf_with_posture_compiled_equals_numpy_reference():
    from limbkin.estimators import RBPF, filter
    from limbkin.model import with_regimes
    from limbkin.model.regimes import HUMAN
    from limbkin.simulate import simulate

    m = with_posture(with_regimes(LimbModel.preset("I2A"), HUMAN), Posture((0.6, 1.0), (0.4, 0.5)))
    rec = simulate(LimbModel.preset("I2A"), 3.0, 50.0, seed=4, motion="reaching")
    a = filter(RBPF(m, 200, backend="numpy", seed=2), rec.time, rec.Z)
    b = filter(RBPF(m, 200, backend="numba", seed=2), rec.time, rec.Z)
    plain = filter(RBPF(with_posture(m, None), 200, backend="numba", seed=2), rec.time, rec.Z)
    assert (a.resampled == b.resampled).all() and a.resampled.any()
    np.testing.assert_allclose(b.mean, a.mean, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(b.cov, a.cov, rtol=1e-7, atol=1e-12)
    assert np.max(np.abs(plain.mean[:, 0] - b.mean[:, 0])) > 1e-3     # the prior acted
