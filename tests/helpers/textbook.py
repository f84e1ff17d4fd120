"""An independent textbook Kalman + Rauch-Tung-Striebel smoother on the linear-Gaussian
gyroscope model, and that model with its bounds far away."""
import numpy as np

from limbkin.model import LimbModel

from helpers.linear import X0, reference_F


def textbook_rts(model, Z, extra=None, q=None, P0=None):
    """Independent KF (simple form, matrix inverses) + RTS, prior N(X0, Q) at t = 0
    (N(X0, P0) if given).
    ``extra`` = (He (k, 6), Re (k,), ze (k,)): rows appended to every sample's observation.
    ``q`` (T, 6): per-step process noise diag(q[t]) on the step t-1 -> t instead of Q."""
    F, Q, R = reference_F(model), model.Q, np.diag(model.R_diag)
    H = model.jacobian(np.zeros(6))[0]
    if extra is not None:
        H = np.vstack([H, extra[0]])
        R = np.diag(np.concatenate([model.R_diag, extra[1]]))
        Z = np.column_stack([Z, np.tile(extra[2], (len(Z), 1))])
    x, P = X0.copy(), (Q if P0 is None else P0).copy()
    mf, Pf, mp, Pp = [], [], [], []
    for t, z in enumerate(Z):
        if t:
            x, P = F @ x, F @ P @ F.T + (Q if q is None else np.diag(q[t]))
        mp.append(x)
        Pp.append(P)
        ok = np.isfinite(z)                       # missing channels: rows left out
        Hk, Rk = H[ok], R[np.ix_(ok, ok)]
        K = P @ Hk.T @ np.linalg.inv(Hk @ P @ Hk.T + Rk)
        x = x + K @ (z[ok] - Hk @ x)
        P = (np.eye(6) - K @ Hk) @ P
        mf.append(x)
        Pf.append(P)
    ms, Ps = [mf[-1]], [Pf[-1]]
    for t in range(len(Z) - 2, -1, -1):
        G = Pf[t] @ F.T @ np.linalg.inv(Pp[t + 1])
        ms.insert(0, mf[t] + G @ (ms[0] - mp[t + 1]))
        Ps.insert(0, Pf[t] + G @ (Ps[0] - Pp[t + 1]) @ G.T)
    return np.array(ms), np.array(Ps)


def loose_box(model):
    """The gyro model with bounds far away (the exact linear smoother has no bounds)."""
    return LimbModel(sensors=model.sensors, q=model.q, lower=(-1e3,) * 6, upper=(1e3,) * 6,
                     name=model.name, kappa=model.kappa)
