"""Scores: the paper's normalised error, RMSE and coverage, on cases with exact answers."""
import numpy as np
import pytest

from limbkin.metrics import evaluate


def test_constant_error_gives_error_over_range():
    t = np.linspace(0, 1, 101)
    truth = np.stack([np.sin(2 * np.pi * t) * (k + 1) for k in range(6)], axis=1)
    est = truth + np.array([0.1, -0.2, 0.3, 0.0, 0.5, -0.6])
    s = evaluate(est, truth, np.full_like(est, 0.26))
    rng = 2.0 * np.arange(1, 7)
    np.testing.assert_allclose(list(s["score"].values()), np.abs([0.1, 0.2, 0.3, 0.0, 0.5, 0.6]) / rng, rtol=1e-6)
    np.testing.assert_allclose(list(s["rmse"].values()), [0.1, 0.2, 0.3, 0.0, 0.5, 0.6], atol=1e-12)
    assert list(s["cover1"].values()) == [1.0, 1.0, 0.0, 1.0, 0.0, 0.0]
    assert list(s["cover2"].values()) == [1.0, 1.0, 1.0, 1.0, 1.0, 0.0]


def test_angle_errors_are_wrapped():
    truth = np.zeros((4, 6))
    truth[:, 0] = [3.1, -3.1, 3.0, -3.0]
    est = truth.copy()
    est[:, 0] = [-3.1, 3.1, -3.0, 3.0]       # true differences 0.083, 0.083, 0.283, 0.283
    s = evaluate(est, truth)
    assert s["rmse"]["phi1"] == pytest.approx(np.sqrt(np.mean((2 * np.pi - np.array([6.2, 6.2, 6.0, 6.0])) ** 2)))


def test_gaussian_errors_give_nominal_coverage():
    rng = np.random.default_rng(0)
    n = 20000
    truth = rng.normal(size=(n, 6))
    sd = rng.uniform(0.05, 0.2, size=(n, 6))  # angle errors far from the wrap at pi
    est = truth + rng.normal(size=(n, 6)) * sd
    s = evaluate(est, truth, sd)
    se = np.sqrt(0.683 * 0.317 / n)
    for v in s["cover1"].values():
        assert abs(v - 0.6827) < 5 * se
    for v in s["cover2"].values():
        assert abs(v - 0.9545) < 5 * np.sqrt(0.0455 * 0.9545 / n)


def test_non_finite_rows_are_counted_not_scored():
    truth = np.tile(np.arange(6.0), (10, 1)) + np.arange(10)[:, None]
    est = truth.copy()
    est[3, 2] = np.nan
    s = evaluate(est, truth)
    assert s["n"] == 9 and s["n_invalid"] == 1 and s["score"]["alpha1"] == 0.0


# ---- sd recalibration --------------------------------------------------------------------
def test_fit_sd_scale_recovers_the_factor_of_gaussian_errors():
    """Errors N(0, k^2) reported with sd 1: the factor tends to k.  Tolerance: 5 standard
    errors of the 68 % quantile of |N(0, 1)| (sqrt(p (1 - p) / n) / (2 phi(1)), relative)."""
    from limbkin.metrics import fit_sd_scale

    rng = np.random.default_rng(5)
    n = 20000
    k = np.array([0.5, 1.0, 3.0])
    s = fit_sd_scale(np.abs(rng.standard_normal((n, 3))) * k)
    se = np.sqrt(0.683 * 0.317 / n) / (2 * np.exp(-0.5) / np.sqrt(2 * np.pi))
    np.testing.assert_allclose(s, k, rtol=5 * se)


def test_fit_sd_scale_balances_heavy_tails_and_counts_zero_sd_as_outside():
    from limbkin.metrics import fit_sd_scale

    rng = np.random.default_rng(6)
    r = np.abs(rng.standard_t(3, 40000))            # heavier tails than a Gaussian
    s = fit_sd_scale(r)[0]
    c1, c2 = np.mean(r <= s), np.mean(r <= 2 * s)
    # no factor gives both 0.683 and 0.954: the least-squares compromise lies between
    assert c1 > 0.683 and c2 < 0.954
    best = min((np.mean(r <= v) - 0.683) ** 2 + (np.mean(r <= 2 * v) - 0.954) ** 2
               for v in np.linspace(0.5, 3.0, 501))
    assert (c1 - 0.683) ** 2 + (c2 - 0.954) ** 2 <= best + 1e-12
    with_inf = np.concatenate([r, np.full(4000, np.inf), np.full(10, np.nan)])
    assert fit_sd_scale(with_inf)[0] > s             # zero-sd errors widen, NaN is ignored
    with pytest.raises(ValueError, match="component 0"):
        fit_sd_scale(np.full((5, 1), np.nan))
