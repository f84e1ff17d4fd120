"""Estimator health: the projection of angles into C.

An angle that crosses pi, wrapped to -pi, clipped onto the far bound of C jumps across the
box; projection sends it to the bound nearest along the circle instead, in the model and in
the particle filters' compiled and reference proposals alike.
"""
import math
from dataclasses import replace

import numpy as np
import pytest

from limbkin.estimators import codegen, reference
from limbkin.model import LimbModel


# ---- the nearest-bound projection ------------------------------------------------------
def test_project_sends_angles_to_the_nearest_bound_along_the_circle():
    m = LimbModel.preset("I2A")   # phi1 in [-pi/6, pi], phi2 in [0, pi]
    inside = np.array([0.3, 1.0, 2.0, 1.2, -1.0, 5.0])
    cases = [  # (component, value, expected)
        (0, -3.14, math.pi),          # just past pi, wrapped: the near bound pi
        (0, 3.15, math.pi),           # just past pi, unwrapped
        (0, -0.53, -math.pi / 6),     # just below -pi/6
        (0, -1.7, -math.pi / 6),      # nearer -pi/6 than pi (threshold 5 pi / 12 - pi)
        (0, -1.9, math.pi),           # nearer pi
        (3, -0.01, 0.0),
        (3, -3.1, math.pi),
        (1, 12.0, 10.0), (1, -12.0, -10.0),    # rates: plain clipping
        (2, 80.0, 70.0), (5, -150.0, -100.0),  # accelerations too
    ]
    X = np.tile(inside, (len(cases), 1))
    for row, (k, v, _) in enumerate(cases):
        X[row, k] = v
    P = m.project(X)
    for row, (k, v, want) in enumerate(cases):
        assert P[row, k] == want, (k, v)
        rest = np.arange(6) != k
        np.testing.assert_array_equal(P[row, rest], inside[rest])
    np.testing.assert_array_equal(m.project(inside), inside)   # (6,) states, unchanged in C
    assert m.project(np.array([0.0, 0, 0, -3.1, 0, 0]))[3] == math.pi


def test_project_clips_plainly_where_the_angle_bounds_span_a_turn():
    m = replace(LimbModel.preset("I2A"), lower=(-4.0, -10, -40, -math.pi, -10, -100),
                upper=(3.0, 10, 70, math.pi, 10, 100))
    P = m.project(np.array([[3.1, 0, 0, math.pi, 0, 0], [-4.5, 0, 0, -math.pi, 0, 0]]))
    assert P[0, 0] == 3.0 and P[1, 0] == -4.0
    assert P[0, 3] == math.pi and P[1, 3] == -math.pi


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_ekf_proposal_mean_goes_to_the_nearest_bound(backend):
    """A particle at phi1 = 3.14 turning on (omega1 = 5 rad/s) predicts phi1 past pi, i.e.
    near -pi after wrapping: its proposal mean goes to pi, not to -pi/6; likewise phi2
    at 3.13 opening, and a rate past its bound clips.  With z = h(prediction) the EKF
    correction is 0 and eps = 0 puts each sample on its projected mean."""
    m = LimbModel.preset("I2A")
    dt = 0.02
    X = np.array([[3.14, 5.0, 0.0, 1.0, 0.0, 0.0],      # phi1 crosses pi
                  [1.0, 0.0, 0.0, 3.13, 5.0, 0.0],      # phi2 crosses pi
                  [1.0, 0.0, 0.0, 0.01, -5.0, 0.0],     # phi2 crosses 0: stays at 0
                  [1.0, 9.9, 60.0, 1.0, 0.0, 0.0]])     # omega1 past 10: clipped
    expect = [(0, math.pi), (3, math.pi), (3, 0.0), (1, 10.0)]
    for row, (k, want) in enumerate(expect):
        xp = m.F(dt) @ X[row]
        z = m.h(xp)[0]
        n = 1
        eps = np.zeros((n, 6))
        x_prev = X[row:row + 1]
        if backend == "numpy":
            out, lw = reference.propagate_ekf(m, x_prev, np.zeros(n), z, 1.0 / m.R_diag, 0.0, dt,
                                              True, eps)
        else:
            outT, lw = np.empty((6, n)), np.empty(n)
            codegen.kernels_for(m.structure).propagate_ekf(
                np.ascontiguousarray(x_prev.T), np.zeros(n), z, 1.0 / m.R_diag, 0.0, dt, m.Q_diag,
                m.lower_bound, m.upper_bound, True, m.sensor_table()[2], m.upper_length,
                m.gravity, np.ascontiguousarray(eps.T), outT, lw, 0, n)
            out = outT.T
        assert out[0, k] == want, (row, out[0])
        assert np.isfinite(lw[0])   # on the bound: inside C
