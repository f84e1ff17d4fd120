"""Accuracy on the simulation study (§IV-C), on the default (compiled) path.

Thresholds sit between the paper's published numbers (Tables 4-5) and ours (README), with
room for seed-to-seed spread measured over 10 runs; the comparisons of methods use the
same seeds for both.
"""
import numpy as np
import pytest

from limbkin.estimators import filter, make_filter
from limbkin.metrics import evaluate
from limbkin.model import LimbModel
from limbkin.simulate import simulate


def scores(layout, method, seed, particles=1000, duration=50.0, init_truth=True):
    m = LimbModel.preset(layout)
    rec = simulate(m, duration, 50.0, seed)
    res = filter(make_filter(method, m, n_particles=None if method in ("ekf", "c-ekf") else particles, seed=seed,
                             x0=rec.truth[0] if init_truth else None), rec.time, rec.Z)
    return evaluate(res.mean, rec.truth, res.sd)


@pytest.mark.parametrize("layout, limit", [("D2A", 0.02), ("DA", 0.03)])
def test_direct_configurations_recover_both_angles(layout, limit):
    s = scores(layout, "c-erpf", seed=0, duration=30.0)
    assert s["score"]["phi1"] < limit and s["score"]["phi2"] < limit
    for c in ("omega1", "alpha1", "omega2", "alpha2"):
        assert s["score"][c] < 0.05


def test_i2a_c_erpf_tracks_the_forearm_without_ground_truth():
    s = scores("I2A", "c-erpf", seed=5, init_truth=False)
    for c in ("omega1", "alpha1", "omega2", "alpha2"):
        assert s["score"][c] < 0.08
    assert s["score"]["phi1"] < 0.3 and s["score"]["phi2"] < 0.3
    # velocities' and accelerations' bands are not over-confident
    for c in ("omega2", "alpha2"):
        assert s["cover2"][c] > 0.85


def test_c_erpf_beats_ekf_and_c_ekf_on_i2a_angles():
    seeds = (0, 1, 2)
    res = {m: np.array([[scores("I2A", m, s)["score"][c] for c in ("phi1", "phi2")] for s in seeds])
           for m in ("ekf", "c-ekf", "c-erpf")}
    for other in ("ekf", "c-ekf"):
        diff = res[other].mean(axis=1) - res["c-erpf"].mean(axis=1)   # per seed
        assert diff.mean() > 2 * diff.std(ddof=1) / np.sqrt(len(seeds)), (other, res)
