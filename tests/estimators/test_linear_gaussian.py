"""Estimators against the exact answer of a linear-Gaussian model.

With gyroscopes only (eq. 11: omega1 and omega1 + omega2), the model of §II is linear and
Gaussian: the Kalman filter is exact.  The EKF must equal an independent textbook Kalman
filter; particle filters must agree with it within their Monte Carlo error, which is
measured from independent seeds (not assumed).
"""
import numpy as np
import pytest

from limbkin.estimators import EKF, ParticleFilter, filter

from helpers.linear import KAPPA, X0, gyro_model, simulate_linear, textbook_kalman


@pytest.mark.parametrize("kappa", [(0.0, 0.0), KAPPA])
def test_ekf_is_the_exact_kalman_filter(kappa):
    m = gyro_model(kappa)
    t, Z = simulate_linear(m, 0)
    res = filter(EKF(m, x0=X0), t, Z)
    mean, cov, ll = textbook_kalman(m, Z)
    np.testing.assert_allclose(res.mean, mean, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(res.cov, cov, rtol=1e-8, atol=1e-12)
    assert res.loglik == pytest.approx(ll, rel=1e-9)


@pytest.mark.parametrize("proposal", ["ekf", "transition"])
def test_particle_filters_match_kalman_within_monte_carlo_error(proposal):
    m = gyro_model()
    t, Z = simulate_linear(m, 1)
    kf_mean, kf_cov, kf_ll = textbook_kalman(m, Z)
    seeds = range(8)
    runs = [filter(ParticleFilter(m, 1500, proposal=proposal, constrained=False, regularise=False,
                                  seed=s, x0=X0), t, Z) for s in seeds]
    means = np.array([r.mean for r in runs])   # (S, T, 6)
    covs = np.array([r.cov for r in runs])
    lls = np.array([r.loglik for r in runs])
    R = len(runs)
    # Monte Carlo standard error of the seed-average, measured across seeds
    se = means.std(axis=0, ddof=1) / np.sqrt(R)
    # floor: a PF with N particles cannot do better than sd / sqrt(N)
    floor = np.sqrt(np.diagonal(kf_cov, axis1=1, axis2=2) / 1500)
    z = (means.mean(axis=0) - kf_mean) / np.maximum(se, floor)
    assert np.max(np.abs(z)) < 5.0, np.max(np.abs(z))
    # each run's error is a few of its own MC sd (sd across seeds), not a bias
    zr = (means - kf_mean) / np.maximum(means.std(axis=0, ddof=1), floor)
    assert np.max(np.abs(zr)) < 6.0
    # log-likelihood: the estimator of p(z) is unbiased; log has a small negative bias
    ll_se = lls.std(ddof=1) / np.sqrt(R)
    assert abs(lls.mean() - kf_ll) < 5 * ll_se + 0.05, (lls.mean(), kf_ll, ll_se)
    if proposal == "transition":
        # The bootstrap filter resamples at almost every step here (the gyroscopes are far
        # more precise than the prior on omega), so the unobserved angles' genealogy
        # collapses and their variance is biased low at finite N (path degeneracy): a known
        # property of the method, not checked.  The EKF proposal is the optimal one here.
        return
    # covariance: relative error within MC error of a variance estimate from ~N_eff samples
    var_pf = np.diagonal(covs.mean(axis=0), axis1=1, axis2=2)
    var_kf = np.diagonal(kf_cov, axis1=1, axis2=2)
    rel_se = np.diagonal(covs, axis1=2, axis2=3).std(axis=0, ddof=1) / np.sqrt(R) / var_kf
    rel = (var_pf - var_kf) / var_kf
    assert np.max(np.abs(rel) - 5 * rel_se - 2 * np.sqrt(2 / 1500)) < 0, np.max(np.abs(rel))
