"""The fast path's own parts: vectorised elementary functions, the counter-based random
stream (numba vs NumPy, and its distribution), generated kernels, batches of wearers."""
import numpy as np
import pytest
from scipy import stats

from limbkin.batch import run_batch
from limbkin.errors import InputError
from limbkin.estimators import codegen, fastmath, filter, make_filter
from limbkin.estimators.random import CounterRNG, normals_numpy, seed_key
from limbkin.model import LimbModel
from limbkin.simulate import simulate


def test_elementary_functions_match_numpy_to_an_ulp():
    rng = np.random.default_rng(0)
    x = rng.uniform(-40, 40, 200_000)
    s, c = np.empty_like(x), np.empty_like(x)

    @fastmath.njit()
    def sc(x, s, c):
        for i in range(x.shape[0]):
            s[i], c[i] = fastmath.sincos(x[i])

    sc(x, s, c)
    np.testing.assert_allclose(s, np.sin(x), rtol=0, atol=4e-16 * 40)
    np.testing.assert_allclose(c, np.cos(x), rtol=0, atol=4e-16 * 40)
    y = np.exp(rng.uniform(-700, 700, 100_000))
    out = np.empty_like(y)
    fastmath.log_array(y, out, len(y))
    np.testing.assert_allclose(out, np.log(y), rtol=3e-16, atol=3e-16)
    v = np.concatenate([rng.uniform(-707, 0, 100_000), [-np.inf, -1000.0, 0.0]])
    out = np.empty_like(v)
    fastmath.exp_array(v, out, len(v))
    np.testing.assert_allclose(out, np.exp(v), rtol=5e-16, atol=0)
    assert out[-3] == 0.0 and out[-2] == 0.0 and out[-1] == 1.0


def test_random_stream_is_identical_in_numba_and_numpy():
    a, b = CounterRNG(42, "numba"), CounterRNG(42, "numpy")
    for n in (7, 3000):
        np.testing.assert_allclose(a.normals_soa(n), b.normals_soa(n), rtol=0, atol=1e-14)
        np.testing.assert_array_equal(a.random(5), b.random(5))
    assert a.pos == b.pos


def test_random_stream_positions_are_addressable_and_seeds_differ():
    key = seed_key(3)
    whole = normals_numpy(key, 0, 1000)
    np.testing.assert_array_equal(whole[400:600], normals_numpy(key, 400, 200))
    assert not np.allclose(normals_numpy(seed_key(4), 0, 1000), whole)


def test_normals_are_standard_normal_and_independent():
    z = CounterRNG(7).normals_soa(200_000).ravel()   # 1.2 million draws
    n = z.size
    assert abs(z.mean()) < 5 / np.sqrt(n)
    assert abs(z.var() - 1) < 5 * np.sqrt(2 / n)
    assert stats.kstest(z, "norm").pvalue > 1e-4
    # pairs of a Box-Muller draw, and neighbours in the stream, are uncorrelated
    assert abs(np.corrcoef(z[0::2], z[1::2])[0, 1]) < 5 / np.sqrt(n / 2)
    assert abs(np.corrcoef(z[1:-1:2], z[2::2])[0, 1]) < 5 / np.sqrt(n / 2)
    # tails: P(|z| > 3) = 0.0027
    p = np.mean(np.abs(z) > 3)
    assert abs(p - 0.0026998) < 5 * np.sqrt(0.0027 / n)
    u = CounterRNG(8).random(200_000)
    assert stats.kstest(u, "uniform").pvalue > 1e-4


def test_generated_kernels_are_cached_by_structure(tmp_path, monkeypatch):
    m = LimbModel.preset("IAG")
    src = codegen.kernel_source(m.structure)
    assert src == codegen.kernel_source(m.structure)
    assert "propagate_ekf" in src and "propagate_bootstrap" in src
    assert codegen.kernels_for(m.structure) is codegen.kernels_for(LimbModel.preset("IAG").structure)
    monkeypatch.setenv("LIMBKIN_CACHE_DIR", str(tmp_path))
    assert codegen.cache_dir() == tmp_path


def test_batch_equals_each_recording_alone():
    m = LimbModel.preset("I2A")
    recs = [simulate(m, 4.0, 50.0, seed=s) for s in (1, 2, 3)]
    jobs = [(m, r.time, r.Z) for r in recs]
    together = run_batch(jobs, "c-erpf", n_particles=400, seed=10, workers=2)
    for k, (r, res) in enumerate(zip(recs, together)):
        alone = filter(make_filter("c-erpf", m, n_particles=400, seed=10 + k), r.time, r.Z)
        np.testing.assert_array_equal(res.mean, alone.mean)
        np.testing.assert_array_equal(res.cov, alone.cov)
    ekf = run_batch(jobs[:2], "ekf", workers=2)
    np.testing.assert_array_equal(ekf[1].mean, filter(make_filter("ekf", m, seed=1), recs[1].time,
                                                      recs[1].Z).mean)
    assert together[0].mean.shape == (200, 6)


@pytest.mark.parametrize("n", [1, 63, 257, 600])
def test_particle_counts_that_are_not_block_multiples(n):
    m = LimbModel.preset("I2A")
    rec = simulate(m, 1.0, 50.0, seed=1)
    if n < 2:
        with pytest.raises(InputError, match="at least 2"):
            make_filter("c-erpf", m, n_particles=n)
        return
    a = filter(make_filter("c-erpf", m, n_particles=n, seed=2, backend="numpy"), rec.time[:6], rec.Z[:6])
    b = filter(make_filter("c-erpf", m, n_particles=n, seed=2), rec.time[:6], rec.Z[:6])
    np.testing.assert_allclose(b.mean, a.mean, rtol=1e-9, atol=1e-9)


def test_operator_count_of_straight_line_code():
    from limbkin.estimators.codegen import count_operators

    assert count_operators(["x = a * b + c"]) == 2
    assert count_operators(["y = -1.0 * (a - b) / 2e-3"]) == 3      # unary minus, exponent: no
    assert count_operators(["z = a if b > 0 else c", "w = f(a, -b)"]) == 1
    assert count_operators(["return s * t, u | v", "# a * b", "def f(a, b):"]) == 2


def test_loop_arithmetic_counts_what_one_more_gyroscope_adds():
    """A gyroscope on the upper arm adds, per particle: e = w (z - p1) (2), the c11 term
    w H H and its sum (3), the b1 term H e and its sum (2), r = z - x1 (1), the
    log-likelihood term w r r and its sum (3): 11 operations, no call."""
    from limbkin.estimators.codegen import loop_arithmetic

    base = LimbModel.preset("I2A").structure
    a, b = loop_arithmetic(base), loop_arithmetic(tuple(base) + ((1, 1),))
    assert b["ops"] - a["ops"] == 11
    assert (a["sincos"], a["wrap"], a["sqrt"]) == (b["sincos"], b["wrap"], b["sqrt"]) == (4, 6, 6)
