"""Kinematics of the 2-link planar chain and the inertial sensor models (paper §II-A, §II-D).

State (eqs. 1-2), one row per particle::

    x = [phi1, omega1, alpha1, phi2, omega2, alpha2]

* ``phi1``: angle of segment 1 (upper arm / thigh) from the downward vertical; hanging = 0,
  forward flexion positive.
* ``phi2``: angle of segment 2 (forearm / shank) relative to segment 1; straight = 0.
* ``omega``, ``alpha``: their first and second time derivatives.

Sensor frames: each sensor's axis ``x`` lies along its segment pointing away from the
segment's proximal joint, ``y`` is perpendicular to it in the motion plane (``x`` turned by
+90 deg).  Accelerometers measure *specific force* (acceleration minus gravity), so a sensor
on a hanging chain at rest reads ``x = -g``, ``y = 0``.

Equations implemented here, with ``theta = phi1 + phi2`` the absolute forearm angle:

* eq. (3), a point on segment 1 at distance ``l`` from the shoulder O::

      h1 = [-l*omega1**2 - g*cos(phi1),  l*alpha1 + g*sin(phi1)]

* eqs. (4)-(5), a point on segment 2 at distance ``l`` from the elbow O2::

      h2 = h_joint(x, L) + h1(x1 + x2, l)
      h_joint = [-L*omega1**2*cos(phi2) + L*alpha1*sin(phi2),
                  L*omega1**2*sin(phi2) + L*alpha1*cos(phi2)]

* eq. (11), gyroscope on segment 2 reads ``omega1 + omega2``; one on segment 1 reads
  ``omega1``.

All functions are vectorised: ``x`` has shape ``(N, 6)`` (a single state ``(6,)`` also works).
"""
from __future__ import annotations

import numpy as np

GRAVITY = 9.81  # m/s^2, norm of the gravitational vector g

#: indices of the state components
PHI1, OMEGA1, ALPHA1, PHI2, OMEGA2, ALPHA2 = range(6)
STATE_NAMES = ("phi1", "omega1", "alpha1", "phi2", "omega2", "alpha2")
STATE_UNITS = ("rad", "rad/s", "rad/s^2", "rad", "rad/s", "rad/s^2")
ANGLE_INDICES = (PHI1, PHI2)
RATE_INDICES = (OMEGA1, ALPHA1, OMEGA2, ALPHA2)


def wrap_angle(a):
    """Wrap angles to the half-open interval ]-pi, pi] (paper §II-A)."""
    a = np.asarray(a, dtype=float)
    w = np.mod(a + np.pi, 2.0 * np.pi) - np.pi  # [-pi, pi[
    return np.where(w == -np.pi, np.pi, w)


def wrap_state(x):
    """Return a copy of state array(s) ``x`` with both angle components wrapped."""
    x = np.array(x, dtype=float, copy=True)
    x[..., PHI1] = wrap_angle(x[..., PHI1])
    x[..., PHI2] = wrap_angle(x[..., PHI2])
    return x


def unwrap_state(X):
    """A copy of a trajectory ``X`` (T, 6) with both angles unwrapped along time (no jumps
    of 2 pi between samples): the continuous form a smoother's start needs."""
    X = np.array(X, dtype=float, copy=True)
    X[:, [PHI1, PHI2]] = np.unwrap(X[:, [PHI1, PHI2]], axis=0)
    return X


def rotate(xy, angle):
    """(T, 2) in-plane vectors turned by ``angle`` (rad, from x towards y): R(angle) v.

    A sensor mounted at tilt ``tau`` from its segment's axes reads R(-tau) f for the
    specific force f in the segment's axes; ``rotate(reading, tau)`` turns it back.
    """
    xy = np.asarray(xy, float)
    c, s = np.cos(angle), np.sin(angle)
    return np.column_stack([c * xy[:, 0] - s * xy[:, 1], s * xy[:, 0] + c * xy[:, 1]])


def accel_upper(x, distance, gravity=GRAVITY):
    """Eq. (3): specific force (N, 2) at ``distance`` m along segment 1, in segment-1 axes."""
    x = np.atleast_2d(x)
    phi, om, al = x[:, PHI1], x[:, OMEGA1], x[:, ALPHA1]
    return np.stack([-distance * om**2 - gravity * np.cos(phi),
                     distance * al + gravity * np.sin(phi)], axis=1)


def accel_forearm(x, upper_length, distance, gravity=GRAVITY):
    """Eqs. (4)-(5): specific force (N, 2) at ``distance`` m along segment 2, in its axes."""
    x = np.atleast_2d(x)
    L = upper_length
    om1, al1, phi2 = x[:, OMEGA1], x[:, ALPHA1], x[:, PHI2]
    theta = x[:, PHI1] + phi2
    om = om1 + x[:, OMEGA2]
    al = al1 + x[:, ALPHA2]
    c2, s2 = np.cos(phi2), np.sin(phi2)
    hx = -L * om1**2 * c2 + L * al1 * s2 - distance * om**2 - gravity * np.cos(theta)
    hy = L * om1**2 * s2 + L * al1 * c2 + distance * al + gravity * np.sin(theta)
    return np.stack([hx, hy], axis=1)


def jac_accel_upper(x, distance, gravity=GRAVITY):
    """Analytic Jacobian (N, 2, 6) of :func:`accel_upper` with respect to the state."""
    x = np.atleast_2d(x)
    n = x.shape[0]
    J = np.zeros((n, 2, 6))
    phi, om = x[:, PHI1], x[:, OMEGA1]
    J[:, 0, PHI1] = gravity * np.sin(phi)
    J[:, 0, OMEGA1] = -2.0 * distance * om
    J[:, 1, PHI1] = gravity * np.cos(phi)
    J[:, 1, ALPHA1] = distance
    return J


def jac_accel_forearm(x, upper_length, distance, gravity=GRAVITY):
    """Analytic Jacobian (N, 2, 6) of :func:`accel_forearm` with respect to the state."""
    x = np.atleast_2d(x)
    n = x.shape[0]
    L = upper_length
    om1, al1, phi2 = x[:, OMEGA1], x[:, ALPHA1], x[:, PHI2]
    theta = x[:, PHI1] + phi2
    om = om1 + x[:, OMEGA2]
    c2, s2 = np.cos(phi2), np.sin(phi2)
    st, ct = np.sin(theta), np.cos(theta)
    J = np.zeros((n, 2, 6))
    J[:, 0, PHI1] = gravity * st
    J[:, 0, PHI2] = L * om1**2 * s2 + L * al1 * c2 + gravity * st
    J[:, 0, OMEGA1] = -2.0 * L * om1 * c2 - 2.0 * distance * om
    J[:, 0, OMEGA2] = -2.0 * distance * om
    J[:, 0, ALPHA1] = L * s2
    J[:, 1, PHI1] = gravity * ct
    J[:, 1, PHI2] = L * om1**2 * c2 - L * al1 * s2 + gravity * ct
    J[:, 1, OMEGA1] = 2.0 * L * om1 * s2
    J[:, 1, ALPHA1] = L * c2 + distance
    J[:, 1, ALPHA2] = distance
    return J


def gyro(x, segment):
    """Eq. (11): angular rate (N, 1) of segment ``segment`` (1: omega1, 2: omega1+omega2)."""
    x = np.atleast_2d(x)
    w = x[:, OMEGA1] + (x[:, OMEGA2] if segment == 2 else 0.0)
    return w[:, None]


def jac_gyro(x, segment):
    """Jacobian (N, 1, 6) of :func:`gyro`."""
    x = np.atleast_2d(x)
    J = np.zeros((x.shape[0], 1, 6))
    J[:, 0, OMEGA1] = 1.0
    if segment == 2:
        J[:, 0, OMEGA2] = 1.0
    return J


def joint_positions(x, upper_length, forearm_length):
    """Elbow and wrist positions (N, 2) each, in the plane (x forward, y up), shoulder at 0.

    Used for drawing arm configurations (paper Fig. 2, Fig. 7).
    """
    x = np.atleast_2d(x)
    phi1, theta = x[:, PHI1], x[:, PHI1] + x[:, PHI2]
    elbow = upper_length * np.stack([np.sin(phi1), -np.cos(phi1)], axis=1)
    wrist = elbow + forearm_length * np.stack([np.sin(theta), -np.cos(theta)], axis=1)
    return elbow, wrist
