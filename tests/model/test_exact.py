"""The compiled twins of limbkin.model.exact against the NumPy kinematics, bit for bit."""
from __future__ import annotations

import numpy as np
import pytest
from numba import njit

from limbkin.model import LimbModel, kinematics as kin
from limbkin.model import exact
from limbkin.model.limb import PRESETS


@njit(cache=True)
def _wrap_all(a, out):
    for i in range(a.shape[0]):
        out[i] = exact.wrap(a[i])


@njit(cache=True)
def _project_all(X, lo, hi):
    for t in range(X.shape[0]):
        exact.project_into(X[t], lo, hi)


def _states(n, seed):
    """States across the circle and beyond (angles in [-4 pi, 4 pi]), fast and slow rates,
    and the awkward values: exact multiples of pi, zeros, bounds."""
    rng = np.random.default_rng(seed)
    X = np.column_stack([rng.uniform(-4 * np.pi, 4 * np.pi, n), rng.normal(0, 5, n),
                         rng.normal(0, 40, n), rng.uniform(-4 * np.pi, 4 * np.pi, n),
                         rng.normal(0, 5, n), rng.normal(0, 40, n)])
    X[:8, 0] = [np.pi, -np.pi, 0.0, -0.0, 2 * np.pi, -3 * np.pi, 1e-300, np.nextafter(np.pi, 0)]
    return X


@pytest.mark.parametrize("layout", sorted(PRESETS))
def test_observe_is_the_numpy_measurement_model_to_the_last_bit(layout):
    md = LimbModel.preset(layout, upper_length=0.29)
    kind, seg, dist = md.sensor_table()
    X = _states(4000, 1)
    h, H = md.h(X), md.jacobian(X)
    hv, Hv = np.empty(h.shape[1]), np.empty((h.shape[1], 6))
    for t in range(len(X)):
        exact.observe(X[t], kind, seg, dist, md.upper_length, md.gravity, hv, Hv)
        assert np.array_equal(hv, h[t]), (layout, t)
        assert np.array_equal(Hv, H[t]), (layout, t)


def test_wrap_is_numpy_wrap_angle_to_the_last_bit():
    a = np.concatenate([_states(20000, 2)[:, 0], np.pi * np.arange(-9, 10), [3.0e5, -7.7e7]])
    out = np.empty_like(a)
    _wrap_all(a, out)
    ref = kin.wrap_angle(a)
    assert np.array_equal(out, ref)
    assert np.all((out > -np.pi) & (out <= np.pi))


def test_project_into_is_the_models_projection():
    md = LimbModel.preset("I2A")
    X = _states(5000, 3)
    X[10, 2] = np.nan
    got = X.copy()
    _project_all(got, md.lower_bound, md.upper_bound)
    np.testing.assert_array_equal(got, md.project(X))
