"""Jump-Markov (hold / moving) transition noise: the model object, its fit, its TOML form,
and the particle filters that carry regimes (compiled vs reference, behaviour)."""
import numpy as np
import pytest

from limbkin.errors import InputError
from limbkin.estimators import filter, make_filter
from limbkin.model.transition import transition_matrix
from limbkin.model import LimbModel, Regimes, fit_regimes, model_from_toml, with_regimes
from limbkin.model.regimes import HUMAN
from limbkin.simulate import simulate

from helpers.runs import TWO


def test_human_regimes_are_the_documented_fit():
    """Provenance: the shipped table is fit_regimes(k=3) on the documented training set."""
    recs = []
    for motion in ("protocol", "reaching", "sinusoidal"):
        for s in range(1000, 1012):
            r = simulate(LimbModel.preset("I2A"), 50.0, 50.0, seed=s, motion=motion)
            recs.append((r.time, r.truth))
    fit = fit_regimes(recs, 3)
    for i in (0, 1):
        np.testing.assert_allclose(fit.q_table(i), HUMAN.q_table(i), rtol=1e-6)
        np.testing.assert_allclose(fit.switch_matrix(i), HUMAN.switch_matrix(i), rtol=1e-6, atol=1e-9)


def _simulate_switching(reg, n, rng):
    """States from the jump-Markov transition itself (constant acceleration + regime noise)."""
    F = transition_matrix(0.02)
    X = np.zeros((n, 6))
    X[0] = [0.5, 0, 0, 1.0, 0, 0]
    r = [0, 0]
    labels = np.zeros((n, 2), int)
    for k in range(1, n):
        for i in (0, 1):
            r[i] = rng.choice(2, p=reg.switch_matrix(i)[r[i]])
        labels[k] = r
        q = np.concatenate([reg.q_table(0)[r[0]], reg.q_table(1)[r[1]]])
        X[k] = F @ X[k - 1] + rng.standard_normal(6) * np.sqrt(q)
    return np.arange(n) * 0.02, X, labels


def test_fit_regimes_recovers_a_simulated_switching_model():
    rng = np.random.default_rng(5)
    recs, labs = [], []
    for _ in range(3):
        t, X, lab = _simulate_switching(TWO, 4000, rng)
        recs.append((t, X))
        labs.append(lab[1:])
    fit = fit_regimes(recs, 2)
    lab = np.concatenate(labs)
    for i in (0, 1):
        n_k = np.bincount(lab[:, i], minlength=2)
        tol = 5.0 * np.sqrt(2.0 / n_k)[:, None]           # sd of a variance estimate
        assert np.all(np.abs(fit.q_table(i) / TWO.q_table(i) - 1.0) < tol)
        S, S_fit = TWO.switch_matrix(i), fit.switch_matrix(i)
        se = np.sqrt(S * (1 - S) / n_k[:, None])            # binomial error per row
        assert np.all(np.abs(S_fit - S) < 5 * se + 2.0 / n_k[:, None])


def test_stationary_distribution_and_moment_matched_q():
    p = TWO.stationary(0)
    np.testing.assert_allclose(p @ TWO.switch_matrix(0), p, atol=1e-12)
    np.testing.assert_allclose(p, [2 / 3, 1 / 3], atol=1e-12)   # 0.05 pi0 = 0.1 pi1
    m = with_regimes(LimbModel.preset("I2A"), TWO)
    assert m.regimes is TWO
    np.testing.assert_allclose(m.q[:3], p @ TWO.q_table(0))


def _posteriors_by_enumeration(reg, X):
    """P(r_t = k | X) for each link by summing over every regime path (K^T of them):
    P(path) prop. to pi[r_0] prod_t S[r_t-1, r_t] prod_t N(d_t; 0, q[r_t, alpha]),
    d_t = alpha_t - alpha_t-1 (d_0 = 0; a step with a missing state contributes 1) -- the
    reference for the forward-backward pass."""
    import itertools
    T, out = len(X), []
    for i in (0, 1):
        q, S, pi = reg.q_table(i)[:, 2], reg.switch_matrix(i), reg.stationary(i)
        d = np.concatenate([[0.0], np.diff(X[:, 3 * i + 2])])
        post = np.zeros((T, len(q)))
        for path in itertools.product(range(len(q)), repeat=T):
            w = pi[path[0]] * np.prod([S[path[t - 1], path[t]] for t in range(1, T)])
            w *= np.prod([np.exp(-0.5 * d[t] ** 2 / q[r]) / np.sqrt(q[r]) if np.isfinite(d[t]) else 1.0
                          for t, r in enumerate(path)])
            post[np.arange(T), path] += w
        out.append(post / post.sum(axis=1, keepdims=True))
    return out


@pytest.mark.parametrize("reg, T", [(TWO, 8), (HUMAN, 6)])
def test_regime_posteriors_are_the_sum_over_regime_paths(reg, T):
    rng = np.random.default_rng(3)
    X = rng.standard_normal((T, 6))
    X[:, [2, 5]] *= 0.3                      # increments between the regimes' scales
    got, want = reg.posteriors(X), _posteriors_by_enumeration(reg, X)
    for i in (0, 1):
        np.testing.assert_allclose(got[i], want[i], rtol=1e-9, atol=1e-12)
    # each step's Q: the enumeration's posterior weights on the regimes' variances
    q = reg.posterior_q(X)
    np.testing.assert_allclose(q[:, :3], want[0] @ reg.q_table(0), rtol=1e-9)
    np.testing.assert_allclose(q[:, 3:], want[1] @ reg.q_table(1), rtol=1e-9)
    assert np.all(q > 0)


def test_regime_posteriors_carry_a_gap_in_the_trajectory_through():
    """A trajectory with a missing state (a reference with a gap): the two steps touching it
    carry no evidence, the posteriors stay finite everywhere and equal the enumeration's."""
    rng = np.random.default_rng(4)
    X = rng.standard_normal((7, 6)) * 0.3
    X[3] = np.nan
    got = HUMAN.posteriors(X)
    for i, want in enumerate(_posteriors_by_enumeration(HUMAN, X)):
        assert np.all(np.isfinite(got[i]))
        np.testing.assert_allclose(got[i], want, rtol=1e-9, atol=1e-12)


def test_regime_posteriors_find_the_regimes_of_a_simulated_switching_trajectory():
    """On states drawn from the switching model itself, the posterior puts most of its mass
    on the regime that drew each step (TWO's two regimes differ 400-fold in alpha variance)."""
    t, X, lab = _simulate_switching(TWO, 3000, np.random.default_rng(8))
    for i, post in enumerate(TWO.posteriors(X)):
        p_true = post[np.arange(1, len(X)), lab[1:, i]]
        assert np.mean(p_true) > 0.9, (i, np.mean(p_true))
        assert np.mean(p_true > 0.5) > 0.9


@pytest.mark.parametrize("bad, match", [
    (dict(q=(((1, 1, 1),), ((1, 1, -1),)), switch=(((1.0,),), ((1.0,),))), "positive"),
    (dict(q=(((1, 1, 1),), ((1, 1, 1),)), switch=(((0.5,),), ((1.0,),))), "summing to 1"),
    (dict(q=(((1, 1, 1), (2, 2, 2)), ((1, 1, 1),)), switch=(((1.0,),), ((1.0,),))), "2 x 2"),
    (dict(q=(((1, 1),), ((1, 1, 1),)), switch=(((1.0,),), ((1.0,),))), "3 variances"),
])
def test_regimes_reject_bad_tables(bad, match):
    with pytest.raises(InputError, match=match):
        Regimes(**bad)


LAYOUT = """upper_length = 0.3
[[sensors]]
name = "a"
type = "accelerometer"
segment = "forearm"
distance = 0.25
noise_var = 0.0036
"""


def test_layout_toml_takes_builtin_or_tabled_regimes(tmp_path):
    p = tmp_path / "h.toml"
    p.write_text(LAYOUT + '[transition]\nregimes = "human"\n')
    m = model_from_toml(p)
    assert m.regimes is HUMAN and m.q == HUMAN.mixture_q()
    p.write_text(LAYOUT + "[transition]\n" + TWO.as_toml() + "\n")
    m = model_from_toml(p)
    np.testing.assert_allclose(m.regimes.q_table(1), TWO.q_table(1))
    from limbkin.calibration import Calibration, layout_toml

    back = tmp_path / "back.toml"                 # calibrate's writer keeps the regimes
    back.write_text(layout_toml(Calibration(m, {}, 0.0, {}, 0)))
    np.testing.assert_allclose(model_from_toml(back).regimes.switch_matrix(0), TWO.switch_matrix(0))
    p.write_text(LAYOUT + '[transition]\nregimes = "walking"\n')
    with pytest.raises(InputError, match="unknown model 'walking'"):
        model_from_toml(p)
    p.write_text(LAYOUT + '[transition]\nq = [1, 1, 1]\nregimes = "human"\n')
    with pytest.raises(InputError, match="either 'q' or 'regimes'"):
        model_from_toml(p)
    p.write_text(LAYOUT + "[transition.regimes]\nq_upper = [[1, 1, 1]]\n")
    with pytest.raises(InputError, match="transition.regimes: missing key"):
        model_from_toml(p)


# ---- particle filters with regimes -------------------------------------------------------
@pytest.fixture(scope="module")
def reaching():
    m = with_regimes(LimbModel.preset("I2A"), HUMAN)
    rec = simulate(LimbModel.preset("I2A"), 12.0, 50.0, seed=3, motion="reaching")
    return m, rec


@pytest.mark.parametrize("method", ["c-erpf", "bootstrap"])
@pytest.mark.parametrize("kernel", ["musso", "shrink"])
def test_regime_filters_numba_equal_numpy(reaching, method, kernel):
    m, rec = reaching
    t, Z = rec.time[100:108], rec.Z[100:108].copy()
    Z[3, 1] = np.nan
    kw = dict(n_particles=300, seed=2, x0=rec.truth[100], kernel=kernel)
    a = filter(make_filter(method, m, backend="numpy", **kw), t, Z)
    b = filter(make_filter(method, m, backend="numba", **kw), t, Z)
    assert a.resampled.any() == b.resampled.any() and (a.resampled == b.resampled).all()
    np.testing.assert_allclose(b.mean, a.mean, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(b.cov, a.cov, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(b.loglik_increments, a.loglik_increments, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(b.regime_probs, a.regime_probs, rtol=1e-9, atol=1e-12)


def test_regime_probabilities_follow_the_motion(reaching):
    """The forearm's regime (0 hold, 1 slow, 2 moving) is higher while its acceleration
    changes fast than while it holds, and the hold regime is likelier in holds."""
    m, rec = reaching
    res = filter(make_filter("c-erpf", m, n_particles=2000, seed=1, x0=rec.truth[0],
                             kernel="shrink"), rec.time, rec.Z)
    P = res.regime_probs
    assert P.shape == (len(rec.time), 2, 3)
    np.testing.assert_allclose(P.sum(axis=2), 1.0, atol=1e-9)
    jerk = np.abs(np.gradient(rec.truth[:, 5], rec.time))
    moving, still = jerk > 8.0, jerk < 0.3
    assert moving.sum() > 20 and still.sum() > 20
    level = P[:, 1] @ np.arange(3)       # expected regime index of the forearm
    assert level[moving].mean() > level[still].mean() + 0.3
    assert P[still, 1, 0].mean() > 2 * P[moving, 1, 0].mean()


def test_regimes_with_one_shared_q_change_nothing_but_the_stream():
    """A regime model whose every regime has the model's Q is the paper's model: the filter
    then agrees with the regime-free filter within Monte Carlo error (measured over seeds)."""
    base = LimbModel.preset("I2A")
    q = (base.q[:3], base.q[:3])
    same = Regimes(q=((q[0], q[0]), (q[1], q[1])), switch=(((0.9, 0.1), (0.3, 0.7)),) * 2)
    m = with_regimes(base, same)
    assert m.q == pytest.approx(base.q)
    rec = simulate(base, 3.0, 50.0, seed=6)
    runs = {name: np.array([filter(make_filter("c-erpf", mod, n_particles=500, seed=s,
                                               x0=rec.truth[0]), rec.time, rec.Z).mean[-1]
                            for s in range(8)])
            for name, mod in (("plain", base), ("regimes", m))}
    a, b = runs["plain"], runs["regimes"]
    se = np.sqrt(a.var(axis=0, ddof=1) / 8 + b.var(axis=0, ddof=1) / 8)
    assert np.all(np.abs(a.mean(axis=0) - b.mean(axis=0)) < 4 * se + 1e-12)


def test_sd_factors_live_in_their_table_not_in_the_motion_model(tmp_path):
    """The built-in transitions' factors come from the data file, keyed by the regime
    model's name; a custom-named regime model has none; a layout's regime table that still
    carries sd_scale_* keys is refused with a message saying where they went."""
    from limbkin.calibration import sd_factors

    model = with_regimes(LimbModel.preset("I2A"), HUMAN)
    f = sd_factors.for_method(model, "rbpf")
    assert f.shape == (6,) and np.all(f > 0)
    assert sd_factors.for_method(model, "c-erpf") is None
    assert sd_factors.for_method(model, "rbpf", calibrated_sd=False) is None
    np.testing.assert_array_equal(sd_factors.for_method(model, "rbpf", sd_factors=[2] * 6), 2.0)
    assert sd_factors.for_method(with_regimes(LimbModel.preset("I2A"), TWO), "rbpf") is None
    with pytest.raises(InputError, match="6 positive sd factors"):
        sd_factors.for_method(model, "rbpf", sd_factors=[1, 2, 3])
    p = tmp_path / "s.toml"
    p.write_text(LAYOUT + "[transition]\n" + TWO.as_toml() + "\nsd_scale_rbpf = [1, 1, 1, 1, 1, 1]\n")
    with pytest.raises(InputError, match="sd_scale_rbpf.*not part of the motion model"):
        model_from_toml(p)
    # the table's text round-trips
    t = tmp_path / "t.toml"
    t.write_text(sd_factors.format_table({"human": {"rbpf": (1.5,) * 6}}, ["header"]))
    assert sd_factors.table(t) == {"human": {"rbpf": (1.5,) * 6}}


def test_velocity_reversion_travels_with_the_regimes_and_the_layout(tmp_path):
    """A regime model's kappa reaches the model (with_regimes, a layout's regime table or
    name, [transition] kappa next to q); bad or doubled values name the key."""
    from dataclasses import replace

    from limbkin.model.regimes import BUILTIN, HUMAN_REVERTING
    assert BUILTIN["human-reverting"] is HUMAN_REVERTING
    assert HUMAN_REVERTING.q == HUMAN.q and HUMAN_REVERTING.switch == HUMAN.switch
    m = with_regimes(LimbModel.preset("I2A"), HUMAN_REVERTING)
    assert m.kappa == HUMAN_REVERTING.kappa and all(k > 0 for k in m.kappa)
    assert with_regimes(LimbModel.preset("I2A"), HUMAN).kappa == (0.0, 0.0)
    r = replace(TWO, kappa=(3.0, 7.5))
    p = tmp_path / "k.toml"
    p.write_text(LAYOUT + "[transition]\n" + r.as_toml() + "\n")
    assert "kappa = [3, 7.5]" in r.as_toml() and "kappa" not in TWO.as_toml()
    assert model_from_toml(p).kappa == (3.0, 7.5) and model_from_toml(p).regimes.kappa == (3.0, 7.5)
    p.write_text(LAYOUT + '[transition]\nregimes = "human-reverting"\n')
    assert model_from_toml(p).kappa == HUMAN_REVERTING.kappa
    p.write_text(LAYOUT + "[transition]\nq = [1e-4, 1e-2, 25]\nkappa = [4]\n")
    assert model_from_toml(p).kappa == (4.0, 4.0) and model_from_toml(p).regimes is None
    p.write_text(LAYOUT + '[transition]\nregimes = "human"\nkappa = [2, 3]\n')
    assert model_from_toml(p).kappa == (2.0, 3.0)
    from limbkin.calibration import Calibration, layout_toml   # calibrate's writer keeps kappa

    back = tmp_path / "back.toml"
    for m in (model_from_toml(p), replace(LimbModel.preset("I2A"), kappa=(1.5, 0.0)),
              with_regimes(LimbModel.preset("I2A"), HUMAN_REVERTING)):
        back.write_text(layout_toml(Calibration(m, {}, 0.0, {}, 0)))
        assert model_from_toml(back).kappa == m.kappa
    for text, match in (('regimes = "human-reverting"\nkappa = [2, 3]', "in one place"),
                        ("q = [1e-4, 1e-2, 25]\nkappa = [-1, 3]", "transition.kappa"),
                        ("q = [1e-4, 1e-2, 25]\nkappa = [1, 2, 3]", "transition.kappa"),
                        ("q = [1e-4, 1e-2, 25]\nkappa = 'fast'", "transition.kappa")):
        p.write_text(LAYOUT + "[transition]\n" + text + "\n")
        with pytest.raises(InputError, match=match):
            model_from_toml(p)
    p.write_text(LAYOUT + "[transition]\n" + r.as_toml().replace("kappa = [3, 7.5]", "kappa = [3, -1]") + "\n")
    with pytest.raises(InputError, match="kappa"):
        model_from_toml(p)
