"""Offline smoothing (RTS, IEKS) and the fitted transition covariance.

The RTS smoother is compared with an independent textbook Rauch-Tung-Striebel smoother on
the linear-Gaussian gyroscope-only model (exact answer); the IEKS must converge to that
same answer on the linear model and lower its MAP cost on the nonlinear one.
"""
import numpy as np
import pytest

from limbkin.errors import InputError
from limbkin.estimators import estimate
from limbkin.estimators.smoothing import ieks, map_cost, rts_smooth
from limbkin.model.transition import transition_matrix, transition_steps
from limbkin.model import LimbModel, fit_transition_q, transition_residuals, with_q, with_regimes
from limbkin.model.regimes import HUMAN
from limbkin.simulate import simulate

from helpers.linear import KAPPA, X0, gyro_model, simulate_linear
from helpers.textbook import loose_box, textbook_rts


@pytest.mark.parametrize("seed, kappa", [(0, (0.0, 0.0)), (1, (0.0, 0.0)), (2, (0.0, 0.0)), (2, KAPPA)])
def test_rts_matches_textbook_smoother_on_linear_gaussian_model(seed, kappa):
    m = loose_box(gyro_model(kappa))
    t, Z = simulate_linear(m, seed)
    ms, Ps, _ = rts_smooth(m, t, Z, X0, m.Q)
    ref_m, ref_P = textbook_rts(m, Z)
    np.testing.assert_allclose(ms, ref_m, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(Ps, ref_P, rtol=1e-6, atol=1e-12)


def test_rts_pseudo_observations_match_the_textbook_smoother_with_extra_rows():
    """The Levenberg-Marquardt pseudo-observations x_t = xbar_t of variance 1 / damping
    (the path the IEKS and the bound penalty take: one scalar update per state component
    inside the compiled pass) equal six more observation rows, identity H, in the
    textbook smoother; with a quarter of the gyroscope readings missing."""
    m = loose_box(gyro_model())
    t, Z = simulate_linear(m, 4)
    Z = Z.copy()
    Z[np.random.default_rng(0).random(Z.shape) < 0.25] = np.nan
    c = np.array([0.3, -0.2, 0.5, 0.1, 0.4, -0.6])
    damping = 4.0
    ms, Ps, _ = rts_smooth(m, t, Z, X0, m.Q, xbar=np.tile(c, (len(t), 1)), damping=damping)
    ref_m, ref_P = textbook_rts(m, Z, extra=(np.eye(6), np.full(6, 1.0 / damping), c))
    np.testing.assert_allclose(ms, ref_m, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(Ps, ref_P, rtol=1e-6, atol=1e-12)
    plain, _, _ = rts_smooth(m, t, Z, X0, m.Q)
    assert np.max(np.abs(plain - ms)) > 1e-3          # the rows do move the answer


def test_rts_backward_gain_without_a_cholesky_factor_matches_the_textbook_smoother():
    """The backward gain G = Pf F^T (P-)^-1 is solved by a Cholesky factorisation of P-,
    and by LAPACK's general solve where P- is not numerically positive definite.  A prior
    with negative variances on the accelerations makes the first prediction indefinite
    (checked here), so the first backward step takes the fallback: the same numbers as
    the textbook smoother's matrix inverse."""
    m = loose_box(gyro_model())
    t, Z = simulate_linear(m, 0, 20)
    P0 = m.Q.copy()
    P0[[2, 5], [2, 5]] *= -10.0
    F, H, R = m.F(0.02), m.jacobian(np.zeros(6))[0], np.diag(m.R_diag)
    K = P0 @ H.T @ np.linalg.inv(H @ P0 @ H.T + R)
    assert np.linalg.eigvalsh(F @ (np.eye(6) - K @ H) @ P0 @ F.T + m.Q).min() < 0
    ms, Ps, _ = rts_smooth(m, t, Z, X0, P0)
    ref_m, ref_P = textbook_rts(m, Z, P0=P0)
    np.testing.assert_allclose(ms, ref_m, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(Ps, ref_P, rtol=1e-6, atol=1e-9)


def test_rts_skips_missing_channels_like_a_shorter_observation():
    m = loose_box(gyro_model())
    t, Z = simulate_linear(m, 3)
    Zm = Z.copy()
    Zm[5:9, 1] = np.nan
    Zm[12] = np.nan                              # a whole sample: prediction only
    a, Pa, _ = rts_smooth(m, t, Zm, X0, m.Q)
    ref_m, ref_P = textbook_rts(m, Zm)
    np.testing.assert_allclose(a, ref_m, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(Pa, ref_P, rtol=1e-6, atol=1e-12)
    b, _, _ = rts_smooth(m, t, Z, X0, m.Q)
    assert np.max(np.abs(a - b)) > 1e-6   # the missing samples changed the answer


def test_ieks_converges_to_the_rts_answer_on_a_linear_model():
    m = loose_box(gyro_model())
    t, Z = simulate_linear(m, 4)
    start = np.tile(X0, (len(t), 1)) + 0.3
    X, P, J = ieks(m, t, Z, start, X0, m.Q, iterations=25)
    ref_m, ref_P = textbook_rts(m, Z)
    np.testing.assert_allclose(X, ref_m, atol=1e-6)
    np.testing.assert_allclose(P, ref_P, rtol=1e-6, atol=1e-12)
    assert J <= map_cost(m, t, Z, ref_m, X0, m.Q) + 1e-6


def test_ieks_with_per_step_variances_equals_the_rts_of_that_model():
    """A per-step q (T, 6) is honoured: on the linear model the IEKS answer with a
    time-varying q is the textbook smoother of the same time-varying model."""
    m = loose_box(gyro_model())
    t, Z = simulate_linear(m, 5)
    q = np.tile(m.Q_diag, (len(t), 1))
    q[10:20] *= 50.0
    X, _, _ = ieks(m, t, Z, np.tile(X0, (len(t), 1)), X0, m.Q, iterations=25, q=q)
    ms, _, _ = rts_smooth(m, t, Z, X0, m.Q, q=q)
    np.testing.assert_allclose(X, ms, atol=1e-6)
    Xc, _, _ = ieks(m, t, Z, np.tile(X0, (len(t), 1)), X0, m.Q, iterations=25)
    assert np.max(np.abs(Xc - X)) > 1e-4          # and it differs from the constant-q answer


def test_ieks_lowers_the_map_cost_of_its_start_on_i2a():
    model = LimbModel.preset("I2A")
    rec = simulate(model, 4.0, 50.0, seed=3, motion="reaching")
    init = estimate("c-erpf", model, rec.time, rec.Z, n_particles=300, seed=1, x0=rec.truth[0])
    J0 = map_cost(model, rec.time, rec.Z, init.mean, rec.truth[0], model.Q)
    X, _, J = ieks(model, rec.time, rec.Z, init.mean, rec.truth[0], model.Q, iterations=6)
    assert np.isfinite(J) and J < J0
    assert abs(J - map_cost(model, rec.time, rec.Z, X, rec.truth[0], model.Q)) < 1e-6 * J


def test_ieks_tol_stops_once_a_step_lowers_the_cost_by_less():
    """With ``tol`` the fit follows the same Levenberg-Marquardt path and stops after the
    first accepted step that lowers J by less than tol: fewer RTS passes, the same J as the
    full fit stopped at that step (so never below the full fit's), and tol = 0 is the full
    fit exactly."""
    from limbkin.estimators.smoothing import ieks_steps

    model = LimbModel.preset("I2A")
    rec = simulate(model, 6.0, 50.0, seed=4, motion="reaching")
    init = estimate("c-ekf", model, rec.time, rec.Z, x0=rec.truth[0])
    args = (model, rec.time, rec.Z, init.mean, rec.truth[0], model.Q)

    def passes_and_result(**kw):
        steps, n = ieks_steps(*args, iterations=30, **kw), 0
        while True:
            try:
                next(steps)
                n += 1
            except StopIteration as done:
                return n, done.value
    n_full, (X_full, _, J_full) = passes_and_result()
    n0, (X0, _, J0) = passes_and_result(tol=0.0)
    assert n0 == n_full == 31 and J0 == J_full and np.array_equal(X0, X_full)
    n_tol, (_, _, J_tol) = passes_and_result(tol=0.01)
    assert n_tol < n_full
    assert J_full <= J_tol
    # the full fit's J after the same number of iterations is J_tol exactly
    _, _, J_same = ieks(*args, iterations=n_tol - 1, covariance=False)
    assert J_same == J_tol


# ---- Q by maximum likelihood ------------------------------------------------------------
def test_fit_q_recovers_the_variances_of_a_simulated_transition():
    """Trajectories drawn from x_t = F x_{t-1} + N(0, Q): the ML estimate's relative error
    has sd sqrt(2 / n); allow 4 of them."""
    q = np.array([1e-6, 1e-4, 0.3, 4e-6, 2e-4, 0.5])
    rng = np.random.default_rng(7)
    F = transition_matrix(0.02)
    recs = []
    for _ in range(4):
        X = np.empty((1500, 6))
        X[0] = [0.5, 0.0, 0.0, 1.0, 0.0, 0.0]
        for k in range(1, len(X)):
            X[k] = F @ X[k - 1] + rng.standard_normal(6) * np.sqrt(q)
        recs.append((np.arange(len(X)) * 0.02, X))
    fitted = np.array(fit_transition_q(recs))
    n = 4 * 1499
    assert np.all(np.abs(fitted / q - 1.0) < 4.0 * np.sqrt(2.0 / n))


def test_fit_q_uses_the_time_stamps_and_skips_missing_states():
    t = np.array([0.0, 0.01, 0.03, 0.04, 0.05])
    X = np.zeros((5, 6))
    X[:, 1] = 2.0                     # constant velocity: angle grows by 2 dt
    X[:, 0] = 2.0 * t
    X[3, 4] = np.nan
    R = transition_residuals(t, X)
    np.testing.assert_allclose(R[:, 0], 0.0, atol=1e-15)   # uneven steps fitted exactly
    assert np.isnan(R[2, 4]) and np.isnan(R[3, 4])
    assert np.isfinite(R[:, :3]).all()           # the other link's steps are kept
    q = fit_transition_q([(t, X)])
    assert all(v > 0 for v in q)
    with pytest.raises(InputError, match="increase"):
        transition_residuals(t[::-1], X)
    assert with_q(LimbModel.preset("I2A"), q).q == q
    assert with_q(with_regimes(LimbModel.preset("I2A"), HUMAN), q).regimes is None


def test_step_transition_matrices_are_F_of_each_step():
    t = np.array([0.0, 0.01, 0.03, 0.1])
    F = transition_steps(t)
    np.testing.assert_array_equal(F[0], np.eye(6))
    for k in range(1, 4):
        np.testing.assert_allclose(F[k], transition_matrix(t[k] - t[k - 1]), rtol=0, atol=1e-17)
