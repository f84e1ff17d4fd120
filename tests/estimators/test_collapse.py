"""Estimator health when a particle cloud collapses, and the projection of angles into C.

Two failures that come together: a post-regularisation kernel built from a collapsed
cloud's covariance (zero once one particle carries all the weight) keeps the cloud on one
particle, and an angle that crosses pi, wrapped to -pi, clipped onto the far bound of C
jumps across the box.  A recording where both happen is reproduced with the simulator, and
each rule is tested on its own.
"""
import math
from dataclasses import replace

import numpy as np
import pytest

from limbkin.estimators import codegen, estimate, filter, make_filter, reference
from limbkin.estimators import particle
from limbkin.estimators.particle import DEGENERATE_ESS
from limbkin.model import LimbModel
from limbkin.model.kinematics import wrap_angle
from limbkin.simulate import simulate

#: the smallest sd (any component, any sample) a healthy filter reports; a collapsed cloud
#: reported exactly 0 (or 1e-16)
SD_FLOOR = 1e-6
#: the largest one-step change of an angle estimate (rad) the test accepts: a jump onto the
#: far bound is several radians, a real arm moves far less in 20 ms
MAX_ANGLE_STEP = 1.0


def _table6_config2():
    """I2A with the paper's Table 6 configuration-2 geometry: L = 0.29 m, the forearm
    accelerometers at 0.20 and 0.24 m."""
    base = LimbModel.preset("I2A")
    near, far = base.sensors
    return replace(base, upper_length=0.29,
                   sensors=(replace(near, distance=0.20), replace(far, distance=0.24)))


def test_reported_collapse_keeps_spread_and_angles_continuous():
    """20 s of reaching, C-ERPF with 1000 particles from the truth's first state: the
    cloud degenerates (else the test would be empty), yet keeps a spread, and no angle
    estimate jumps across the box."""
    model = _table6_config2()
    rec = simulate(model, 20.0, 50.0, 51, motion="reaching")
    res = estimate("c-erpf", model, rec.time, rec.Z, n_particles=1000, seed=51, x0=rec.truth[0])
    assert (res.ess < DEGENERATE_ESS).any()
    assert np.isfinite(res.mean).all() and np.isfinite(res.cov).all()
    assert res.sd.min() > SD_FLOOR
    steps = np.abs(wrap_angle(np.diff(res.mean[:, [0, 3]], axis=0)))
    assert steps.max() < MAX_ANGLE_STEP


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
    P = m.project_circular(X)
    for row, (k, v, want) in enumerate(cases):
        assert P[row, k] == want, (k, v)
        rest = np.arange(6) != k
        np.testing.assert_array_equal(P[row, rest], inside[rest])
    np.testing.assert_array_equal(m.project_circular(inside), inside)   # (6,) states, unchanged in C
    assert m.project_circular(np.array([0.0, 0, 0, -3.1, 0, 0]))[3] == math.pi


def test_project_clips_plainly_where_the_angle_bounds_span_a_turn():
    m = replace(LimbModel.preset("I2A"), lower=(-4.0, -10, -40, -math.pi, -10, -100),
                upper=(3.0, 10, 70, math.pi, 10, 100))
    P = m.project_circular(np.array([[3.1, 0, 0, math.pi, 0, 0], [-4.5, 0, 0, -math.pi, 0, 0]]))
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


# ---- the degenerate rule ---------------------------------------------------------------
def _outlier_run(backend, threads=1):
    """I2A, 14 samples of reaching, one observation (sample 10) offset by 2 m/s^2 so that
    one particle takes almost all the weight: ESS ~ 1 at samples 10 and 11."""
    m = LimbModel.preset("I2A")
    rec = simulate(m, 4.0, 50.0, seed=5, motion="reaching")
    Z = rec.Z[:14].copy()
    Z[10] += 2.0
    flt = make_filter("c-erpf", m, n_particles=200, seed=3, x0=rec.truth[0], backend=backend,
                      threads=threads)
    return filter(flt, rec.time[:14], Z)


def test_degenerate_step_keeps_the_healthy_spread_on_both_backends():
    """In a degenerate step the kernel comes from the last healthy covariance (plus q), so
    the resampled cloud keeps a spread; the numpy reference, the general numba path
    (threads) and the fused one do the same to round-off."""
    a, b, c = _outlier_run("numpy"), _outlier_run("numba"), _outlier_run("numba", threads=2)
    assert a.ess[10] < DEGENERATE_ESS and a.resampled[10]
    assert a.ess[9] >= DEGENERATE_ESS
    assert a.sd[10, 0] > 5e-3   # well above what the collapsed cloud's own kernel gives
    for other in (b, c):
        assert (other.resampled == a.resampled).all()
        np.testing.assert_allclose(other.mean, a.mean, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(other.cov, a.cov, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(other.ess, a.ess, rtol=1e-9)
    np.testing.assert_array_equal(b.mean, c.mean)


def test_without_the_rule_the_outlier_step_collapses(monkeypatch):
    """The same run with the rule switched off (threshold 0): the kernel of the collapsed
    cloud leaves almost no spread -- what the rule is there to prevent."""
    monkeypatch.setattr(particle, "DEGENERATE_ESS", 0.0)
    res = _outlier_run("numba")
    assert res.sd[10, 0] < 2e-3


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_few_particles_every_step_degenerate(backend):
    """With 4 particles every step is degenerate (ESS <= 4): the kernel is the initial
    cloud's covariance plus q throughout; both backends agree and never lose the spread."""
    m = LimbModel.preset("I2A")
    rec = simulate(m, 1.0, 50.0, seed=1)
    runs = [filter(make_filter("c-erpf", m, n_particles=4, seed=2, x0=rec.truth[0], backend=be,
                               ess_threshold=1.0), rec.time[:8], rec.Z[:8])
            for be in ("numpy", backend)]
    a, b = runs
    assert a.resampled[1:].all()
    assert a.sd[1:].min() > 0.0
    np.testing.assert_allclose(b.mean, a.mean, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(b.cov, a.cov, rtol=1e-9, atol=1e-9)


def test_degenerate_kernel_covariance_is_never_singular():
    m = LimbModel.preset("I2A")
    flt = particle.ParticleFilter(m, 10, backend="numpy")
    flt._hcov[...] = 0.0                      # a collapsed "healthy" covariance
    flt._hcov[0, 0] = flt._hcov[1, 1] = flt._hcov[0, 1] = flt._hcov[1, 0] = 1.0   # rank 1
    K = flt._degenerate_kernel_cov()
    assert np.linalg.eigvalsh(K).min() >= m.Q_diag.min() * (1 - 1e-12)
    np.testing.assert_allclose(np.diag(K) - np.diag(flt._hcov), m.Q_diag, rtol=1e-12)
    np.testing.assert_array_equal(K - np.diag(np.diag(K)), flt._hcov - np.diag(np.diag(flt._hcov)))
