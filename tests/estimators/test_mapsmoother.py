"""The multi-start MAP smoother (``map-smoother``).

Exact answer where one exists: on the linear-Gaussian gyroscope model the MAP cost has a
single minimum, every start reaches it, and the answer is the RTS smoother (independent
textbook implementation).  On I2A the test is statistical: fixed seeds of simulated
sinusoidal arm motion, where the filters lock onto a wrong upper-arm/elbow split, and the
margin over C-ERPF and the RBPF smoother must exceed the seed-to-seed spread.
"""
import numpy as np
import pytest

from limbkin.estimators import MAPSmoother
from limbkin.estimators.mapsmoother import distinct_minima, minima_weights, refine_under_regimes
from limbkin.estimators.smoothing import neutral_split_start, rts_smooth
from limbkin.model import LimbModel

from helpers.linear import X0, gyro_model, simulate_linear
from helpers.runs import split_runs
from helpers.textbook import loose_box, textbook_rts


def test_map_smoother_on_a_linear_model_is_the_rts_smoother():
    m = loose_box(gyro_model())
    t, Z = simulate_linear(m, 2)
    res = MAPSmoother(m, 8, seed=0, x0=X0).smooth(t, Z)
    ms, Ps = textbook_rts(m, Z)
    np.testing.assert_allclose(res.mean, ms, atol=1e-6)
    np.testing.assert_allclose(res.cov, Ps, rtol=1e-5, atol=1e-10)
    assert np.all(res.minor_mode == 0.0)        # one minimum: the starts were merged


def test_neutral_split_start_keeps_the_forearm_and_holds_the_upper_arm():
    m = LimbModel.preset("I2A")
    rng = np.random.default_rng(0)
    X = np.column_stack([rng.uniform(0.0, 1.0, 50), rng.normal(size=50), rng.normal(size=50),
                         rng.uniform(0.5, 2.0, 50), rng.normal(size=50), rng.normal(size=50)])
    S = neutral_split_start(m, X, 0.4)
    np.testing.assert_allclose(S[:, 0] + S[:, 3], X[:, 0] + X[:, 3], atol=1e-12)
    np.testing.assert_allclose(S[:, 4], X[:, 1] + X[:, 4])
    np.testing.assert_allclose(S[:, 5], X[:, 2] + X[:, 5])
    assert np.all(S[:, [1, 2]] == 0.0)
    inside = (X[:, 0] + X[:, 3] - 0.4 >= m.lower[3])
    np.testing.assert_allclose(S[inside, 0], 0.4)
    assert np.all(m.in_bounds(S) | ~inside)
    # a forearm angle below the elbow's range: the elbow sits at its bound, phi1 takes the rest
    low = neutral_split_start(m, np.array([[0.1, 0, 0, 0.0, 0, 0]]), 0.4)
    np.testing.assert_allclose(low[0, [0, 3]], [0.1, 0.0])


def test_distinct_minima_merge_repeats_and_are_weighted_by_posterior_density():
    T = 20
    P = np.tile(np.eye(6) * 1e-4, (T, 1, 1))
    a = np.zeros((T, 6))
    b = a.copy()
    b[:, 0] = 0.5                                            # another split
    a2 = a + 0.001                                           # the first minimum again
    J, means, covs = distinct_minima([(a2, P, 10.5), (b, P, 12.0), (a, P, 10.0)], merge_tol=0.02)
    np.testing.assert_array_equal(J, [10.0, 12.0])
    w = minima_weights(J)
    np.testing.assert_allclose(w, [1.0 / (1.0 + np.exp(-2.0)), np.exp(-2.0) / (1.0 + np.exp(-2.0))])
    assert covs.shape == (2, T, 6, 6)
    np.testing.assert_array_equal(means[0], a)              # the better of the repeats kept
    np.testing.assert_array_equal(means[1], b)
    # tempered, as lag-smoother weighs its bands: exp(-J / 4) of the same minima
    wt = minima_weights(J, 4.0)
    np.testing.assert_allclose(wt, [1.0 / (1.0 + np.exp(-0.5)), np.exp(-0.5) / (1.0 + np.exp(-0.5))])


def test_mixture_moments_band_weights_change_the_covariance_only():
    """The covariance with band weights is sum_l bw_l (P_l + d_l d_l^T), d_l = m_l - the
    mean with the ordinary weights (loops over l and t here, einsum there)."""
    from limbkin.estimators.gaussian import mixture_moments

    rng = np.random.default_rng(5)
    L, T = 3, 4
    means = rng.normal(0.0, 0.3, (L, T, 6))
    A = rng.normal(0.0, 0.1, (L, T, 6, 6))
    covs = np.einsum("ltij,ltkj->ltik", A, A) + 1e-3 * np.eye(6)
    w, bw = np.array([0.9, 0.08, 0.02]), np.array([0.5, 0.3, 0.2])
    m1, c1, minor1 = mixture_moments(w, means, covs, None)
    m2, c2, minor2 = mixture_moments(w, means, covs, None, band_w=bw)
    np.testing.assert_array_equal(m1, m2)
    np.testing.assert_array_equal(minor1, minor2)
    for t in range(T):
        mean = sum(w[l] * means[l, t] for l in range(L))
        ref = sum(bw[l] * (covs[l, t] + np.outer(means[l, t] - mean, means[l, t] - mean)) for l in range(L))
        np.testing.assert_allclose(c2[t], ref, rtol=1e-12)
        ref1 = sum(w[l] * (covs[l, t] + np.outer(means[l, t] - mean, means[l, t] - mean)) for l in range(L))
        np.testing.assert_allclose(c1[t], ref1, rtol=1e-12)


@pytest.mark.slow
def test_map_smoother_resolves_the_sinusoidal_split():
    """I2A on sinusoidal motion, fixed seeds (50 s each): the RBPF smoother and C-ERPF lock
    onto a wrong upper-arm/elbow split (C-ERPF's phi1 score 0.10-0.74 over these seeds, so
    its spread is large); the map-smoother beats both on both angles by more than the
    seed-to-seed spread, keeps the rates at or below 0.05, and its calibrated +-1 sd /
    +-2 sd bands (factors fitted on other seeds) hold the angles 60-80 % / 88-99 % of the
    time pooled over the runs (the issue's 90-98 % for +-2 sd, widened for the error of
    five correlated 50 s runs)."""
    runs = split_runs(("c-erpf", "rbpf-smoother", "map-smoother"), (21, 22, 23, 24, 25),
                      "sinusoidal", 50.0)
    s, rates, r = runs["map-smoother"]
    for base in ("c-erpf", "rbpf-smoother"):
        b = runs[base][0]
        spread = np.maximum(b.std(axis=0, ddof=1), s.std(axis=0, ddof=1))
        assert np.all(s.mean(axis=0) + spread < b.mean(axis=0)), (base, s.mean(0), b.mean(0))
    assert np.all(s.mean(axis=0) <= 0.10), s
    assert np.all(rates.mean(axis=0) <= 0.05), rates
    c1, c2 = np.mean(r <= 1, axis=0), np.mean(r <= 2, axis=0)
    assert np.all((c1 >= 0.60) & (c1 <= 0.80)), c1
    assert np.all((c2 >= 0.88) & (c2 <= 0.99)), c2


def test_regime_refinement_on_a_linear_model_is_the_rts_smoother_under_the_posterior_q():
    """On the linear-Gaussian gyroscope model the refitted minimum is the RTS smoother with
    each step's process noise sum_k P(r_t = k | X) q_k, the posterior along the minimum it
    started from (the E step from that minimum, the M step exact for a linear model)."""
    from helpers.runs import TWO
    m = loose_box(gyro_model())
    t, Z = simulate_linear(m, 5)
    X, _, _ = rts_smooth(m, t, Z, X0, m.Q)
    q = TWO.posterior_q(X)
    assert np.ptp(q[1:, 2]) > 0.1 * q[1:, 2].max()          # the steps' variances differ
    J, means, covs = refine_under_regimes(m, TWO, t, Z, (np.array([0.0]), X[None], None),
                                          X0, m.Q, m.F_steps(t), rounds=1, iterations=30)
    ref_m, ref_P = textbook_rts(m, Z, q=q)
    np.testing.assert_allclose(means[0], ref_m, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(covs[0], ref_P, rtol=1e-5, atol=1e-12)
    # rounds = 0: the minima as given
    same = refine_under_regimes(m, TWO, t, Z, (np.array([0.0]), X[None], None), X0, m.Q,
                                m.F_steps(t), rounds=0)
    assert same[1] is not None and np.array_equal(same[1][0], X)
