"""Long recordings estimated in windows (limbkin.estimators.windowed).

The stitching is checked against an independent reconstruction: each core window's rows
must equal a plain estimate on that window plus its overlap, with the window's own seed,
and every sample must appear exactly once.
"""
import numpy as np
import pytest

from limbkin.cli.main import main
from limbkin.errors import InputError
from limbkin.estimators import estimate
from limbkin.estimators.windowed import window_slices
from limbkin.model import LimbModel, with_regimes
from limbkin.model.regimes import HUMAN
from limbkin.simulate import simulate

MODEL = with_regimes(LimbModel.preset("I2A"), HUMAN)


@pytest.fixture(scope="module")
def rec():
    return simulate(LimbModel.preset("I2A"), 12.0, 50.0, seed=5, motion="reaching")


@pytest.mark.parametrize("method", ["rbpf", "rbpf-smoother"])
def test_windows_are_stitched_from_independent_runs(rec, method):
    kw = dict(n_particles=32)
    res = estimate(method, MODEL, rec.time, rec.Z, seed=7, x0=rec.truth[0], window_s=4.0,
                   overlap_s=1.0, **kw)
    assert len(res.time) == len(rec.time) and np.array_equal(res.time, rec.time)
    rel = rec.time - rec.time[0]
    for k in range(3):                                   # cores [0, 4), [4, 8), [8, 12]
        core = (rel >= 4.0 * k) & (rel < 4.0 * (k + 1)) if k < 2 else rel >= 8.0
        run = (rel >= rel[core][0] - 1.0 - 1e-9) & (rel <= rel[core][-1] + 1.0 + 1e-9)
        alone = estimate(method, MODEL, rec.time[run], rec.Z[run], seed=7 + k,
                         x0=rec.truth[0] if k == 0 else None, **kw)
        pos = core[run]
        np.testing.assert_array_equal(res.mean[core], alone.mean[pos])
        np.testing.assert_array_equal(res.cov[core], alone.cov[pos])
        np.testing.assert_array_equal(res.regime_probs[core], alone.regime_probs[pos])


def test_a_recording_within_one_window_is_estimated_whole(rec):
    a = estimate("rbpf", MODEL, rec.time, rec.Z, n_particles=32, seed=1, window_s=60.0)
    b = estimate("rbpf", MODEL, rec.time, rec.Z, n_particles=32, seed=1)
    np.testing.assert_array_equal(a.mean, b.mean)
    np.testing.assert_array_equal(a.loglik_increments, b.loglik_increments)


def test_window_slices_cover_every_sample_once_and_reject_bad_sizes():
    t = np.concatenate([np.arange(0, 3, 0.02), np.arange(5, 9, 0.02)])   # a gap of 2 s
    sl = window_slices(t, 2.0, 0.5)
    kept = np.concatenate([np.arange(len(t))[k] for _, k in sl])
    np.testing.assert_array_equal(kept, np.arange(len(t)))
    for run, k in sl:
        assert run.start <= k.start and run.stop >= k.stop
    with pytest.raises(InputError, match="window"):
        window_slices(t, 0.0, 1.0)
    with pytest.raises(InputError, match="overlap"):
        window_slices(t, 2.0, -1.0)


def test_cli_window_option(tmp_path):
    rec, est = tmp_path / "rec.csv", tmp_path / "est.csv"
    assert main(["simulate", "--duration", "6", "--seed", "3", "-o", str(rec)]) == 0
    assert main(["estimate", str(rec), "--method", "rbpf", "--transition", "human",
                 "--particles", "32", "--window", "2", "-o", str(est)]) == 0
    assert len(est.read_text().splitlines()) == 1 + 300
    with pytest.raises(SystemExit) as e:
        main(["estimate", str(rec), "--window", "-1", "-o", str(est)])
    assert e.value.code == 2
