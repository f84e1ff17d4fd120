"""Estimators against the exact answer of a linear-Gaussian model.

With gyroscopes only (eq. 11: omega1 and omega1 + omega2), the model of §II is linear and
Gaussian: the Kalman filter is exact.  The EKF must equal an independent textbook Kalman
filter; particle filters must agree with it within their Monte Carlo error, which is
measured from independent seeds (not assumed).
"""
import numpy as np
import pytest

from limbkin.estimators import EKF, ParticleFilter, filter
from limbkin.model import LimbModel, Sensor

T = 30
X0 = np.array([0.5, 0.2, -1.0, 0.7, -0.3, 2.0])


#: a velocity-reverting transition (upper arm, forearm; 1/s^2) for the tests that take one
KAPPA = (10.0, 4.0)


def gyro_model(kappa=(0.0, 0.0)):
    return LimbModel(sensors=(Sensor("g1", "gyroscope", "upper", 0.0, 4e-4),
                              Sensor("g2", "gyroscope", "forearm", 0.0, 4e-4)), name="gyros",
                     kappa=kappa)


def reference_F(model, dt=0.02):
    """The model's transition over dt computed independently of limbkin: scipy's matrix
    exponential of each link's drift (phi' = omega, omega' = alpha, alpha' = -kappa omega;
    kappa = 0 is the paper's constant acceleration)."""
    from scipy.linalg import block_diag, expm

    def drift(k):
        return np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, -k, 0.0]])

    return block_diag(*(expm(drift(k) * dt) for k in model.kappa))


def simulate_linear(model, seed, n=T):
    """n samples at 50 Hz of the linear model from near X0: (time (n,), Z (n, 2))."""
    rng = np.random.default_rng(seed)
    F = reference_F(model)
    H = model.jacobian(np.zeros(6))[0]
    x = X0 + rng.standard_normal(6) * np.sqrt(model.Q_diag)
    Z = []
    for t in range(n):
        if t:
            x = F @ x + rng.standard_normal(6) * np.sqrt(model.Q_diag)
        Z.append(H @ x + rng.standard_normal(2) * np.sqrt(model.R_diag))
    return np.arange(n) * 0.02, np.array(Z)


def textbook_kalman(model, Z, extra=None):
    """Independent KF: prior N(X0, Q), update z_0, then predict / update (simple form).

    ``extra`` = (He (k, 6), Re (k,), ze (k,)): rows observed at every sample after the data
    (a second update); the log-likelihood stays the data's."""
    F, Q, R = reference_F(model), model.Q, np.diag(model.R_diag)
    H = model.jacobian(np.zeros(6))[0]
    x, P = X0.copy(), Q.copy()
    means, covs, ll = [], [], 0.0
    for t, z in enumerate(Z):
        if t:
            x, P = F @ x, F @ P @ F.T + Q
        updates = [(H, R, z, True)] + ([(extra[0], np.diag(extra[1]), extra[2], False)] if extra else [])
        for Hk, Rk, zk, data in updates:
            S = Hk @ P @ Hk.T + Rk
            K = P @ Hk.T @ np.linalg.inv(S)
            y = zk - Hk @ x
            if data:
                ll += -0.5 * (y @ np.linalg.solve(S, y) + np.log(np.linalg.det(2 * np.pi * S)))
            x = x + K @ y
            P = (np.eye(6) - K @ Hk) @ P
        means.append(x)
        covs.append(P)
    return np.array(means), np.array(covs), ll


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
