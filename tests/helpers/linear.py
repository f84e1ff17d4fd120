"""The linear-Gaussian gyroscope-only model (eq. 11: omega1 and omega1 + omega2), where the
Kalman filter is exact, and an independent textbook Kalman filter for it."""
import numpy as np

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
