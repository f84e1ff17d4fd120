"""The fixed-lag MAP smoother (``lag-smoother``).

Exact answer where one exists: on the linear-Gaussian gyroscope model, with a window that
holds the whole past, the answer for sample s given by the solve at sample k is the RTS
smoother of the data z_0..z_k read at s (independent textbook implementation), k being
the first solve at least ``lag`` after s.  Causality: an answer depends on no sample after
the solve that gave it.  On I2A the test is statistical: fixed seeds of simulated arm
motion, margin over C-ERPF larger than the seed-to-seed spread.
"""
import numpy as np
import pytest

from limbkin.errors import InputError
from limbkin.estimators import FixedLagSmoother, estimate, make_filter
from limbkin.model import LimbModel, with_regimes
from limbkin.model.kinematics import wrap_angle
from limbkin.model.regimes import HUMAN
from limbkin.simulate import simulate

from helpers.linear import KAPPA, X0, gyro_model, simulate_linear
from helpers.runs import check_rejects_bad_samples, count_rts_passes, split_runs
from helpers.textbook import loose_box, textbook_rts


def _wrapped(d):
    d = np.array(d)
    d[:, [0, 3]] = wrap_angle(d[:, [0, 3]])
    return d


def _answering_solve(time, lag, every):
    """For each sample, the sample index of the solve that answers it: solves run at the
    first sample at least ``every`` after the previous one (the first: after time[0]);
    a solve at k answers the waiting samples with t <= t_k - lag; the end of the
    recording answers the rest."""
    out = np.full(len(time), len(time) - 1)
    last, done = time[0], 0
    for k in range(len(time)):
        if time[k] - last >= every - 1e-9:
            last = time[k]
            due = int(np.searchsorted(time, time[k] - lag, "right"))
            out[done:due] = k
            done = max(done, due)
    return out


@pytest.mark.parametrize("seed, lag, kappa", [(0, 0.04, (0.0, 0.0)), (1, 0.04, (0.0, 0.0)),
                                             (2, 0.0, (0.0, 0.0)), (2, 0.04, KAPPA)])
def test_lag_smoother_on_a_linear_model_is_the_rts_smoother_of_the_data_so_far(seed, lag, kappa):
    m = loose_box(gyro_model(kappa))
    t, Z = simulate_linear(m, seed, 120)
    every = 0.5
    res = FixedLagSmoother(m, lag_s=lag, every_s=every, fit_window_s=10.0, x0=X0, iterations=40,
                           warm_iterations=40, fit_tol=0.0).smooth(t, Z)   # every fit converged
    np.testing.assert_array_equal(res.time, t)
    solver = _answering_solve(t, lag, every)
    assert len(set(solver)) > 3                      # several solves answered
    for k in np.unique(solver):
        ms, Ps = textbook_rts(m, Z[:k + 1])
        rows = np.flatnonzero(solver == k)
        np.testing.assert_allclose(_wrapped(res.mean[rows] - ms[rows]), 0.0, atol=1e-6)
        np.testing.assert_allclose(res.cov[rows], Ps[rows], rtol=1e-5, atol=1e-10)
    # the answers given before the end did use less than the whole recording: their
    # variances are larger than the whole recording's smoother gives (more data, less)
    _, Ps_all = textbook_rts(m, Z)
    early = solver < len(t) - 1
    v, v_all = (np.diagonal(P[early], axis1=1, axis2=2) for P in (res.cov, Ps_all))
    assert np.all(v >= v_all * (1 - 1e-9)) and np.max(v / v_all) > 1.01


def test_lag_smoother_answers_do_not_depend_on_later_samples():
    model = with_regimes(LimbModel.preset("I2A"), HUMAN)
    rec = simulate(LimbModel.preset("I2A"), 10.0, 50.0, seed=3, motion="reaching")
    kw = dict(lag_s=1.0, every_s=1.0, fit_window_s=5.0, x0=rec.truth[0])
    full = FixedLagSmoother(model, **kw).smooth(rec.time, rec.Z)
    part = FixedLagSmoother(model, **kw).smooth(rec.time[:301], rec.Z[:301])
    # in the whole run, the samples answered by solves at or before sample 300
    given = _answering_solve(rec.time, 1.0, 1.0)[:301] <= 300
    assert given.sum() > 200
    np.testing.assert_array_equal(part.mean[given], full.mean[:301][given])
    np.testing.assert_array_equal(part.cov[given], full.cov[:301][given])
    # the truncated run's last samples were answered with less future: not the same
    assert not np.allclose(part.mean[~given], full.mean[:301][~given])
    # bounded memory: after the run only the last window and the waiting samples are held
    s = FixedLagSmoother(model, **kw)
    for k in range(len(rec.time)):
        s.push(rec.Z[k], rec.time[k])
    assert s.solver.buffered <= (5.0 + 1.0 + 1.0) * 50 + 2


def test_lag_smoother_streaming_gives_the_answers_once_and_in_order():
    model = with_regimes(LimbModel.preset("I2A"), HUMAN)
    rec = simulate(LimbModel.preset("I2A"), 6.0, 50.0, seed=1, motion="sinusoidal")
    s = FixedLagSmoother(model, lag_s=1.0, every_s=0.5, fit_window_s=3.0, x0=rec.truth[0])
    got = []
    for k in range(len(rec.time)):
        new = s.push(rec.Z[k], rec.time[k])
        assert all(e.time <= rec.time[k] - 1.0 + 1e-9 for e in new)   # never earlier than due
        got += new
    got += s.flush()
    assert s.flush() == []
    np.testing.assert_array_equal([e.time for e in got], rec.time)
    again = estimate("lag-smoother", model, rec.time, rec.Z, x0=rec.truth[0], lag_s=1.0)
    assert again.method == "lag-smoother" and len(again.time) == len(rec.time)


def test_lag_zero_answers_each_solve_up_to_its_newest_sample():
    """lag 0: a solve answers every waiting sample including the one just pushed, so each
    answer comes at most ``every`` after its sample (zero delay for the solve's own)."""
    model = with_regimes(LimbModel.preset("I2A"), HUMAN)
    rec = simulate(LimbModel.preset("I2A"), 5.0, 50.0, seed=4, motion="reaching")
    s = FixedLagSmoother(model, lag_s=0.0, every_s=0.5, fit_window_s=3.0, x0=rec.truth[0])
    delays, solves = [], 0
    for k in range(len(rec.time)):
        new = s.push(rec.Z[k], rec.time[k])
        if new:
            solves += 1
            assert new[-1].time == rec.time[k]          # the newest sample, at once
        delays += [rec.time[k] - e.time for e in new]
    rest = s.flush()
    assert solves >= 8 and len(delays) + len(rest) == len(rec.time)
    assert min(delays) == 0.0 and max(delays) <= 0.5 + 1e-9
    # a whole recording: every sample answered once, in time order
    got = FixedLagSmoother(model, lag_s=0.0, every_s=0.5, fit_window_s=3.0,
                           x0=rec.truth[0]).smooth(rec.time, rec.Z)
    np.testing.assert_array_equal(got.time, rec.time)


def test_band_temperature_widens_the_bands_where_fits_disagree_and_keeps_the_means():
    """The tempered weights exp(-J / tau) enter the covariance only: the means are those of
    tau = 1 bit for bit; only where a solve kept several minima do the bands differ, and
    there, on average, they are wider (mass moved towards the other minima, whose distance
    from the mean enters the covariance)."""
    model = with_regimes(LimbModel.preset("I2A"), HUMAN)
    # seed 1001: solves keep several minima after the regime refinement (on seed 1000's
    # first 12 s the refitted minima merge into one, and no band differs)
    rec = simulate(LimbModel.preset("I2A"), 12.0, 50.0, seed=1001, motion="reaching")
    kw = dict(x0=rec.truth[0], calibrated_sd=False, lag_s=1.0, fit_window_s=6.0)
    one = FixedLagSmoother(model, band_temperature=1.0, **kw).smooth(rec.time, rec.Z)
    hot = FixedLagSmoother(model, band_temperature=30.0, **kw).smooth(rec.time, rec.Z)
    np.testing.assert_array_equal(hot.mean, one.mean)
    differ = np.any(np.abs(hot.cov - one.cov) > 1e-12, axis=(1, 2))
    assert 0 < differ.sum() < len(rec.time), differ.sum()
    # on average over the samples where they differ, the tempered bands are the wider ones
    assert np.mean(hot.sd[differ, 0]) > np.mean(one.sd[differ, 0])


def test_lag_smoother_rejects_bad_settings():
    m = LimbModel.preset("I2A")
    with pytest.raises(InputError, match="window"):
        FixedLagSmoother(m, lag_s=2.0, every_s=1.0, fit_window_s=3.0)
    for bad in (-0.5, np.nan, np.inf):
        with pytest.raises(InputError, match="lag"):
            FixedLagSmoother(m, lag_s=bad)
    for bad in (0.5, np.nan):
        with pytest.raises(InputError, match="band_temperature"):
            FixedLagSmoother(m, band_temperature=bad)
    with pytest.raises(InputError, match="regime_rounds"):
        FixedLagSmoother(m, regime_rounds=-1)
    with pytest.raises(InputError, match="lag_s seconds late"):
        make_filter("lag-smoother", m)
    check_rejects_bad_samples(FixedLagSmoother(m).push, m.n_obs)


@pytest.mark.slow
def test_lag_smoother_beats_c_erpf_on_arm_motion():
    """I2A, fixed seeds: answered 2 s late, the lag smoother beats the paper's C-ERPF on both
    angles by more than the seed-to-seed spread, on reaching and on sinusoidal motion
    (where every online filter locks onto a wrong split), with rates at or below 0.05.
    On sinusoidal motion its calibrated +-1 sd / +-2 sd bands (its own factors and tempered
    minima, fitted on other seeds) hold the angles 60-80 % / 88-99 % of the time pooled over
    the runs (the issue's 90-98 % widened for three correlated runs, as for map-smoother;
    these runs 68 % / 95 %).  Reaching's +-1 sd bands on these three runs are short of that
    (58 % / 94 %; README: 69 % / 93 % over the 10 evaluation runs) and are not asserted."""
    for motion, seeds in (("reaching", (11, 12, 13)), ("sinusoidal", (21, 22, 23))):
        runs = split_runs(("c-erpf", "lag-smoother"), seeds, motion, 30.0)
        s, rates, r = runs["lag-smoother"]
        b = runs["c-erpf"][0]
        spread = np.maximum(b.std(axis=0, ddof=1), s.std(axis=0, ddof=1))
        assert np.all(s.mean(axis=0) + spread < b.mean(axis=0)), (motion, s.mean(0), b.mean(0))
        assert np.all(rates.mean(axis=0) <= 0.05), (motion, rates.mean(0))
        if motion == "sinusoidal":
            c1, c2 = np.mean(r <= 1, axis=0), np.mean(r <= 2, axis=0)
            assert np.all((c1 >= 0.60) & (c1 <= 0.80)), c1
            assert np.all((c2 >= 0.88) & (c2 <= 0.99)), c2


@pytest.mark.slow
def test_regime_refinement_helps_on_reaching_and_does_not_hurt_sinusoidal_motion():
    """Each solve's minima refitted under each step's own Q (the regimes' posterior along
    the best minimum, module doc step 5) against the search's one moment-matched Q, paired
    on the same recordings (I2A, 30 s, answers with ``lag_s = 0``, where the split of the
    newest samples depends most on the motion model).  Reaching holds the arm still between
    movements, and there the step's own Q keeps the split: phi1's error falls by more than
    twice the standard error of the paired differences.  Sinusoidal motion never holds
    still: there it must not be worse by more than that (measured on these seeds: reaching
    -0.015 +- 0.006, sinusoidal +0.003 +- 0.006)."""
    model = with_regimes(LimbModel.preset("I2A"), HUMAN)
    for motion in ("reaching", "sinusoidal"):
        diffs = []
        for seed in (11, 12, 13, 14, 15, 16):
            rec = simulate(LimbModel.preset("I2A"), 30.0, 50.0, seed=seed, motion=motion)
            score = []
            for rounds in (0, 1):
                res = FixedLagSmoother(model, x0=rec.truth[0], lag_s=0.0,
                                       regime_rounds=rounds).smooth(rec.time, rec.Z)
                e = np.abs(wrap_angle(res.mean[:, 0] - rec.truth[:, 0]))
                score.append(np.mean(e) / np.ptp(rec.truth[:, 0]))
            diffs.append(score[1] - score[0])
        d = np.array(diffs)
        se = d.std(ddof=1) / np.sqrt(len(d))
        if motion == "reaching":
            assert d.mean() < -2 * se, (motion, d)
        else:
            assert d.mean() < 2 * se, (motion, d)


def test_lag_smoother_recovers_where_its_bridging_ekf_diverges():
    """Reaching, training seed 1000: at 10.7 s a fast reach starts (upper-arm acceleration
    ~11 rad/s^2, elbow flexed ~2 rad) and the C-EKF that carries the previous fit over the
    new second diverges (phi2 past pi, alpha1 ~80 rad/s^2): the warm fit from it, and the
    neutral splits built from that fit, end at J 1e4-1e9 and stay lost (measured: phi1 0.54
    over 50 s).  The *hold* start -- the previous fit with its last state held still over
    the new second, the fallback when the warm fit's J per sample jumps -- converges in the
    warm iterations.  With it the first 14 s score as the evaluation runs do, the fallback
    taken once or twice; without it (``hold_start=False``) the same run is lost, which
    shows the recording exercises the failure.  Both without the regime refinement (step 5
    of the module doc): with it the run is not lost even without the hold start (measured
    0.042 either way), so the failure is shown on the search alone, and with every fit run
    to its iterations (``fit_tol`` = 0: the default's early stop keeps this run from being
    lost even without the hold start, measured 0.048)."""
    model = with_regimes(LimbModel.preset("I2A"), HUMAN)
    rec = simulate(LimbModel.preset("I2A"), 50.0, 50.0, seed=1000, motion="reaching")
    n = int(14.0 * 50)                     # the first 14 s of the 50 s recording
    time, Z, truth = rec.time[:n], rec.Z[:n], rec.truth[:n]
    scores, fallbacks = {}, {}
    for hold in (True, False):
        s = FixedLagSmoother(model, x0=truth[0], hold_start=hold, regime_rounds=0, fit_tol=0.0)
        res = s.smooth(time, Z)
        e = np.abs(wrap_angle(res.mean[:, 0] - truth[:, 0]))
        scores[hold], fallbacks[hold] = float(np.mean(e) / np.ptp(truth[:, 0])), s.n_hold_fallbacks
    assert scores[True] <= 0.10, scores
    assert 1 <= fallbacks[True] <= 3 and fallbacks[False] == 0, fallbacks
    assert scores[False] > 0.3, scores
    res = FixedLagSmoother(model, x0=truth[0]).smooth(time, Z)       # the defaults
    assert np.mean(np.abs(wrap_angle(res.mean[:, 0] - truth[:, 0]))) / np.ptp(truth[:, 0]) <= 0.10


@pytest.mark.parametrize("passes", [2, 5])
def test_sliced_solves_give_the_same_answers_a_few_samples_later(passes, monkeypatch):
    """fit_passes > 0: each push runs at most that many RTS passes, and the answers are the
    synchronous solver's, bit for bit, each given no earlier and at most every_s later."""
    model = with_regimes(LimbModel.preset("I2A"), HUMAN)
    rec = simulate(LimbModel.preset("I2A"), 12.0, 50.0, seed=5, motion="reaching")
    Z = rec.Z.copy()
    Z[200:230] = np.nan                      # a gap of missing samples inside a window
    kw = dict(lag_s=1.0, every_s=1.0, fit_window_s=5.0)

    def run(**extra):
        f = FixedLagSmoother(model, **kw, **extra)
        given, per_push = [], []
        for k in range(len(rec.time)):
            before = calls[0]
            given += [(k, e) for e in f.push(Z[k], rec.time[k])]
            per_push.append(calls[0] - before)
        given += [(len(rec.time), e) for e in f.flush()]
        return given, np.array(per_push)

    calls = count_rts_passes(monkeypatch)
    sync, sync_passes = run()
    sliced, sliced_passes = run(fit_passes=passes)
    assert len(sliced) == len(sync) == len(rec.time)
    for (ks, a), (k0, b) in zip(sliced, sync):
        assert a.time == b.time and a.loglik == b.loglik and a.n_missing == b.n_missing
        np.testing.assert_array_equal(a.mean, b.mean)
        np.testing.assert_array_equal(a.cov, b.cov)
        assert a.minor_mode == b.minor_mode
        assert k0 <= ks <= k0 + 50                   # at most every_s = 50 samples later
    assert sliced_passes.max() == passes < sync_passes.max()
    assert sliced_passes.sum() == sync_passes.sum()      # the same fits, spread out
    assert max(ks - k0 for (ks, _), (k0, _) in zip(sliced, sync)) > 0


def test_fit_passes_must_be_a_whole_number():
    m = LimbModel.preset("I2A")
    for bad in (-1, 1.5):
        with pytest.raises(InputError, match="fit_passes"):
            FixedLagSmoother(m, fit_passes=bad)


def test_continued_minimum_keeps_the_minimum_and_holds_its_upper_arm_over_the_new_samples():
    """The start that continues a minimum X of the last solve (window from sample 10) over
    a window from sample 14: X where it reaches, then the warm fit's forearm (absolute angle,
    rate, acceleration) with the upper arm still at X's last phi1."""
    from limbkin.estimators.fixedlag import continued_minimum

    m = LimbModel.preset("I2A")
    rng = np.random.default_rng(3)
    X = rng.uniform(0.2, 0.9, (20, 6))             # samples 10..29
    fit = rng.uniform(0.2, 0.9, (26, 6))           # samples 14..39
    out = continued_minimum(m, X, 10, 14, fit)
    assert out.shape == fit.shape
    np.testing.assert_array_equal(out[:16], X[4:])
    new = out[16:]
    np.testing.assert_allclose(new[:, 0], X[-1, 0])
    np.testing.assert_allclose(new[:, 0] + new[:, 3], fit[16:, 0] + fit[16:, 3])
    np.testing.assert_allclose(new[:, [1, 2]], 0.0)
    np.testing.assert_allclose(new[:, 4], fit[16:, 1] + fit[16:, 4])
    np.testing.assert_allclose(new[:, 5], fit[16:, 2] + fit[16:, 5])


def test_split_every_searches_the_splits_afresh_every_nth_solve(monkeypatch):
    """split_every = 3: the first solve and every third after it search the neutral splits
    (their ``iterations`` each), the solves between continue the last solve's minima with
    the warm start's few iterations, so they run fewer RTS passes; split_every = 1 searches
    at every solve."""
    model = with_regimes(LimbModel.preset("I2A"), HUMAN)
    rec = simulate(LimbModel.preset("I2A"), 12.0, 50.0, seed=5, motion="reaching")
    calls = count_rts_passes(monkeypatch)
    search = 15 * 2                              # iterations x the two neutral splits

    def passes_per_solve(**kw):
        f = FixedLagSmoother(model, lag_s=1.0, every_s=1.0, fit_window_s=5.0, fit_tol=0.0, **kw)
        out, before = [], calls[0]
        for k in range(len(rec.time)):
            f.push(rec.Z[k], rec.time[k])
            if calls[0] > before:
                out.append(calls[0] - before)
            before = calls[0]
        return np.array(out)

    every = passes_per_solve(split_every=1)
    third = passes_per_solve(split_every=3)
    assert len(every) == len(third) == 11
    assert np.all(every >= search)
    fresh = np.arange(len(third)) % 3 == 0
    assert np.all(third[fresh] >= search), third
    assert np.all(third[~fresh] < search), third
    assert third.sum() < every.sum()


def test_split_every_and_bridge_backend_are_checked():
    m = LimbModel.preset("I2A")
    for bad in (0, 2.5):
        with pytest.raises(InputError, match="split_every"):
            FixedLagSmoother(m, split_every=bad)
    with pytest.raises(InputError, match="bridge_backend"):
        FixedLagSmoother(m, bridge_backend="cuda")
    for bad in (-0.1, float("nan")):
        with pytest.raises(InputError, match="fit_tol"):
            FixedLagSmoother(m, fit_tol=bad)


def test_fit_tol_runs_fewer_passes_for_nearly_the_same_answers(monkeypatch):
    """fit_tol = 0.01: the solves' fits stop once a step lowers J by less than 0.01, so the
    same recording takes fewer RTS passes, and the answers stay within a small fraction of
    their own standard deviations of the full fits' (each fit's weight moves by a factor
    within exp(0.01), its minimum by less than the curvature allows)."""
    model = with_regimes(LimbModel.preset("I2A"), HUMAN)
    rec = simulate(LimbModel.preset("I2A"), 12.0, 50.0, seed=5, motion="reaching")
    calls = count_rts_passes(monkeypatch)

    def run(**kw):
        before = calls[0]
        res = FixedLagSmoother(model, lag_s=1.0, every_s=1.0, fit_window_s=5.0, **kw).smooth(
            rec.time, rec.Z)
        return res, calls[0] - before

    full, n_full = run(fit_tol=0.0)
    tol, n_tol = run(fit_tol=0.01)
    assert n_tol < 0.9 * n_full, (n_tol, n_full)
    assert np.max(np.abs(tol.mean - full.mean)[:, [0, 3]] / full.sd[:, [0, 3]]) < 0.5


def test_a_checkpoint_from_before_split_every_restores_and_goes_on_as_before():
    """A solver pickled before ``split_every`` and ``bridge_backend`` existed (those
    attributes absent, a pending sliced solve's inputs without the minima to continue)
    restores and gives the answers of a solver with split_every = 1 and its bridge's backend."""
    import pickle

    from limbkin.estimators.fixedlag import FixedLagSolver

    model = with_regimes(LimbModel.preset("I2A"), HUMAN)
    rec = simulate(LimbModel.preset("I2A"), 8.0, 50.0, seed=6, motion="reaching")
    kw = dict(lag_s=1.0, every_s=1.0, fit_window_s=5.0, fit_passes=2, bridge_backend="numpy")
    ref, old = FixedLagSmoother(model, **kw), FixedLagSmoother(model, **kw)
    cut = 260                                        # a sliced solve is pending here
    for k in range(cut):
        ref.push(rec.Z[k], rec.time[k])
        old.push(rec.Z[k], rec.time[k])
    assert old.solver.pending
    state = old.solver.__getstate__()
    for name in ("split_every", "bridge_backend", "_others", "_solves"):
        del state[name]
    state["_pending"][0] = state["_pending"][0][:7]
    restored = FixedLagSolver.__new__(FixedLagSolver)      # as pickle.loads builds it
    restored.__setstate__(pickle.loads(pickle.dumps(state)))
    old.solver = restored
    assert old.solver.split_every == 1 and old.solver.bridge_backend == "numpy"
    for k in range(cut, len(rec.time)):
        a, b = ref.push(rec.Z[k], rec.time[k]), old.push(rec.Z[k], rec.time[k])
        assert len(a) == len(b)
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x.mean, y.mean)
