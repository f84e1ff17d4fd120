"""Sample-and-hold detection and resampling onto a uniform grid (synthetic files only)."""
import numpy as np
import pytest

from limbkin.errors import InputError
from limbkin.io.resample import to_uniform, uniform_grid, update_instants


def held(rng, t_fast, t_true, signal):
    """Sample-and-hold export: at each fast row, the last true sample (values of signal)."""
    k = np.searchsorted(t_true, t_fast, side="right") - 1
    return signal[np.clip(k, 0, None)]


def test_update_instants_find_the_real_samples():
    rng = np.random.default_rng(0)
    t_true = np.cumsum(rng.uniform(0.018, 0.025, 200))          # ~45 Hz sensor
    t_fast = np.cumsum(rng.uniform(0.0055, 0.0065, 800))        # ~166 Hz logging clock
    sig = np.column_stack([np.sin(t_true * 3), np.cos(t_true * 2), rng.normal(size=200)])
    V = held(rng, t_fast, t_true, sig)
    idx = update_instants(V)
    # each detected instant is the first fast row after a true sample time
    first_rows = np.unique(np.searchsorted(t_fast, t_true[t_true <= t_fast[-1]], side="left"))
    first_rows = first_rows[first_rows < len(t_fast)]
    assert set(idx[1:]) <= set(first_rows)
    assert len(idx) >= len(first_rows) - 1
    # a value repeated on one axis only does not hide a sample
    V2 = V.copy()
    k = idx[5]
    V2[k, 0] = V2[k - 1, 0]
    assert k in update_instants(V2)


def test_invalid_rows_are_never_samples():
    V = np.array([[1.0, 2], [1, 2], [np.nan, 2], [3, 4], [3, 4], [0, 0]])
    assert list(update_instants(V)) == [0, 3, 5]


def test_to_uniform_interpolates_and_flags_gaps():
    t = np.arange(0, 2, 0.02)
    v = np.sin(2 * np.pi * t) + 0.3 * t   # no two consecutive samples equal
    v[40:60] = np.nan            # 0.4 s of invalid rows
    grid = uniform_grid(0.0, 2.0, 50.0)
    out, rep = to_uniform(t, v, grid, max_gap=0.05)
    ok = np.isfinite(out)
    np.testing.assert_allclose(out[ok], np.sin(2 * np.pi * grid[ok]) + 0.3 * grid[ok], atol=0.02)
    assert not ok[45:55].any() and ok[:39].all()
    assert not ok[-1]                       # 2.0 s is after the last sample
    assert rep.invalid_rows == 20 and rep.samples == 80
    assert rep.grid_missing == int((~ok).sum())
    assert rep.median_interval_s == pytest.approx(0.02)
    assert "marked missing" in rep.summary("acc")


def test_bad_time_is_an_input_error():
    with pytest.raises(InputError, match="increase strictly"):
        to_uniform([0, 0.1, 0.1], [1, 2, 3], [0.0], 0.1)


def test_without_holds_every_valid_row_is_a_sample():
    t = np.arange(10) * 0.1
    v = np.array([1.0, 1.0, 1.0, 2.0, 2.0, np.nan, 3.0, 3.0, 3.0, 4.0])   # repeats are real here
    grid = np.arange(0, 0.95, 0.05)
    out, rep = to_uniform(t, v, grid, max_gap=0.15, holds=False)
    assert rep.samples == 9
    assert out[2] == 1.0                 # t = 0.1: a real sample, not a held one
    assert np.isnan(out[9:12]).sum() >= 1 and np.isfinite(out[:9]).all()
