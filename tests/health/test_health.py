"""limbkin.health: the input screening, restarts at gaps, the jump limit, the sigma floor
and the NIS check, each against a construction whose answer is known."""
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from scipy.stats import chi2

from limbkin.api import Recording, estimate
from limbkin.estimators import estimate as run_method
from limbkin.estimators.results import FilterResult
from limbkin.health import (FLAG_BITS, SEGMENT_SEED_STRIDE, HealthSettings, ScreenSettings,
                            StreamScreen, assess, floor_cov, limit_jumps, screen)
from limbkin.health.monitor import step_limits, step_nis
from limbkin.model import LimbModel
from limbkin.model import kinematics as kin
from limbkin.simulate import simulate

I2A = LimbModel.preset("I2A")
G = 9.80665


def _recording(seconds=10.0, seed=3):
    r = simulate(I2A, seconds, 50.0, seed, motion="reaching")
    return r.time, r.Z.copy(), r.truth


# ---- screening ---------------------------------------------------------------------
def test_saturated_and_impossible_readings_are_flagged_and_not_used():
    t, Z, _ = _recording()
    Z[10, 0] = 8 * G               # at the range: clipped
    Z[20, 1] = -7.99 * G           # within the margin of the range: clipped
    Z[30, 2] = 1e308               # impossible
    Z[40, 3] = -13 * G             # beyond 1.5 x the range: impossible
    Z[50, 0] = 7.5 * G             # a large but possible reading: used
    s = screen(I2A, t, Z)
    assert s.saturated[[10, 20]].tolist() == [1, 1] and s.saturated.sum() == 2
    assert s.rejected[[30, 40]].tolist() == [1, 1] and s.rejected.sum() == 2
    assert np.isnan(s.Z[[10, 20, 30, 40], [0, 1, 2, 3]]).all()
    assert s.Z[50, 0] == Z[50, 0]
    assert np.isnan(s.Z).sum() == 4          # nothing else dropped


def test_a_frozen_channel_is_rejected_once_it_has_been_frozen_for_stuck_s():
    t, Z, _ = _recording()
    Z[100:300, 2] = Z[100, 2]
    s = screen(I2A, t, Z, ScreenSettings(stuck_s=1.0))
    bad = np.flatnonzero(s.rejected)
    # the run starts at 100; it is flagged from the first sample 1 s (50 samples) later
    assert bad[0] == 150 and bad[-1] == 299 and len(bad) == 150
    assert np.isnan(s.Z[150:300, 2]).all() and np.isfinite(s.Z[100:150, 2]).all()


def test_a_still_recording_is_not_called_stuck():
    """Every channel frozen at once (a quantised sensor at rest): nothing else changed, so
    no channel is a dead one."""
    t = np.arange(200) / 50.0
    Z = np.tile([1.0, 9.0, 1.5, 9.5], (200, 1))
    assert screen(I2A, t, Z).rejected.sum() == 0


@pytest.mark.parametrize("cuts", [[1], [7, 13, 400], list(range(1, 500, 37))])
def test_streamed_screening_equals_the_whole_recording(cuts):
    t, Z, _ = _recording()
    Z[100:200, 1] = Z[100, 1]
    Z[60, 0] = 9 * G
    t = t.copy()
    t[300:] += 10.0
    whole = screen(I2A, t, Z)
    st = StreamScreen(I2A)
    edges = [0] + cuts + [len(t)]
    parts = [st.push(t[a:b], Z[a:b]) for a, b in zip(edges[:-1], edges[1:]) if b > a]
    for name in ("saturated", "rejected", "restart"):
        np.testing.assert_array_equal(np.concatenate([getattr(p, name) for p in parts]),
                                      getattr(whole, name))
    np.testing.assert_array_equal(np.concatenate([p.Z for p in parts]), whole.Z)


def test_a_time_gap_restarts_from_the_prior_instead_of_coasting():
    t, Z, _ = _recording(12.0)
    t = t.copy()
    t[300:] += 1000.0
    res = estimate(Recording(t, Z, I2A), "online", method="c-ekf")
    assert np.flatnonzero(res.health.restart).tolist() == [300]
    assert res.health.flags[300] & FLAG_BITS["restart"]
    # the second segment is exactly a fresh run on its own samples (its own seed)
    fresh = run_method("c-ekf", I2A, t[300:], Z[300:], seed=SEGMENT_SEED_STRIDE)
    limited, _, _ = limit_jumps(I2A, t[300:], fresh.mean, fresh.cov, np.zeros(len(t) - 300, bool))
    np.testing.assert_array_equal(res.mean[300:], limited)
    assert np.all(np.isfinite(res.loglik_increments))


def test_short_gaps_are_bridged_not_restarted():
    t, Z, _ = _recording()
    t = t.copy()
    t[200:] += 2.0                  # 2 s: below max_gap_s (3 s)
    res = estimate(Recording(t, Z, I2A), "online", method="c-ekf")
    assert not res.health.restart.any()


# ---- jump limit and floor ----------------------------------------------------------
def test_an_answer_never_moves_further_than_the_bounds_allow_and_its_band_keeps_it():
    T = 60
    t = np.arange(T) * 0.02
    mean = np.zeros((T, 6))
    mean[:, 0] = 0.5
    mean[30:, 0] = 2.5              # the method's answer jumps by 2 rad
    mean[:, 3] = np.where(np.arange(T) < 20, 3.1, -3.1)   # across pi: a 0.08 rad step
    cov = np.tile(np.diag([1e-4, 1e-2, 1.0, 1e-4, 1e-2, 1.0]), (T, 1, 1))
    out, c, jumped = limit_jumps(I2A, t, mean, cov, np.zeros(T, bool))
    om, al = step_limits(I2A)[:2]
    step = om * 0.02 + 0.5 * al * 0.02**2
    d = np.abs(kin.wrap_angle(np.diff(out[:, 0])))
    assert d.max() <= step + 1e-12
    assert jumped[30] and jumped.sum() == int(np.floor(2.0 / step))   # catches up at the limit
    assert np.allclose(out[-1, 0], 2.5)
    raw_gap = np.abs(out[:, 0] - mean[:, 0])
    assert np.all(raw_gap <= np.sqrt(c[:, 0, 0]) + 1e-12)           # the band holds the answer
    np.testing.assert_array_equal(out[:, 3], mean[:, 3])             # the wrap is no jump
    # a restart is not limited
    r = np.zeros(T, bool)
    r[30] = True
    out2, _, j2 = limit_jumps(I2A, t, mean, cov, r)
    assert out2[30, 0] == 2.5 and not j2.any()


def test_the_floor_lifts_only_collapsed_variances_and_keeps_correlations():
    f = HealthSettings().floor_var
    good = np.diag([4e-4, 1e-2, 1.0, 9e-4, 1e-2, 1.0])
    good[0, 3] = good[3, 0] = 0.5 * np.sqrt(4e-4 * 9e-4)
    bad = np.zeros((6, 6))
    half = good.copy()
    half[0, 0], half[0, 3], half[3, 0] = 1e-12, 1e-9, 1e-9
    cov, floored = floor_cov(np.stack([good, bad, half]), f)
    assert floored.tolist() == [False, True, True]
    np.testing.assert_array_equal(cov[0], good)
    np.testing.assert_array_equal(np.diagonal(cov[1]), f)
    assert cov[2, 0, 0] == f[0] and cov[2, 3, 3] == half[3, 3]
    corr = lambda c: c[0, 3] / np.sqrt(c[0, 0] * c[3, 3])  # noqa: E731
    assert np.isclose(corr(cov[2]), corr(half))
    assert np.all(np.linalg.eigvalsh(cov) > 0)


# ---- NIS ------------------------------------------------------------------------------
def _consistent_answers(scale, T=4000, seed=0):
    """Answers whose errors are exactly N(0, P), one step of the transition (Q) and fresh
    sensor noise (R) to the next observation: NIS is chi-square with m degrees of freedom
    (to first order in P, Q: both small here)."""
    rng = np.random.default_rng(seed)
    m = I2A
    dt = 0.02
    P = np.diag([1e-4, 4e-4, 0.04, 1e-4, 4e-4, 0.04])
    t = np.arange(T) * dt
    truth = np.zeros((T, 6))
    truth[:, 0] = 1.0 + 0.3 * np.sin(0.5 * t)
    truth[:, 3] = 1.2 + 0.3 * np.cos(0.4 * t)
    mean = truth + rng.multivariate_normal(np.zeros(6), P, T)
    # z_t from the next truth, with x_t = F x_{t-1} + v
    F = m.F(dt)
    nxt = np.einsum("ij,tj->ti", F, truth) + rng.standard_normal((T, 6)) * np.sqrt(m.Q_diag)
    Z = np.empty((T, m.n_obs))
    Z[0] = m.h(truth[:1])[0]
    Z[1:] = m.h(nxt[:-1]) + rng.standard_normal((T - 1, m.n_obs)) * np.sqrt(m.R_diag)
    return t, Z, mean, np.tile(P * scale, (T, 1, 1))


def test_nis_of_consistent_answers_is_chi_square():
    t, Z, mean, cov = _consistent_answers(1.0)
    nis, used = step_nis(I2A, t, Z, mean, cov)
    x = nis[1:] / used[1:]
    # mean of chi2_m / m is 1 with variance 2 / m per sample (m = 4): 4 Monte Carlo sd
    assert abs(x.mean() - 1.0) < 4 * np.sqrt(2 / 4 / len(x)) + 0.01
    # and its upper quantile is chi2's
    assert abs(np.mean(nis[1:] > chi2.ppf(0.95, 4)) - 0.05) < 4 * np.sqrt(0.05 * 0.95 / len(x)) + 0.005


def test_overconfident_answers_are_flagged_diverged():
    t, Z, mean, cov = _consistent_answers(1.0)
    res = FilterResult("x", t, mean, cov, np.full(len(t), np.nan), np.zeros(len(t), bool),
                       np.zeros(len(t)), np.zeros(len(t), int), np.zeros(len(t), bool))
    none = np.zeros(len(t), bool)
    zeros = np.zeros(len(t), int)
    _, _, ok = assess(I2A, t, Z, res, none, zeros, zeros)
    # consistent: a window beyond the 99.9 % quantile is rare
    assert ok.diverged.mean() < 0.01
    # answers off by 0.05 rad in both angles, claiming a 20 times narrower band
    res2 = FilterResult("x", t, mean + np.array([0.05, 0, 0, 0.05, 0, 0]), cov / 400.0,
                        *[getattr(res, f) for f in ("ess", "resampled", "loglik_increments",
                                                     "n_missing", "collapsed")])
    _, _, h = assess(I2A, t, Z, res2, none, zeros, zeros)
    assert h.diverged.mean() > 0.9 and np.nanmedian(h.nis) > 3


def test_degenerate_clouds_are_flagged():
    t, Z, _ = _recording(4.0)
    res = estimate(Recording(t, Z, I2A), "online", method="bootstrap", n_particles=50)
    h = res.health
    np.testing.assert_array_equal(h.degenerate, res.ess < HealthSettings().degenerate_ess)
    assert h.degenerate.any()
    assert np.all(res.sd >= np.sqrt(HealthSettings().floor_var) * (1 - 1e-12))


# ---- the user's cases from the issue, on the command line ---------------------------------
def test_the_command_line_flags_a_time_jump_and_an_impossible_reading(tmp_path):
    t, Z, _ = _recording(12.0)
    t = t.copy()
    t[300:] += 1000.0
    Z[100, 0] = 1e308
    df = pd.DataFrame(Z, columns=I2A.channels)
    df.insert(0, "time", t)
    df.to_csv(tmp_path / "rec.csv", index=False)
    out = tmp_path / "est.csv"
    p = subprocess.run([sys.executable, "-m", "limbkin", "estimate", str(tmp_path / "rec.csv"),
                        "--layout", "I2A", "--method", "c-ekf", "-o", str(out)],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    assert "1 restart" in p.stdout and "1 rejected" in p.stdout
    est = pd.read_csv(out)
    assert len(est) == len(t)
    assert est["restart"].tolist().index(1) == 300 and est["restart"].sum() == 1
    assert est.loc[100, "rejected"] == 1 and est.loc[100, "n_missing"] == 1
    assert np.count_nonzero(est["flags"].to_numpy() & FLAG_BITS["rejected"]) == 1
    # the NIS needs a previous answer: none at the start and at the restart
    assert np.flatnonzero(~np.isfinite(est["nis"].to_numpy())).tolist() == [0, 300]


# ---- the streamed product path ----------------------------------------------------------
HEALTH_FIELDS = ("diverged", "degenerate", "floored", "jump", "restart", "saturated", "rejected")


def _faulty_recording():
    """A gap (restart at 400), a short gap that is bridged (at 500), a clipped, an impossible
    and a frozen channel, and a stretch of a missing channel."""
    t, Z, _ = _recording(14.0, seed=5)
    t = t.copy()
    t[400:] += 50.0
    t[500:] += 2.0
    Z[50, 0] = 8 * G
    Z[60, 1] = 1e308
    Z[200:320, 3] = Z[200, 3]
    Z[100:130, 2] = np.nan
    return t, Z


def _assert_same_answers(answers, whole, t):
    """Each streamed answer equals the whole recording's row, bit for bit."""
    assert [a.estimate.time for a in answers] == t.tolist()
    np.testing.assert_array_equal(np.array([a.estimate.mean for a in answers]), whole.mean)
    np.testing.assert_array_equal(np.array([a.estimate.cov for a in answers]), whole.cov)
    np.testing.assert_array_equal(np.array([a.flags for a in answers]), whole.health.flags)
    np.testing.assert_array_equal(np.array([a.nis for a in answers]), whole.health.nis)
    for name in HEALTH_FIELDS:
        np.testing.assert_array_equal(np.array([getattr(a, name) for a in answers]),
                                      getattr(whole.health, name), err_msg=name)


@pytest.mark.parametrize("mode, method", [("online", "c-ekf"), ("online", "c-erpf"), ("lagged", None)])
def test_the_stream_gives_exactly_what_estimate_gives(mode, method):
    """Sample by sample, with gaps, a saturated and an impossible reading, a frozen and a
    missing channel: the same answers and health, bit for bit, as the whole recording's."""
    from limbkin.api import stream

    t, Z = _faulty_recording()
    kw = dict(method=method, **({"n_particles": 500} if method == "c-erpf" else {}))
    whole = estimate(Recording(t, Z, I2A), mode, **kw)
    st = stream(I2A, mode, **kw)
    answers = []
    for k in range(len(t)):
        answers += st.push(Z[k], t[k])
    answers += st.flush()
    _assert_same_answers(answers, whole, t)
    h = whole.health
    assert np.flatnonzero(h.restart).tolist() == [400] and h.saturated[50] and h.rejected[60]
    assert h.rejected[250] and np.all(h.flags[100:130] & FLAG_BITS["missing"])
    assert np.flatnonzero(~np.isfinite(h.nis)).tolist() == [0, 400]


class _TableFilter:
    """An online 'method' that answers each time stamp from a table (whatever it is given):
    answers that jump, collapse, lose their covariance or claim too narrow a band."""

    def __init__(self, table):
        self.table = table

    def step(self, z, time):
        from limbkin.estimators.results import Estimate

        k = self.table["index"][time]
        return Estimate(time, self.table["mean"][k].copy(), self.table["cov"][k].copy(),
                        ess=self.table["ess"][k], n_missing=int(np.sum(~np.isfinite(z))),
                        collapsed=bool(self.table["collapsed"][k]))


def test_every_health_check_streams_exactly_as_the_whole_recording():
    """The jump limit, the floor, a non-finite covariance, divergence, degenerate and
    collapsed answers, on a recording with gaps and faulty channels: GuardedStream and
    guarded_estimate (the batch path, limbkin.estimate's) give the same answers bit for bit."""
    from limbkin.health import GuardedStream, guarded_estimate

    t, Z = _faulty_recording()
    T = len(t)
    _, _, truth = _recording(14.0, seed=5)
    rng = np.random.default_rng(1)
    P = np.diag([1e-3, 1e-2, 1.0, 1e-3, 1e-2, 1.0])
    mean = truth + rng.multivariate_normal(np.zeros(6), P, T)
    mean[:, [0, 3]] = kin.wrap_angle(mean[:, [0, 3]])
    cov = np.tile(P, (T, 1, 1))
    mean[150:180, 0] += 2.0                # jumps away and back: limited
    mean[405, 3] += 1.5                    # right after the restart: limited, not across it
    cov[220:230] = 0.0                     # collapsed bands: floored
    cov[240, 1, 1] = np.nan                # a lost covariance
    cov[250:330] /= 1e4                    # overconfident: diverged
    mean[250:330, 0] += 0.05
    ess = np.full(T, 900.0)
    ess[600:620] = 2.0
    collapsed = np.zeros(T, bool)
    collapsed[610] = True
    table = {"index": {float(v): k for k, v in enumerate(t)}, "mean": mean, "cov": cov,
             "ess": ess, "collapsed": collapsed}

    def run(time, Zs, seed, x0):
        f = _TableFilter(table)
        return FilterResult.from_estimates("table", [f.step(z, float(u)) for u, z in zip(time, Zs)])

    whole = guarded_estimate(run, I2A, t, Z)
    st = GuardedStream(lambda seed, x0: _TableFilter(table), I2A, "online")
    answers = [a for k in range(T) for a in st.push(Z[k], t[k])]
    _assert_same_answers(answers, whole, t)
    h = whole.health
    assert h.jump[150] and h.jump[405] and not h.jump[400]
    assert h.floored[220:230].all() and h.floored[240] and h.diverged[260:330].any()
    assert h.degenerate[600:620].all() and h.flags[610] & FLAG_BITS["collapsed"]


def test_the_sensor_range_and_gap_limit_are_command_line_options(tmp_path, capsys):
    from limbkin.cli.main import main

    t, Z, _ = _recording(8.0)
    t = t.copy()
    t[200:] += 4.0
    df = pd.DataFrame(Z, columns=I2A.channels)
    df.insert(0, "time", t)
    df.to_csv(tmp_path / "rec.csv", index=False)
    big = int((np.abs(Z) >= 0.995 * 1.0 * G).any(axis=1).sum())
    assert big > 0
    args = ["estimate", str(tmp_path / "rec.csv"), "--method", "c-ekf", "-o", str(tmp_path / "e.csv")]
    assert main(args + ["--acc-range", "1.0", "--max-gap", "5"]) == 0
    est = pd.read_csv(tmp_path / "e.csv")
    assert (est["saturated"] > 0).sum() == big and est["restart"].sum() == 0
    assert main(args) == 0
    est = pd.read_csv(tmp_path / "e.csv")
    assert est["saturated"].sum() == 0 and est["restart"].tolist().index(1) == 200
    with pytest.raises(SystemExit) as e:
        main(args + ["--max-gap", "-2"])
    assert e.value.code == 2 and "--max-gap" in capsys.readouterr().err
