"""The observation model (eqs. 3-5, 11) against an independent computation from positions."""
import numpy as np
import pytest

from limbkin.model.transition import transition_matrix, transition_steps
from limbkin.model import LimbModel, Sensor, wrap_angle
from limbkin.model import kinematics as kin

from conftest import random_states
from limbkin.errors import InputError

G = kin.GRAVITY


def _point(t, traj, L, seg, d):
    """World position of a point at distance d on segment seg, for angle functions traj(t)."""
    p1, p2 = traj(t)
    if seg == 1:
        return d * np.array([np.sin(p1), -np.cos(p1)])
    th = p1 + p2
    return L * np.array([np.sin(p1), -np.cos(p1)]) + d * np.array([np.sin(th), -np.cos(th)])


def test_accelerometers_match_second_derivative_of_position():
    """Specific force = d2p/dt2 - g, expressed in the segment axes: no use of eqs. (3)-(5)."""
    L = 0.3
    a1, w1, c1 = 0.7, 2.3, 0.4
    a2, w2, c2 = 0.9, 3.1, 1.1
    traj = lambda t: (c1 + a1 * np.sin(w1 * t), c2 + a2 * np.sin(w2 * t + 0.3))  # noqa: E731
    for t in (0.0, 0.37, 1.2):
        p1, p2 = traj(t)
        x = np.array([[p1, a1 * w1 * np.cos(w1 * t), -a1 * w1**2 * np.sin(w1 * t),
                       p2, a2 * w2 * np.cos(w2 * t + 0.3), -a2 * w2**2 * np.sin(w2 * t + 0.3)]])
        h = 1e-4
        for seg, d in ((1, 0.1), (1, 0.25), (2, 0.1), (2, 0.25)):
            acc = (_point(t + h, traj, L, seg, d) - 2 * _point(t, traj, L, seg, d)
                   + _point(t - h, traj, L, seg, d)) / h**2
            f = acc - np.array([0.0, -G])
            ang = p1 if seg == 1 else p1 + p2
            ex = np.array([np.sin(ang), -np.cos(ang)])
            ey = np.array([np.cos(ang), np.sin(ang)])
            expected = np.array([f @ ex, f @ ey])
            got = (kin.accel_upper(x, d) if seg == 1 else kin.accel_forearm(x, L, d))[0]
            np.testing.assert_allclose(got, expected, atol=2e-5)


def test_rest_hanging_reads_minus_g_on_x():
    x = np.zeros((1, 6))
    np.testing.assert_allclose(kin.accel_upper(x, 0.2)[0], [-G, 0.0], atol=1e-12)
    np.testing.assert_allclose(kin.accel_forearm(x, 0.3, 0.2)[0], [-G, 0.0], atol=1e-12)


def test_fig2_configurations_are_indistinguishable_at_rest():
    """Paper Fig. 2: static states with the same phi1 + phi2 give the same forearm readings."""
    for xa, xb in (([0, 0, 0, np.pi / 4, 0, 0], [3 * np.pi / 4, 0, 0, -np.pi / 2, 0, 0]),
                   ([0, 0, 0, np.pi / 2, 0, 0], [np.pi / 3, 0, 0, np.pi / 6, 0, 0])):
        m = LimbModel.preset("I2A")
        np.testing.assert_allclose(m.h(np.array(xa, float)), m.h(np.array(xb, float)), atol=1e-12)


def test_gyroscopes():
    x = np.array([[0.1, 1.5, 0.0, 0.2, -0.4, 0.0]])
    assert kin.gyro(x, 2)[0, 0] == pytest.approx(1.1)
    assert kin.gyro(x, 1)[0, 0] == pytest.approx(1.5)


def test_jacobian_matches_finite_differences(preset):
    rng = np.random.default_rng(3)
    model = LimbModel(sensors=preset.sensors + (Sensor("g1", "gyroscope", "upper", 0, 1e-4),),
                      name="all")
    X = random_states(rng, 20)
    J = model.jacobian(X)
    eps = 1e-6
    for k in range(6):
        dx = np.zeros(6)
        dx[k] = eps
        fd = (model.h(X + dx) - model.h(X - dx)) / (2 * eps)
        np.testing.assert_allclose(J[:, :, k], fd, atol=1e-6, rtol=1e-6)


def test_wrap_angle_half_open_interval():
    a = np.array([np.pi, -np.pi, 3 * np.pi, -3 * np.pi, 0.5, 2 * np.pi + 0.5, -0.5])
    w = wrap_angle(a)
    np.testing.assert_allclose(w, [np.pi, np.pi, np.pi, np.pi, 0.5, 0.5, -0.5], atol=1e-12)
    assert np.all((w > -np.pi) & (w <= np.pi))


def test_transition_matrix_integrates_constant_acceleration():
    F = transition_matrix(0.1)
    x = np.array([0.2, 1.0, 3.0, -0.1, -2.0, 4.0])
    y = F @ x
    np.testing.assert_allclose(y[:3], [0.2 + 0.1 + 0.5 * 3 * 0.01, 1.3, 3.0])
    np.testing.assert_allclose(y[3:], [-0.1 - 0.2 + 0.5 * 4 * 0.01, -1.6, 4.0])


@pytest.mark.parametrize("kappa", [0.0, 1e-9, 0.5, 10.0, 40.0])
@pytest.mark.parametrize("dt", [0.004, 0.02, 0.5])
def test_velocity_reverting_transition_is_the_exponential_of_its_drift(kappa, dt):
    """link_transition against scipy's matrix exponential of phi' = omega, omega' = alpha,
    alpha' = -kappa omega (an independent computation of the same matrix)."""
    from scipy.linalg import expm

    from limbkin.model.transition import link_transition

    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, -kappa, 0.0]])
    np.testing.assert_allclose(link_transition(dt, kappa), expm(A * dt), rtol=1e-10, atol=1e-13)
    F = transition_matrix(dt, (kappa, 2.0 * kappa))
    A2 = A.copy()
    A2[2, 1] = -2.0 * kappa
    np.testing.assert_allclose(F[:3, :3], expm(A * dt), rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(F[3:, 3:], expm(A2 * dt), rtol=1e-10, atol=1e-13)
    assert not F[:3, 3:].any() and not F[3:, :3].any()


def test_velocity_reversion_of_a_model_reaches_every_transition_matrix():
    """A model's kappa is used by F, F_steps (uneven steps) and the residuals that fit Q;
    a sinusoid of angular frequency w is then followed exactly when kappa = w^2."""
    from dataclasses import replace

    from limbkin.model import transition_residuals

    w = 2.0 * np.pi * 0.4
    m = replace(LimbModel.preset("I2A"), kappa=(w * w, 0.0))
    t = np.array([0.0, 0.01, 0.03, 0.1, 0.35])
    F = m.F_steps(t)
    for k in range(1, len(t)):
        np.testing.assert_allclose(F[k], m.F(t[k] - t[k - 1]), rtol=0, atol=1e-15)
        np.testing.assert_allclose(F[k], transition_steps(t, m.kappa)[k], rtol=0, atol=0)
    X = np.zeros((len(t), 6))
    X[:, 0] = 0.7 + 0.3 * np.sin(w * t)
    X[:, 1] = 0.3 * w * np.cos(w * t)
    X[:, 2] = -0.3 * w * w * np.sin(w * t)
    np.testing.assert_allclose(transition_residuals(t, X, m.kappa)[:, :3], 0.0, atol=1e-12)
    assert np.abs(transition_residuals(t, X)[:, 2]).max() > 0.01     # CA does not follow it
    with pytest.raises(InputError, match="kappa"):
        replace(m, kappa=(-1.0, 0.0))
    with pytest.raises(InputError, match="kappa"):
        replace(m, kappa=(1.0,))


def test_unwrap_state_removes_two_pi_jumps_of_the_angles_only():
    from limbkin.model.kinematics import unwrap_state, wrap_state

    t = np.linspace(0.0, 1.0, 50)
    X = np.column_stack([3.0 + 1.0 * t, -5.0 * t, np.ones(50), -3.0 - 1.0 * t, 4.0 * t, t])
    W = wrap_state(X)
    assert np.max(np.abs(np.diff(W[:, 0]))) > 6.0           # wrapped: jumps across +-pi
    U = unwrap_state(W)
    np.testing.assert_allclose(U, X, atol=1e-12)            # the continuous trajectory back
    assert U is not W and np.max(np.abs(np.diff(W[:, 3]))) > 6.0   # input left as it was
