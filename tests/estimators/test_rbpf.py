"""The Rao-Blackwellised particle filter over regimes and its smoother.

Exact answers where they exist: without regimes every RBPF particle is the same Kalman
filter (gyroscope-only layout: linear-Gaussian), and the smoother is then the RTS smoother;
with regimes on the linear model and a few steps, the posterior is a finite mixture of
Kalman filters over every regime path, enumerated independently here.
"""
import itertools

import numpy as np
import pytest

from limbkin.errors import InputError
from limbkin.estimators import RBPF, RBPFSmoother, estimate, filter, make_filter
from limbkin.model import LimbModel, Regimes, with_regimes
from limbkin.model.regimes import HUMAN
from limbkin.simulate import simulate

from helpers.linear import X0, gyro_model, simulate_linear, textbook_kalman
from helpers.runs import split_runs
from helpers.textbook import loose_box, textbook_rts

def sd_table(transition, method):
    """The stored sd factors (6,) of ``method`` on the built-in ``transition``."""
    from limbkin.calibration.sd_factors import table
    return np.array(table()[transition][method])



def test_rbpf_without_regimes_is_the_exact_kalman_filter():
    m = loose_box(gyro_model())
    t, Z = simulate_linear(m, 0)
    res = filter(RBPF(m, 16, seed=1, x0=X0), t, Z)
    mean, cov, ll = textbook_kalman(m, Z)
    np.testing.assert_allclose(res.mean, mean, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(res.cov, cov, rtol=1e-8, atol=1e-12)
    assert res.loglik == pytest.approx(ll, rel=1e-9)


def test_rbpf_smoother_without_regimes_is_the_rts_smoother():
    m = loose_box(gyro_model())
    t, Z = simulate_linear(m, 1)
    res = RBPFSmoother(m, 8, seed=0, x0=X0, lineages=2, iterations=25).smooth(t, Z)
    ms, Ps = textbook_rts(m, Z)
    np.testing.assert_allclose(res.mean, ms, atol=1e-6)
    np.testing.assert_allclose(res.cov, Ps, rtol=1e-5, atol=1e-10)


SWITCH = Regimes(q=(((1e-6, 1e-4, 0.01), (1e-4, 1e-2, 9.0)), ((1e-6, 1e-4, 0.02), (1e-4, 1e-2, 16.0))),
                 switch=(((0.8, 0.2), (0.3, 0.7)), ((0.7, 0.3), (0.4, 0.6))))


def exact_mixture(model, reg, t, Z):
    """Posterior mean and covariance at the last step, by enumerating every regime path
    (a textbook Kalman filter per path, weighted by path prior x marginal likelihood)."""
    F, R = model.F(0.02), np.diag(model.R_diag)
    H = model.jacobian(np.zeros(6))[0]
    T = len(t)
    pis = [reg.stationary(i) for i in (0, 1)]
    S = [reg.switch_matrix(i) for i in (0, 1)]
    paths = list(itertools.product(range(2), repeat=T))      # regime at steps 0..T-1, per link
    means, covs, logw = [], [], []
    for p1 in paths:
        for p2 in paths:
            lp = np.log(pis[0][p1[0]]) + np.log(pis[1][p2[0]])
            lp += sum(np.log(S[0][a, b]) for a, b in zip(p1[:-1], p1[1:]))
            lp += sum(np.log(S[1][a, b]) for a, b in zip(p2[:-1], p2[1:]))
            x, P, ll = X0.copy(), model.Q.copy(), 0.0
            for k, z in enumerate(Z):
                if k:
                    q = np.concatenate([reg.q_table(0)[p1[k]], reg.q_table(1)[p2[k]]])
                    x, P = F @ x, F @ P @ F.T + np.diag(q)
                Sk = H @ P @ H.T + R
                y = z - H @ x
                ll += -0.5 * (y @ np.linalg.solve(Sk, y) + np.log(np.linalg.det(2 * np.pi * Sk)))
                K = P @ H.T @ np.linalg.inv(Sk)
                x, P = x + K @ y, (np.eye(6) - K @ H) @ P
            means.append(x)
            covs.append(P)
            logw.append(lp + ll)
    w = np.exp(np.array(logw) - max(logw))
    w /= w.sum()
    means, covs = np.array(means), np.array(covs)
    mean = w @ means
    d = means - mean
    return mean, np.einsum("k,kij->ij", w, covs) + (d * w[:, None]).T @ d


def test_rbpf_with_regimes_converges_to_the_enumerated_mixture():
    """Monte Carlo error measured over independent seeds, not assumed."""
    base = loose_box(gyro_model())
    m = with_regimes(base, SWITCH)
    t, Z = simulate_linear(base, 2)
    t, Z = t[:4], Z[:4]
    Z = Z + np.array([0.0, 0.4])[None, :] * np.arange(4)[:, None]   # a forearm speed-up: regimes matter
    mean, cov = exact_mixture(m, SWITCH, t, Z)
    runs = np.array([filter(RBPF(m, 4000, seed=s, x0=X0), t, Z).mean[-1] for s in range(6)])
    se = runs.std(axis=0, ddof=1) / np.sqrt(len(runs))
    err = np.abs(runs.mean(axis=0) - mean)
    assert np.all(err < 5 * se + 1e-3 * np.sqrt(np.diag(cov)))
    # and the regimes changed the answer: the one-Q Kalman filter is measurably elsewhere
    kf = textbook_kalman(base, Z)[0][-1]
    assert np.max(np.abs(kf - mean) / np.sqrt(np.diag(cov))) > 0.05


@pytest.mark.parametrize("method", ["rbpf", "map-smoother"])
def test_rbpf_methods_are_deterministic_and_handle_missing_samples(method):
    m = with_regimes(LimbModel.preset("I2A"), HUMAN)
    rec = simulate(LimbModel.preset("I2A"), 3.0, 50.0, seed=1,
                   motion="reaching" if method == "rbpf" else "sinusoidal")
    Z = rec.Z.copy()
    Z[10] = np.nan
    Z[20, 0] = np.nan
    a = estimate(method, m, rec.time, Z, n_particles=64, seed=3)
    b = estimate(method, m, rec.time, Z, n_particles=64, seed=3)
    c = estimate(method, m, rec.time, Z, n_particles=64, seed=4)
    np.testing.assert_array_equal(a.mean, b.mean)
    np.testing.assert_array_equal(a.cov, b.cov)
    assert not np.allclose(a.mean, c.mean)
    assert a.n_missing[10] == m.n_obs and a.n_missing[20] == 1
    assert np.all(np.isfinite(a.mean)) and np.all(np.isfinite(a.cov))
    np.testing.assert_allclose(a.regime_probs.sum(axis=2), 1.0, atol=1e-12)
    assert a.minor_mode.shape == (len(rec.time),)
    assert np.all((a.minor_mode >= 0) & (a.minor_mode <= 0.5))
    for offline in ("rbpf-smoother", "map-smoother"):
        with pytest.raises(InputError, match="offline"):
            make_filter(offline, m)


@pytest.mark.slow
def test_rbpf_methods_beat_c_erpf_on_reaching_split():
    """I2A on reaching motion, fixed seeds: the online RBPF and the offline smoother (with
    the human-motion regimes, and the RBPF on the velocity-reverting ``human-reverting``)
    beat the paper's C-ERPF on both angles by more than the seed-to-seed spread (measured
    10 x 50 s in the README; 3 x 20 s here)."""
    from limbkin.model.regimes import HUMAN_REVERTING

    runs = split_runs(("c-erpf", "rbpf", "rbpf-smoother", "rbpf+human-reverting"), (11, 12, 13),
                      "reaching", 20.0)
    base = runs["c-erpf"][0]
    for meth in ("rbpf", "rbpf-smoother", "rbpf+human-reverting"):
        s, _, r = runs[meth]
        spread = np.maximum(base.std(axis=0, ddof=1), s.std(axis=0, ddof=1))
        assert np.all(s.mean(axis=0) + spread < base.mean(axis=0)), (meth, s.mean(0), base.mean(0))
        # the sd factors (fitted on other seeds) bring the +-1 sd coverage of both angles
        # closer to the nominal 68 % than the raw mixture sd (these runs: raw 0.25-0.35)
        name, _, tr = meth.partition("+")
        f = sd_table(tr or "human", name)[[0, 3]]
        cal, raw = np.mean(r <= 1, axis=0), np.mean(r * f <= 1, axis=0)
        assert np.all(np.abs(cal - 0.683) < np.abs(raw - 0.683)), (meth, cal, raw)


def test_minor_mode_mass_finds_two_separated_groups_only():
    from limbkin.estimators.gaussian import minor_mode_mass

    rng = np.random.default_rng(0)
    one = rng.normal(0.5, 0.01, 200)
    w = np.ones(200)
    assert minor_mode_mass(one, np.full(200, 0.05), w) == 0.0            # one group
    two = np.concatenate([rng.normal(0.2, 0.01, 150), rng.normal(1.2, 0.01, 50)])
    assert minor_mode_mass(two, np.full(200, 0.05), w) == pytest.approx(0.25)
    w2 = np.concatenate([np.full(150, 1.0), np.full(50, 1.0 / 3.0)])    # weights count, not heads
    assert minor_mode_mass(two, np.full(200, 0.05), w2) == pytest.approx(50 / 3 / (150 + 50 / 3))
    assert minor_mode_mass(two, np.full(200, 0.5), w) == 0.0             # wide particles overlap


@pytest.mark.parametrize("x0", [True, False])
def test_rbpf_compiled_update_equals_numpy_reference(x0):
    m = with_regimes(LimbModel.preset("I2A"), HUMAN)
    rec = simulate(LimbModel.preset("I2A"), 3.0, 50.0, seed=4, motion="reaching")
    Z = rec.Z.copy()
    Z[30, 2] = np.nan
    kw = dict(seed=2, x0=rec.truth[0] if x0 else None)
    a = filter(RBPF(m, 200, backend="numpy", **kw), rec.time, Z)
    b = filter(RBPF(m, 200, backend="numba", **kw), rec.time, Z)
    assert (a.resampled == b.resampled).all() and a.resampled.any()
    np.testing.assert_allclose(b.mean, a.mean, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(b.cov, a.cov, rtol=1e-7, atol=1e-12)
    np.testing.assert_allclose(b.loglik_increments, a.loglik_increments, rtol=1e-9, atol=1e-9)
    with pytest.raises(InputError, match="backend"):
        RBPF(m, 10, backend="cuda")


@pytest.mark.parametrize("method", ["rbpf", "rbpf-smoother", "map-smoother", "lag-smoother"])
def test_calibrated_sd_scales_only_the_covariance(method):
    """The regime model's sd factors s give cov = diag(s) P diag(s) of the raw mixture P;
    means, weights and everything else unchanged; without factors nothing changes."""
    m = with_regimes(LimbModel.preset("I2A"), HUMAN)
    rec = simulate(LimbModel.preset("I2A"), 2.0, 50.0, seed=2, motion="reaching")
    kw = dict(n_particles=None if method == "lag-smoother" else 32, seed=1, x0=rec.truth[0])
    cal = estimate(method, m, rec.time, rec.Z, **kw)
    raw = estimate(method, m, rec.time, rec.Z, calibrated_sd=False, **kw)
    s = sd_table("human", method)
    np.testing.assert_array_equal(cal.mean, raw.mean)
    np.testing.assert_allclose(cal.cov, raw.cov * np.outer(s, s), rtol=1e-12)
    np.testing.assert_allclose(cal.sd, raw.sd * s, rtol=1e-12)
    plain = with_regimes(LimbModel.preset("I2A"), HUMAN.__class__(HUMAN.q, HUMAN.switch))
    np.testing.assert_array_equal(estimate(method, plain, rec.time, rec.Z, **kw).cov, raw.cov)
