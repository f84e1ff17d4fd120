"""The window features of `limbkin features` (limbkin.summary.features) against the same
features computed directly on the true trajectory, a pure sinusoid's spectrum, the window
plan, unconfident windows kept as NaN rows, and the uncertainty's size and coverage.

Estimates here are truth + AR(1) errors of a stated sigma (the error model the draws
assume, helpers.batch_output.noisy), so the distance of each feature from the truth's is
bounded by that sigma: for a mean statistically (its AR(1) variance), for every feature
that is 1-Lipschitz in the sup norm (order statistics, extremes, norms) by the largest
error of the window itself.
"""
import numpy as np
import pandas as pd
import pytest
from scipy.signal import welch
from scipy.stats import t as t_dist

from limbkin.health.monitor import FLAG_BITS
from limbkin.model import LimbModel
from limbkin.simulate import protocol_states, simulate
from limbkin.summary.daily import corrected
from limbkin.summary.features import (BANDS, FEATURES, FeatureSettings, columns, corrected_many,
                                      day_features, features, plan_windows)
from limbkin.summary.metrics import DEG, SummarySettings, movements

from helpers.batch_output import RATE, STATES, noisy, write_day

SIGMA = [0.002, 0.002, 0.02, 0.002, 0.002, 0.02]      # rad, rad/s, rad/s^2
JOINT = {"shoulder": (0, 1, 2), "elbow": (3, 4, 5)}   # columns of phi, omega, alpha


def cols_of(t, X, S, flags=None):
    """read_day's arrays (and the accelerations) of an estimate X (n, 6) with sd S."""
    c = {"time": np.asarray(t, float), "utc": np.round(np.asarray(t) * 1e9).astype(np.int64),
         "flags": np.zeros(len(t), np.int64) if flags is None else np.asarray(flags, np.int64)}
    for j, k in enumerate(STATES):
        c[k], c[f"{k}_sd"] = X[:, j], S[:, j]
    return c


def settings(draws=0, **kw):
    return FeatureSettings(summary=SummarySettings(draws=draws, corr_time_s=kw.pop("corr_time_s", 1.0)),
                           **kw)


@pytest.fixture(scope="module")
def reaching(tmp_path_factory):
    """60 s of simulated reaching (I2A), its estimate (truth + AR(1) errors of SIGMA) written
    as a batch folder, and the feature table read back from it."""
    rec = simulate(LimbModel.preset("I2A"), 60, RATE, 7, motion="reaching")
    X = rec.truth
    E, S = noisy(X, SIGMA, np.random.default_rng(8))
    out = tmp_path_factory.mktemp("reach") / "out"
    write_day(out, "ann", "2024-03-01", rec.time, E, S)
    table = features(out, settings(draws=0))
    return rec.time, X, E, table


def ar1_mean_sd(sigma, n, dt=1 / RATE, tau=1.0):
    """sd of the mean of n samples of a stationary AR(1) of sd sigma, rho = exp(-dt/tau)."""
    rho = np.exp(-dt / tau)
    lag = np.arange(-(n - 1), n)
    return sigma * np.sqrt(np.sum((n - np.abs(lag)) * rho ** np.abs(lag))) / n


def test_each_feature_is_the_truths_within_its_sigma(reaching):
    t, X, E, table = reaching
    assert len(table) == 12 and table["valid"].all() and not table["partial"].any()
    assert (table["n_samples"] == 250).all() and (table["n_confident"] == 250).all()
    assert list(table.columns) == columns({})
    v_true = np.hypot(X[:, 1], X[:, 4])
    brk = np.r_[True, np.zeros(len(t) - 1, bool)]
    # dt as the summaries take it, the median step (0.019999999999999574 s here: a pause of
    # exactly 25 samples is then shorter than the 0.5-s hold and filled)
    ms, me = movements(v_true, brk, float(np.median(np.diff(t))), 0.3, 0.5, 0.3)
    moving = np.zeros(len(t), bool)
    for a, b in zip(ms, me):
        moving[a:b] = True
    # the truth itself through the same code: the direct computation to rounding
    on_truth = pd.DataFrame(day_features(cols_of(t, X, np.full_like(X, 1e-9)), settings(), None))
    for joint, (p, o, a) in JOINT.items():
        x = X[:, p].reshape(12, 250) / DEG
        assert np.allclose(on_truth[f"{joint}_mean_deg"], x.mean(axis=1), rtol=0, atol=1e-9)
        assert np.allclose(on_truth[f"{joint}_p05_deg"], np.percentile(x, 5, axis=1), rtol=0, atol=1e-9)
        assert np.allclose(on_truth[f"{joint}_sd_deg"], x.std(axis=1), rtol=0, atol=1e-9)
    dom_equal = []
    for k, row in table.iterrows():
        sl = slice(250 * k, 250 * (k + 1))
        err = np.abs(E[sl] - X[sl]) / DEG          # deg, per state
        assert row["t_start"] == pytest.approx(5.0 * k) and row["t_end"] == pytest.approx(5.0 * k + 5)
        for joint, (p, o, a) in JOINT.items():
            x, w, acc = X[sl, p] / DEG, X[sl, o] / DEG, X[sl, a] / DEG
            m = err[:, p].max()
            # the mean: statistically, 4 sd of an AR(1) window mean
            assert abs(row[f"{joint}_mean_deg"] - x.mean()) <= 4 * ar1_mean_sd(SIGMA[p] / DEG, 250)
            # 1-Lipschitz in the sup norm: within the window's largest error
            direct = {"sd_deg": x.std(), "min_deg": x.min(), "max_deg": x.max(),
                      "p05_deg": np.percentile(x, 5), "p50_deg": np.percentile(x, 50),
                      "p95_deg": np.percentile(x, 95)}
            for name, value in direct.items():
                assert abs(row[f"{joint}_{name}"] - value) <= m + 1e-9, (k, joint, name)
            assert abs(row[f"{joint}_range_deg"] - np.ptp(x)) <= 2 * m + 1e-9
            mw = err[:, o].max()
            assert abs(row[f"{joint}_omega_absmean_deg_s"] - np.abs(w).mean()) <= mw + 1e-9
            assert abs(row[f"{joint}_omega_rms_deg_s"] - np.sqrt(np.mean(w * w))) <= mw + 1e-9
            assert abs(row[f"{joint}_omega_peak_deg_s"] - np.abs(w).max()) <= mw + 1e-9
            ma = err[:, a].max()
            assert abs(row[f"{joint}_alpha_rms_deg_s2"] - np.sqrt(np.mean(acc * acc))) <= ma + 1e-9
            # the band powers' square roots are seminorms of the window: within its largest error
            f, psd = welch(x, fs=RATE, window="hann", nperseg=250, noverlap=125, detrend="constant")
            for lo, hi in BANDS:
                name = f"{joint}_power_{lo:g}_{hi:g}hz_deg2".replace(".", "p")
                band = psd[(f >= lo) & (f < hi)].sum() * (f[1] - f[0])
                assert abs(np.sqrt(row[name]) - np.sqrt(band)) <= 1.5 * m, (k, name)
            dom_equal.append(abs(row[f"{joint}_dom_freq_hz"] - f[1 + np.argmax(psd[1:])]) < 1e-6)
        x1, x2 = X[sl, 0], X[sl, 3]
        m1, m2 = err[:, 0].max() * DEG, err[:, 3].max() * DEG
        u1, u2 = 2 * m1 / x1.std(), 2 * m2 / x2.std()
        tol = u1 + u2 + u1 * u2
        if tol < 0.3:
            assert abs(row["shoulder_elbow_corr"] - np.corrcoef(x1, x2)[0, 1]) <= tol, k
        v = v_true[sl] / DEG
        mv = np.sqrt(2) * max(err[:, 1].max(), err[:, 4].max())       # deg/s
        assert abs(row["speed_mean_deg_s"] - v.mean()) <= mv
        # moving is a threshold on v: a sample may flip where v is within the error of
        # 0.3 rad/s, and a pause of about the 0.5-s hold length be filled or not
        near = np.count_nonzero(np.abs(v_true[sl] - 0.3) <= mv * DEG)
        assert abs(row["move_fraction"] - moving[sl].mean()) <= (near + 2 * 0.5 * RATE) / 250, k
        assert on_truth.loc[k, "move_fraction"] == moving[sl].mean()
        assert row["flagged_fraction"] == 0.0
    assert np.mean(dom_equal) >= 0.9


@pytest.mark.parametrize("f1, f2", [(0.2, 1.3), (1.3, 5.1), (5.1, 0.7)])
def test_a_sinusoids_dominant_frequency_and_band(f1, f2):
    t = np.arange(int(60 * RATE)) / RATE
    A1, A2 = 20 * DEG, 10 * DEG
    X = np.zeros((len(t), 6))
    X[:, 0] = 40 * DEG + A1 * np.sin(2 * np.pi * f1 * t)
    X[:, 1] = A1 * 2 * np.pi * f1 * np.cos(2 * np.pi * f1 * t)
    X[:, 3] = 60 * DEG + A2 * np.sin(2 * np.pi * f2 * t + 0.3)
    X[:, 4] = A2 * 2 * np.pi * f2 * np.cos(2 * np.pi * f2 * t + 0.3)
    out = day_features(cols_of(t, X, np.full_like(X, 1e-4)), settings(), None)
    resolution = RATE / 250                                    # one 5-s Welch segment
    for joint, f0, amp in (("shoulder", f1, 20.0), ("elbow", f2, 10.0)):
        dom = out[f"{joint}_dom_freq_hz"]
        assert np.all(np.abs(dom - f0) <= resolution / 2 + 1e-9), (joint, dom)
        powers = np.stack([out[f"{joint}_power_{lo:g}_{hi:g}hz_deg2".replace(".", "p")]
                           for lo, hi in BANDS])
        band = next(i for i, (lo, hi) in enumerate(BANDS) if lo <= f0 < hi)
        assert np.all(powers[band] >= 0.9 * powers.sum(axis=0)), (joint, powers)
        if f0 >= 1:                                            # many cycles per window
            assert np.allclose(powers.sum(axis=0), amp ** 2 / 2, rtol=0.1)


@pytest.mark.parametrize("t0, make", [(0.0, lambda n: np.arange(n) / RATE),
                                      (12345.6, lambda n: 12345.6 + np.arange(n) / RATE)])
def test_a_bin_on_a_band_edge_belongs_to_the_upper_band(t0, make):
    """3 Hz is a bin of the 5-s segment: its peak goes to 3-8 Hz, the Hann side lobes one
    to each band (power 1 + 1/4 against 1/4 of the 1.5 in all), whatever the rounding of dt."""
    t = make(int(30 * RATE))
    X = np.zeros((len(t), 6))
    X[:, 0] = 0.3 * np.sin(2 * np.pi * 3.0 * (t - t0))
    out = day_features(cols_of(t, X, np.full_like(X, 1e-4)), settings(), None)
    assert np.allclose(out["shoulder_dom_freq_hz"], 3.0)
    ratio = out["shoulder_power_3_8hz_deg2"] / out["shoulder_power_0p5_3hz_deg2"]
    assert np.allclose(ratio, 5.0, rtol=0.05), ratio


def test_plan_windows_counts_full_and_one_partial_window():
    starts, partial = plan_windows(30.0, 5.0, 5.0)
    assert np.allclose(starts, np.arange(6) * 5.0) and not partial.any()
    starts, partial = plan_windows(32.0, 5.0, 5.0)
    assert np.allclose(starts, np.arange(7) * 5.0) and partial.tolist() == [False] * 6 + [True]
    starts, partial = plan_windows(32.0, 5.0, 2.5)            # overlap: full up to 25-30 s
    assert np.allclose(starts, np.arange(12) * 2.5) and partial.tolist() == [False] * 11 + [True]
    starts, partial = plan_windows(33.0, 2.0, 5.0)            # gaps between windows: none partial
    assert np.allclose(starts, np.arange(7) * 5.0) and not partial.any()
    starts, partial = plan_windows(3.0, 5.0, 5.0)             # shorter than one window
    assert starts.tolist() == [0.0] and partial.tolist() == [True]


@pytest.mark.parametrize("window, step, expect", [(5.0, 5.0, 7), (5.0, 2.5, 12), (4.0, 1.0, 29),
                                                  (2.0, 5.0, 7)])
def test_window_rows_and_their_samples_exactly(window, step, expect):
    t = np.arange(int(32 * RATE)) / RATE
    X = np.zeros((len(t), 6))
    X[:, 0] = 0.5 + 0.1 * np.sin(t)
    out = day_features(cols_of(t, X, np.full_like(X, 0.01)),
                       settings(window_s=window, step_s=step), None)
    assert len(out["window"]) == expect
    start = np.asarray(out["t_start"])
    brute = np.array([np.count_nonzero((t >= s - 1e-9) & (t < s + window - 1e-9)) for s in start])
    assert np.array_equal(out["n_samples"], brute)
    assert np.allclose(out["t_end"] - start, window) and np.allclose(np.diff(start), step)
    assert np.all((start + window <= 32.0 + 1e-9) | out["partial"])
    assert out["partial"].sum() == (1 if (32.0 - window) % step > 1e-9 and window >= step else 0)
    # valid from half the window's nominal samples on, a partial window too
    assert np.array_equal(out["valid"], brute >= np.ceil(0.5 * window * RATE))


def test_jittered_unix_time_stamps_give_whole_windows():
    """Time stamps in UNIX seconds with +-2 ms of clock jitter: each window still holds its
    250 samples (a sample goes to the window its time, within dt/2, falls in)."""
    t = 1.7e9 + 0.013 + np.arange(int(60 * RATE)) / RATE
    t += np.random.default_rng(4).uniform(-0.002, 0.002, len(t))
    X = np.zeros((len(t), 6))
    out = day_features(cols_of(t, X, np.full_like(X, 0.01)), settings(), None)
    assert len(out["window"]) == 12 and (out["n_samples"] == 250).all() and not out["partial"].any()


def test_flagged_missing_and_empty_windows_are_kept_as_nan_rows():
    t = np.arange(int(40 * RATE)) / RATE
    rng = np.random.default_rng(3)
    _, X = protocol_states(40.0, RATE, rng, "reaching")
    S = np.full_like(X, 0.01)
    flags = np.zeros(len(t), np.int64)
    flags[250:500] = FLAG_BITS["diverged"]                       # window 1: all flagged
    X[500:750, 0] = np.nan                                       # window 2: no value
    S[750:1000, 3] = 0.5                                         # window 3: sd above 0.25 rad
    flags[1100:1150] = FLAG_BITS["jump"]                         # window 4: 20 % flagged, valid
    flags[1250:1500] = FLAG_BITS["floored"] | FLAG_BITS["missing"]   # window 5: benign
    keep = np.ones(len(t), bool)
    keep[1500:1750] = False                                      # window 6: a gap, no sample
    c = cols_of(t[keep], X[keep], S[keep], flags[keep])
    out = day_features(c, settings(draws=4), np.random.default_rng(0))
    frame = pd.DataFrame(out)
    assert len(frame) == 8 and frame["window"].tolist() == list(range(8))
    assert frame["valid"].tolist() == [True, False, False, False, True, True, False, True]
    assert frame["n_confident"].tolist() == [250, 0, 0, 0, 200, 250, 0, 250]
    assert frame["n_samples"].tolist() == [250] * 6 + [0, 250]
    assert frame.loc[1, "flagged_fraction"] == 1.0 and frame.loc[4, "flagged_fraction"] == 0.2
    assert frame.loc[5, "flagged_fraction"] == 0.0 and np.isnan(frame.loc[6, "flagged_fraction"])
    feats = [k for k in FEATURES] + [f"{k}_sd" for k in FEATURES]
    assert frame.loc[[1, 2, 3, 6], feats].isna().all().all()
    # the valid windows have every feature, the one with a flagged stretch (its spectrum
    # from the confident samples interpolated across the stretch) too, near the truth's
    assert frame.loc[[0, 4, 5, 7], feats].notna().all().all()
    truth = day_features(cols_of(t, X, np.full_like(X, 1e-6)), settings(), None)
    for k in ("shoulder_dom_freq_hz", "shoulder_power_0_0p5hz_deg2", "elbow_power_0_0p5hz_deg2"):
        assert frame.loc[4, k] == pytest.approx(truth[k][4], rel=0.3), k


def test_corrected_many_is_the_summaries_rule():
    rng = np.random.default_rng(1)
    value = rng.standard_normal(6)
    draws = rng.standard_normal((5, 6)) + 0.3
    draws[0, 2] = np.nan
    draws[:4, 4] = np.nan                                    # one finite draw: no sd
    v, sd = corrected_many(value, draws)
    for k in range(6):
        v_k, sd_k = corrected(value[k], draws[:, k])
        assert v[k] == v_k and (sd[k] == pytest.approx(sd_k) or np.isnan(sd[k]) and np.isnan(sd_k))


def test_same_seed_same_features_another_seed_other_sds():
    t, X = protocol_states(30.0, RATE, np.random.default_rng(2), "reaching")
    E, S = noisy(X, [0.05, 0.05, 0.5, 0.05, 0.05, 0.5], np.random.default_rng(3))
    c = cols_of(t, E, S)
    a = pd.DataFrame(day_features(c, settings(draws=4), np.random.default_rng(5)))
    b = pd.DataFrame(day_features(c, settings(draws=4), np.random.default_rng(5)))
    d = pd.DataFrame(day_features(c, settings(draws=4), np.random.default_rng(6)))
    pd.testing.assert_frame_equal(a, b)
    assert a["shoulder_mean_deg"].equals(d["shoulder_mean_deg"])
    assert not np.allclose(a["shoulder_mean_deg_sd"], d["shoulder_mean_deg_sd"])


# -- the uncertainty ------------------------------------------------------------------------

SD = np.array([0.05, 0.05, 0.5, 0.05, 0.05, 0.5])
DRAWS = 16
#: the features whose coverage is tested two-sided (the brief's angle means and percentiles
#: and mean |omega|, and the other features whose noise shift the draws reproduce)
COVERED = [f"{j}_{k}" for j in ("shoulder", "elbow")
           for k in ("mean_deg", "p05_deg", "p50_deg", "p95_deg", "sd_deg",
                     "omega_absmean_deg_s", "omega_rms_deg_s", "alpha_rms_deg_s2",
                     "power_0_0p5hz_deg2", "power_0p5_3hz_deg2")] + ["shoulder_elbow_corr"]


def errors_and_sds(scale=1.0, minutes=20.0, corr_time_s=1.0, seed=1):
    """(feature(estimate) - feature(truth), sd) per feature over the windows of ``minutes``
    of reaching, errors AR(1) of sd SD x ``scale`` with a 1-s correlation time."""
    t, X = protocol_states(60.0 * minutes, RATE, np.random.default_rng(seed), "reaching")
    rng = np.random.default_rng(100 + seed)
    E, S = noisy(X, SD * scale, rng)
    truth = day_features(cols_of(t, X, np.full_like(S, 1e-9)), settings(), None)
    est = day_features(cols_of(t, E, S), settings(DRAWS, corr_time_s=corr_time_s), rng)
    return {k: (est[k] - truth[k], est[f"{k}_sd"]) for k in FEATURES}


@pytest.fixture(scope="module")
def coverage():
    return errors_and_sds()


@pytest.mark.parametrize("feature", COVERED)
def test_the_sd_covers_the_truth_at_the_nominal_rate(coverage, feature):
    """|feature(estimate) - feature(truth)| <= 2 sd in P(|t_15| <= 2) = 0.936 of the 240
    windows (the sd from 16 draws), within 3 binomial sd."""
    d, sd = coverage[feature]
    assert np.isfinite(d).all() and (sd > 0).all()
    rate = float(np.mean(np.abs(d) <= 2 * sd))
    nominal = 2 * t_dist.cdf(2.0, DRAWS - 1) - 1
    tol = 3 * np.sqrt(nominal * (1 - nominal) / len(d))
    assert nominal - tol <= rate <= nominal + tol, \
        f"{feature}: covered {rate:.3f}, nominal {nominal:.3f}"


def test_independent_draws_would_not_cover_the_angle_means():
    """The check has power: errors drawn independently per sample average away within a
    window, and the means' sd falls far below their real error."""
    got = errors_and_sds(minutes=5.0, corr_time_s=0.0)
    for k in ("shoulder_mean_deg", "elbow_mean_deg"):
        d, sd = got[k]
        assert np.mean(np.abs(d) <= 2 * sd) < 0.4, k


def test_the_sd_shrinks_with_sigma():
    a = errors_and_sds(scale=1.0, minutes=2.0)
    b = errors_and_sds(scale=0.5, minutes=2.0)
    for k in ("shoulder_mean_deg", "elbow_mean_deg", "shoulder_p05_deg", "shoulder_p50_deg",
              "elbow_p95_deg", "shoulder_omega_absmean_deg_s", "elbow_omega_absmean_deg_s"):
        ratio = np.median(b[k][1]) / np.median(a[k][1])
        assert 0.4 <= ratio <= 0.6, (k, ratio)
