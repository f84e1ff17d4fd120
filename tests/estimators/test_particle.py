"""Particle filters: compiled kernels vs the NumPy reference, sampling distributions,
resampling schemes, regularisation, constraints, determinism, missing data."""
import math

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from limbkin.estimators import PARTICLE_METHODS, ParticleFilter, filter, make_filter, resampling
from limbkin.estimators import codegen, kernels, reference
from limbkin.estimators.particle import optimal_bandwidth
from limbkin.model import LimbModel
from limbkin.simulate import simulate

from conftest import random_states


@pytest.fixture(scope="module")
def recordings():
    out = {}
    for name in ("D2A", "DA", "IAG", "I2A"):
        m = LimbModel.preset(name)
        rec = simulate(m, 30.0, 50.0, seed=4)
        Z = rec.Z[300:340].copy()  # 0.8 s of fast forearm motion
        Z[3, 0] = np.nan          # a missing channel
        Z[5, :] = np.nan          # a whole sample missing
        out[name] = (m, rec.time[300:340], Z, rec.truth[300])
    return out


@pytest.mark.parametrize("method", PARTICLE_METHODS)
@pytest.mark.parametrize("layout", ["D2A", "DA", "IAG", "I2A"])
@pytest.mark.parametrize("init", ["x0", "default"])
def test_numba_kernels_reproduce_numpy_reference(recordings, method, layout, init):
    """Whole filters, same seed: equal to round-off.  Only the first 7 samples: a filter's
    particle dynamics can amplify round-off (x3 per step was seen for ERPF from the default
    prior), so longer runs are compared one step at a time (next test)."""
    m, t, Z, x0 = recordings[layout]
    t, Z = t[:7], Z[:7]
    x0 = x0 if init == "x0" else None
    a = filter(make_filter(method, m, n_particles=200, seed=3, x0=x0, backend="numpy"), t, Z)
    b = filter(make_filter(method, m, n_particles=200, seed=3, x0=x0, backend="numba"), t, Z)
    assert (a.resampled == b.resampled).all()
    np.testing.assert_allclose(b.mean, a.mean, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(b.cov, a.cov, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(b.ess, a.ess, rtol=1e-9)
    np.testing.assert_allclose(b.loglik_increments, a.loglik_increments, rtol=1e-9, atol=1e-9)
    assert list(b.n_missing[[3, 5]]) == [1, m.n_obs]


@pytest.mark.parametrize("proposal, constrained", [("ekf", True), ("ekf", False),
                                                   ("transition", True)])
@pytest.mark.parametrize("layout", ["D2A", "IAG", "I2A"])
def test_kernel_step_equals_reference_step_on_spread_states(recordings, layout, proposal, constrained):
    m = recordings[layout][0]
    rng = np.random.default_rng(11)
    n = 2000
    X = random_states(rng, n)
    logw = rng.normal(size=n)
    z = m.h(random_states(rng, 1))[0]
    mask = np.ones(m.n_obs, bool)
    mask[0] = False
    zz, rinv = np.where(mask, z, 0.0), np.where(mask, 1 / m.R_diag, 0.0)
    eps = rng.standard_normal((n, 6))
    fn_ref = reference.propagate_ekf if proposal == "ekf" else reference.propagate_bootstrap
    gen = codegen.kernels_for(m.structure)
    fn_k = gen.propagate_ekf if proposal == "ekf" else gen.propagate_bootstrap
    Xa, la = fn_ref(m, X, logw, zz, rinv, -1.5, 0.02, constrained, eps)
    XbT, lb = np.empty((6, n)), np.empty(n)
    dist = m.sensor_table()[2]
    fn_k(np.ascontiguousarray(X.T), logw, zz, rinv, -1.5, 0.02, m.Q_diag, m.lower_bound,
         m.upper_bound, constrained, dist, m.upper_length, m.gravity,
         np.ascontiguousarray(eps.T), XbT, lb, 0, n)
    Xb = XbT.T
    np.testing.assert_allclose(Xb, Xa, rtol=1e-9, atol=1e-9)
    fin = np.isfinite(la)
    assert (np.isfinite(lb) == fin).all() and (0 < fin.sum())
    np.testing.assert_allclose(lb[fin], la[fin], rtol=1e-9, atol=1e-9)


def test_threads_give_identical_results(recordings):
    m, t, Z, x0 = recordings["I2A"]
    a = filter(make_filter("c-erpf", m, n_particles=500, seed=1, x0=x0), t, Z)
    b = filter(make_filter("c-erpf", m, n_particles=500, seed=1, x0=x0, threads=2), t, Z)
    np.testing.assert_array_equal(a.mean, b.mean)


@pytest.mark.parametrize("method", ["ekf", "c-ekf", "erpf", "c-erpf", "bootstrap"])
def test_same_seed_same_output_and_online_equals_offline(recordings, method):
    m, t, Z, _ = recordings["I2A"]
    n = None if method in ("ekf", "c-ekf") else 300
    a = filter(make_filter(method, m, n_particles=n, seed=7), t, Z)
    b = filter(make_filter(method, m, n_particles=n, seed=7), t, Z)
    np.testing.assert_array_equal(a.mean, b.mean)
    np.testing.assert_array_equal(a.cov, b.cov)
    online = make_filter(method, m, n_particles=n, seed=7)
    for k in range(len(t)):
        est = online.step(Z[k], t[k])
        np.testing.assert_array_equal(est.mean, a.mean[k])
        np.testing.assert_array_equal(est.sd, a.sd[k])
    if method in PARTICLE_METHODS:
        c = filter(make_filter(method, m, n_particles=n, seed=8), t, Z)
        assert not np.array_equal(a.mean, c.mean)


def test_constrained_filter_keeps_every_particle_in_C(recordings):
    m, t, Z, _ = recordings["I2A"]
    flt = make_filter("c-erpf", m, n_particles=400, seed=2)
    for k in range(len(t)):
        est = flt.step(Z[k], t[k])
        X, logw = flt.particles
        alive = np.isfinite(logw)
        assert m.in_bounds(X[alive]).all()
        assert m.in_bounds(est.mean[None]).all()


def _proposal_moments(m, x_prev, z, dt):
    """Independent form of eqs. (18)-(19): Woodbury / Kalman gain, no precision matrix."""
    F = m.F(dt)
    xp = F @ x_prev
    H = m.jacobian(xp)[0]
    Q, R = m.Q, np.diag(m.R_diag)
    S = H @ Q @ H.T + R
    K = Q @ H.T @ np.linalg.inv(S)
    mu = xp + K @ (z - m.h(xp)[0])
    Sigma = Q - K @ S @ K.T
    return xp, mu, Sigma


@pytest.mark.parametrize("layout", ["I2A", "IAG"])
def test_ekf_proposal_samples_the_gaussian_of_eqs_18_19(layout):
    m = LimbModel.preset(layout)
    rng = np.random.default_rng(0)
    x_prev = np.array([0.4, 1.2, 3.0, 0.9, -0.8, 5.0])
    z = m.h(x_prev)[0] + rng.standard_normal(m.n_obs) * 0.1
    xp, mu, Sigma = _proposal_moments(m, x_prev, z, 0.02)
    n = 200_000
    XT = np.tile(x_prev[:, None], (1, n))
    epsT = rng.standard_normal((6, n))
    rinv = 1.0 / m.R_diag
    XoutT, lw = np.empty((6, n)), np.empty(n)
    dist = m.sensor_table()[2]
    prop = codegen.kernels_for(m.structure).propagate_ekf
    prop(XT, np.zeros(n), z, rinv, 0.0, 0.02, m.Q_diag, m.lower_bound, m.upper_bound,
         False, dist, m.upper_length, m.gravity, epsT, XoutT, lw, 0, n)
    Xout = XoutT.T
    se_mean = np.sqrt(np.diag(Sigma) / n)
    assert np.max(np.abs(Xout.mean(axis=0) - mu) / se_mean) < 5
    C = np.cov(Xout.T)
    se_cov = np.sqrt((np.outer(np.diag(Sigma), np.diag(Sigma)) + Sigma**2) / n)
    assert np.max(np.abs(C - Sigma) / se_cov) < 5
    # weights: eq. (16) with the three densities, computed independently
    lognorm = -0.5 * np.sum(np.log(2 * np.pi * m.R_diag)) - 0.5 * np.sum(np.log(2 * np.pi * m.Q_diag))
    X5T, lw5 = np.empty((6, 5)), np.empty(5)
    prop(np.ascontiguousarray(XT[:, :5]), np.zeros(5), z, rinv, lognorm, 0.02,
         m.Q_diag, m.lower_bound, m.upper_bound, False, dist,
         m.upper_length, m.gravity, np.ascontiguousarray(epsT[:, :5]), X5T, lw5, 0, 5)
    lw = lw5
    for i in range(5):
        x = X5T[:, i]
        expected = (multivariate_normal(m.h(x)[0], np.diag(m.R_diag)).logpdf(z)
                    + multivariate_normal(xp, m.Q).logpdf(x)
                    - multivariate_normal(mu, Sigma).logpdf(x))
        assert lw[i] == pytest.approx(expected, rel=1e-7, abs=1e-7)


def test_constrained_proposal_projects_its_mean_into_C():
    m = LimbModel.preset("I2A")
    x_prev = np.array([0.1, 0.0, 0.0, 0.05, -3.0, 0.0])   # elbow about to hyperextend
    z = m.h(x_prev)[0]
    xp, mu, Sigma = _proposal_moments(m, x_prev, z, 0.02)
    assert mu[3] < 0
    n = 100_000
    rng = np.random.default_rng(1)
    epsT = rng.standard_normal((6, n))
    XoutT, lw = np.empty((6, n)), np.empty(n)
    codegen.kernels_for(m.structure).propagate_ekf(
        np.tile(x_prev[:, None], (1, n)), np.zeros(n), z, 1.0 / m.R_diag, 0.0, 0.02, m.Q_diag,
        m.lower_bound, m.upper_bound, True, m.sensor_table()[2], m.upper_length, m.gravity,
        epsT, XoutT, lw, 0, n)
    Xout = XoutT.T
    mu_c = np.clip(mu, m.lower_bound, m.upper_bound)
    assert abs(Xout[:, 3].mean() - mu_c[3]) < 5 * math.sqrt(Sigma[3, 3] / n)
    out = ~m.in_bounds(Xout)
    assert np.all(lw[out] == -np.inf) and np.all(np.isfinite(lw[~out]))
    assert 0.3 < out.mean() < 0.7   # "at least half the particles" (§III-C5), 1D at the bound


@pytest.mark.parametrize("scheme", sorted(resampling.SCHEMES))
def test_resampling_schemes_are_unbiased(scheme):
    fn = resampling.get(scheme)
    rng = np.random.default_rng(5)
    w = rng.dirichlet(np.ones(12) * 0.7)
    reps = 4000
    counts = np.array([np.bincount(fn(w, rng), minlength=12) for _ in range(reps)])
    assert counts.sum(axis=1).tolist() == [12] * reps
    se = np.maximum(counts.std(axis=0, ddof=1), 1e-3) / np.sqrt(reps)
    assert np.max(np.abs(counts.mean(axis=0) - 12 * w) / se) < 5
    # the low-variance schemes' guarantees: systematic keeps every count within 1 of N w,
    # residual keeps at least floor(N w) copies of each particle
    if scheme == "systematic":
        assert np.all(np.abs(counts - 12 * w) < 1 + 1e-9)
    if scheme == "residual":
        assert np.all(counts >= np.floor(12 * w))


def test_regularisation_kernel_has_the_documented_covariance():
    rng = np.random.default_rng(2)
    n = 100_000
    A = rng.standard_normal((6, 6))
    P = A @ A.T / 6 + np.eye(6) * 0.1
    D = np.linalg.cholesky(P)
    X = rng.standard_normal((10, 6)) * 0.01
    idx = rng.integers(0, 10, n)
    eps = rng.standard_normal((n, 6))
    h = optimal_bandwidth(3000)
    assert h == pytest.approx((4 / (3000 * 8)) ** 0.1)
    outT = np.empty((6, n))
    m = LimbModel.preset("I2A")
    kernels.regularise(np.ascontiguousarray(X.T), idx, D, h, 1.0, np.zeros(6),
                       np.ascontiguousarray(eps.T), m.lower_bound, m.upper_bound, False, outT)
    out = outT.T
    C = np.cov((out - X[idx]).T)
    se = np.sqrt((np.outer(np.diag(P), np.diag(P)) + P**2) / n) * h**2
    assert np.max(np.abs(C - h**2 * P) / se) < 5
    ref = reference.regularise(X, idx, D, h, eps, m.lower_bound, m.upper_bound, False)
    np.testing.assert_allclose(out, ref, rtol=1e-12, atol=1e-12)


def test_shrinkage_kernel_keeps_the_clouds_mean_and_covariance():
    """Liu & West (2001): mean + a (x - mean) + h D eps with a = sqrt(1 - h^2) has the
    resampled cloud's mean and covariance (within Monte Carlo error), Musso's grows it."""
    rng = np.random.default_rng(3)
    n = 200_000
    A = rng.standard_normal((6, 6))
    P = (A @ A.T / 6 + np.eye(6) * 0.1) * 0.01   # small enough that angles never wrap
    D = np.linalg.cholesky(P)
    mean = np.array([0.5, 0.1, -0.2, 1.0, 0.3, 0.0])
    X = mean + rng.standard_normal((n, 6)) @ D.T
    idx = np.arange(n)
    eps = rng.standard_normal((n, 6))
    h = 0.42
    outT = np.empty((6, n))
    kernels.regularise(np.ascontiguousarray(X.T), idx, D, h, np.sqrt(1 - h * h), mean,
                       np.ascontiguousarray(eps.T), np.full(6, -1e9), np.full(6, 1e9), False, outT)
    out = outT.T
    se = np.sqrt((np.outer(np.diag(P), np.diag(P)) + P**2) / n)
    C_src, C_out = np.cov(X.T), np.cov(out.T)
    assert np.max(np.abs(C_out - C_src) / se) < 6           # kept (both estimated: ~sqrt 2 se)
    assert np.max(np.abs(out.mean(0) - X.mean(0)) / np.sqrt(np.diag(P) / n)) < 5
    ref = reference.regularise(X, idx, D, h, eps, np.full(6, -1e9), np.full(6, 1e9), False,
                               np.sqrt(1 - h * h), mean)
    np.testing.assert_allclose(out, ref, rtol=1e-12, atol=1e-12)
    kernels.regularise(np.ascontiguousarray(X.T), idx, D, h, 1.0, mean,
                       np.ascontiguousarray(eps.T), np.full(6, -1e9), np.full(6, 1e9), False, outT)
    assert np.trace(np.cov(outT)) > 1.1 * np.trace(C_src)   # Musso's kernel inflates


def test_all_weights_vanishing_is_flagged_not_nan(recordings):
    m, t, Z, x0 = recordings["I2A"]
    Z = Z.copy()
    Z[20] = 1e200  # nothing can explain this: every likelihood underflows to 0
    res = filter(make_filter("bootstrap", m, n_particles=200, seed=0, x0=x0), t, Z)
    assert res.collapsed[20] and res.collapsed.sum() >= 1
    assert np.isfinite(res.mean).all() and np.isfinite(res.cov).all()
    assert res.loglik_increments[20] == -np.inf


def test_prediction_only_when_every_channel_is_missing(recordings):
    m, t, Z, x0 = recordings["I2A"]
    Z = Z.copy()
    Z[10:20] = np.nan
    res = filter(make_filter("c-erpf", m, n_particles=500, seed=0, x0=x0), t, Z)
    assert (res.n_missing[10:20] == m.n_obs).all()
    # uncertainty grows while nothing is observed, and shrinks again afterwards
    assert res.sd[19, 2] > res.sd[10, 2] and res.sd[25, 2] < res.sd[19, 2]
    assert np.isfinite(res.mean).all()


def test_bad_options_are_input_errors():
    from limbkin.errors import InputError

    m = LimbModel.preset("I2A")
    with pytest.raises(InputError, match="resampling"):
        ParticleFilter(m, 10, resampling_scheme="magic")
    with pytest.raises(InputError, match="unknown method"):
        make_filter("ukf", m)
    with pytest.raises(InputError, match="particles"):
        ParticleFilter(m, 1)


def test_compiled_kernel_factor_matches_numpy():
    from limbkin.estimators.particle import _kernel_factor

    rng = np.random.default_rng(4)
    for cov in (np.cov(rng.normal(size=(6, 50))), np.diag([1.0, 2.0, 0.0, 3.0, 1e-20, 4.0]),
                -np.eye(6)):
        D = np.empty((6, 6))
        kernels.kernel_factor(cov, D)
        np.testing.assert_allclose(D, _kernel_factor(cov), rtol=1e-10, atol=1e-14)
