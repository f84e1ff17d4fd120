"""Extended Kalman filter (EKF) and constrained EKF (C-EKF), paper §III-B and §IV-B.

Predict (eq. 8 linear, so exact):   x- = F x,  P- = F P F^T + Q.
C-EKF additionally projects the predicted state into C ("prior estimate projection",
Simon 2010, ref. [40] of the paper): x- <- clip(x-, b, c).

Update with the Jacobian H of h at x- (analytic, eqs. 3-5, 11), only over the observed
channels (NaN = missing)::

    S = H P- H^T + R,   K = P- H^T S^-1,   x = x- + K (z - h(x-)),
    P = (I - K H) P- (I - K H)^T + K R K^T     (Joseph form, then symmetrised)

Angles are wrapped to ]-pi, pi] after each step.  ``loglik`` is log N(z; h(x-), S).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model import kinematics as kin
from ..model.limb import LimbModel
from ..registry import register
from .base import OnlineFilter
from .gaussian import kalman_update
from .init import N_KALMAN_INIT, initial_particles, weighted_moments
from .results import Estimate

@dataclass(frozen=True)
class KalmanSettings:
    """The Kalman filters have no options: their model is the whole of their settings."""


@register("ekf", kind="online", settings=KalmanSettings, paper="§III-B",
          summary="extended Kalman filter: the cheapest, unconstrained; a baseline")
class EKF(OnlineFilter):
    """Extended Kalman filter on the model of §II; ``constrained=True`` gives the C-EKF."""

    method = "ekf"

    def __init__(self, model: LimbModel, x0=None, constrained: bool = False, seed: int = 0):
        super().__init__(model, x0)
        self.constrained = constrained
        self.seed = seed
        self.x = None
        self.P = None
        if constrained:
            self.method = "c-ekf"

    def _estimate(self, time, ll, z):
        return Estimate(time, self.x.copy(), self.P.copy(), loglik=ll,
                        n_missing=int(np.sum(~np.isfinite(z))))

    def _initialise(self, z, time):
        m = self.model
        if self.x0 is not None:
            self.x, self.P = self.x0.copy(), m.Q.copy()
            if self.constrained:
                self.x = m.project(self.x)
            self._update(z)
            return self._estimate(time, self._ll, z)
        rng = np.random.default_rng(self.seed)
        X, logw, _ = initial_particles(m, z, N_KALMAN_INIT, rng, None, self.constrained)
        self.x, self.P = weighted_moments(X, logw)
        return self._estimate(time, 0.0, z)

    def _update(self, z):
        m = self.model
        self.x, self.P, self._ll = kalman_update(self.x, self.P, z, m.h(self.x)[0],
                                                 m.jacobian(self.x)[0], m.R_diag)
        self.x = kin.wrap_state(self.x)

    def predict(self, dt):
        F = self.model.F(dt)
        self.x = kin.wrap_state(F @ self.x)
        self.P = F @ self.P @ F.T + self.model.Q
        if self.constrained:
            self.x = self.model.project(self.x)

    def _advance(self, z, dt, time):
        self.predict(dt)
        self._update(z)
        return self._estimate(time, self._ll, z)


@register("c-ekf", kind="online", settings=KalmanSettings, paper="§IV-B",
          summary="EKF with the prediction projected into the bounds: cheap, low compute")
class CEKF(EKF):
    """Constrained EKF: EKF with the predicted state projected into C (§IV-B)."""

    method = "c-ekf"

    def __init__(self, model: LimbModel, x0=None, seed: int = 0):
        super().__init__(model, x0, constrained=True, seed=seed)
