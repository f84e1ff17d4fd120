"""A prior on posture: where the limb spends its time (beyond the paper).

With the accelerometers on the distal segment only (IAG, IA, I2A) the split of the forearm's
absolute angle into the upper-segment angle phi1 and the joint angle phi2 is weakly
observed; on recordings whose sensor model is poor (such as the RepoIMU pendulum's) the MAP
trajectory under the transition alone puts the split far from the reference.  A posture
prior says where the angles usually are:

    phi1_t ~ N(mu1, sd1^2),   phi2_t ~ N(mu2, sd2^2)      at every sample t,

entered into the MAP cost of :mod:`limbkin.estimators.smoothing` as one pseudo-observation
of each angle per sample (a residual wrapped to ]-pi, pi]).  Applied at every sample it acts
as a mean-reverting prior (T independent terms), stronger in aggregate than the angles'
marginal distribution; it is meant to be fitted (:func:`fit_posture`) to reference
recordings of the same kind of movement -- the pendulum experiment fits it, like the
transition regimes, to its calibration trial.  Who uses it: the RBPF (``rbpf``, and the
forward pass of both smoothers) as a second EKF update per sample by the same
pseudo-observations, and the MAP fits of ``rbpf-smoother`` (along its lineages) and
``map-smoother``.  The point-particle filters and the EKF / C-EKF do not use it.

Why opt-in: where the data do not pin the split down, the prior supplies where this limb
spends its time; on motion that ranges farther than the reference it pulls the estimates
back, so the built-in ``human`` transition carries none.

Evidence: docs/negative-results.md ("The posture prior on free arm motion").
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..errors import InputError
from . import kinematics as kin

ANGLES = list(kin.ANGLE_INDICES)   # the state components the prior is on (phi1, phi2)


@dataclass(frozen=True)
class Posture:
    """phi1 ~ N(mean[0], sd[0]^2) and phi2 ~ N(mean[1], sd[1]^2) at every sample (rad)."""

    mean: tuple[float, float]
    sd: tuple[float, float]
    name: str = "posture"

    def __post_init__(self):
        for key, v in (("mean", self.mean), ("sd", self.sd)):
            if len(v) != 2 or not all(math.isfinite(float(x)) for x in v):
                raise InputError(f"posture {key}: expected two finite values (phi1, phi2), got {v!r}")
        if not all(float(s) > 0 for s in self.sd):
            raise InputError(f"posture sd: expected two positive values (rad), got {self.sd!r}")
        object.__setattr__(self, "mean", tuple(float(x) if -math.pi < float(x) <= math.pi
                                               else float(kin.wrap_angle(x)) for x in self.mean))
        object.__setattr__(self, "sd", tuple(float(x) for x in self.sd))

    def state_terms(self):
        """(mu (6,), precision (6,)): the prior's mean and 1 / sd^2 on the angle components
        (indices 0 and 3), precision 0 elsewhere."""
        mu, prec = np.zeros(6), np.zeros(6)
        mu[ANGLES], prec[ANGLES] = self.mean, 1.0 / np.square(self.sd)
        return mu, prec

    def update_rows(self):
        """The prior as pseudo-observations of the state, for a Kalman update: (H (2, 6)
        picking phi1 and phi2, the observed values mu (2,), their variances sd^2 (2,));
        the residual mu - phi is to be wrapped to ]-pi, pi]."""
        mu, prec = self.state_terms()
        H = np.zeros((2, 6))
        H[[0, 1], ANGLES] = 1.0
        return H, mu[ANGLES], 1.0 / prec[ANGLES]

    def cost(self, X) -> float:
        """1/2 sum_t sum_angles wrap(x - mu)^2 / sd^2 over a trajectory X (T, 6)."""
        d = kin.wrap_angle(np.asarray(X, float)[:, ANGLES] - np.asarray(self.mean))
        return 0.5 * float(np.sum(d**2 * (1.0 / np.square(self.sd))))


def fit_posture(recordings, name: str = "fitted") -> Posture:
    """The posture prior of reference trajectories ``[(time, X (T, 6)), ...]``: per angle the
    circular mean mu = atan2(mean sin phi, mean cos phi) and sd = sqrt(mean wrap(phi - mu)^2)
    over every finite sample."""
    cols = []
    for k, (_, X) in enumerate(recordings):
        X = np.asarray(X, float)
        if X.ndim != 2 or X.shape[1] != 6:
            raise InputError(f"posture reference {k}: expected a (T, 6) state array, got {X.shape}")
        cols.append(X[:, ANGLES])
    A = np.concatenate(cols) if cols else np.empty((0, 2))
    A = A[np.all(np.isfinite(A), axis=1)]
    if len(A) < 2:
        raise InputError("posture: the references hold fewer than 2 finite samples")
    mu = np.arctan2(np.mean(np.sin(A), axis=0), np.mean(np.cos(A), axis=0))
    sd = np.sqrt(np.mean(kin.wrap_angle(A - mu) ** 2, axis=0))
    if not np.all(sd > 0):
        raise InputError("posture: an angle of the references never moves (sd 0)")
    return Posture(tuple(mu), tuple(sd), name)


def from_dict(d, where: str) -> Posture:
    """A [posture] table of a layout file: ``mean = [phi1, phi2]``, ``sd = [phi1, phi2]`` (rad)."""
    if not isinstance(d, dict):
        raise InputError(f"{where}: expected a table with keys 'mean' and 'sd'")
    bad = set(d) - {"mean", "sd"}
    if bad:
        raise InputError(f"{where}: unknown key {sorted(bad)[0]!r}: expected 'mean' and 'sd'")
    for k in ("mean", "sd"):
        if k not in d:
            raise InputError(f"{where}: missing key '{k}' (two values: phi1, phi2, rad)")
        v = d[k]
        if not isinstance(v, list) or len(v) != 2 or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            raise InputError(f"{where}.{k}: expected two numbers [phi1, phi2], got {v!r}")
        if not all(math.isfinite(x) for x in v):
            raise InputError(f"{where}.{k}: expected two finite numbers [phi1, phi2], got {v!r}")
    if not all(x > 0 for x in d["sd"]):
        raise InputError(f"{where}.sd: expected two positive values (rad), got {d['sd']!r}")
    try:
        return Posture(tuple(d["mean"]), tuple(d["sd"]))
    except InputError as e:
        raise InputError(f"{where}: {e}") from None


def with_posture(model, posture):
    """``model`` with the posture prior ``posture`` (None removes it)."""
    return replace(model, posture=posture)
