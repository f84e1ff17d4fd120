"""Shared runs and fixtures of the estimator tests: I2A runs split by method, the streaming
estimators' bad-sample check, the posture prior of the tests and its rows, a two-regime
table, a count of the fits' RTS passes."""
import numpy as np
import pytest

from limbkin.errors import InputError
from limbkin.estimators import estimate
from limbkin.metrics import errors, evaluate
from limbkin.model import LimbModel, Regimes, with_regimes
from limbkin.simulate import simulate


def split_runs(methods, seeds, motion, duration):
    """I2A runs from the true first state, each method's filter seed the recording's:
    per method, the angles' scores (runs, 2), the rates' scores (runs, 4) and the angles'
    |error| / sd ratios (all samples of all runs, 2).  C-ERPF runs on the paper's
    transition, every other method on the human-motion regimes, or on the built-in
    transition it names (``"refit-filter+human-reverting"``)."""
    from limbkin.model.regimes import BUILTIN

    model = LimbModel.preset("I2A")
    out = {m: ([], [], []) for m in methods}
    for seed in seeds:
        rec = simulate(model, duration, 50.0, seed=seed, motion=motion)
        for meth in methods:
            name, _, transition = meth.partition("+")
            md = model if name == "c-erpf" else with_regimes(model, BUILTIN[transition or "human"])
            res = estimate(name, md, rec.time, rec.Z, seed=seed, x0=rec.truth[0])
            e = evaluate(res.mean, rec.truth, res.sd)
            angles, rates, ratios = out[meth]
            angles.append([e["score"]["phi1"], e["score"]["phi2"]])
            rates.append([e["score"][k] for k in ("omega1", "alpha1", "omega2", "alpha2")])
            ratios.append(np.abs(errors(res.mean, rec.truth)[:, [0, 3]]) / res.sd[:, [0, 3]])
    return {m: (np.array(a), np.array(r), np.concatenate(q)) for m, (a, r, q) in out.items()}


def check_rejects_bad_samples(feed, n_obs):
    """``feed(z, time)`` of a fresh streaming estimator: an observation of the wrong length
    and a time that does not increase are user errors (InputError naming them)."""
    with pytest.raises(InputError, match="observation has 3 values"):
        feed(np.zeros(3), 0.0)
    feed(np.zeros(n_obs), 0.0)
    with pytest.raises(InputError, match="time must increase"):
        feed(np.zeros(n_obs), 0.0)


MU, SD = (0.3, 0.9), (0.05, 0.08)


def posture_rows(mu, sd):
    """The posture prior as extra linear observations: rows phi1, phi2, variances sd^2, values mu."""
    return np.eye(6)[[0, 3]], np.square(sd), np.asarray(mu, float)


TWO = Regimes(q=(((1e-8, 1e-5, 0.01), (1e-6, 1e-3, 4.0)), ((2e-8, 2e-5, 0.02), (2e-6, 2e-3, 9.0))),
              switch=(((0.95, 0.05), (0.1, 0.9)), ((0.9, 0.1), (0.2, 0.8))))


def count_rts_passes(monkeypatch) -> list:
    """Count the RTS passes the fits run from now on: a spy around the real
    :func:`limbkin.estimators.smoothing.rts_smooth` (it still runs); returns the one-item
    list whose value the calls increment."""
    from limbkin.estimators import smoothing

    calls = [0]
    real = smoothing.rts_smooth

    def counted(*a, **k):
        calls[0] += 1
        return real(*a, **k)

    monkeypatch.setattr(smoothing, "rts_smooth", counted)
    return calls
