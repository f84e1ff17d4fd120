"""The user's entry points: modes pick the recommended method, the registry lists and
checks every method, and the recommendation table agrees with the generated results."""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import limbkin
from limbkin import registry
from limbkin.errors import InputError
from limbkin.estimators import estimate as run_method
from limbkin.health import assess
from limbkin.model import LimbModel, with_regimes
from limbkin.model.regimes import BUILTIN
from limbkin.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]


def _recording(seconds=6.0, seed=4):
    r = simulate(LimbModel.preset("I2A"), seconds, 50.0, seed, motion="reaching")
    return limbkin.Recording(r.time, r.Z, LimbModel.preset("I2A")), r


@pytest.mark.parametrize("mode, method, transition", [("offline", "map-smoother", "human-adl"),
                                                      ("lagged", "lag-smoother", "human-adl"),
                                                      ("online", "refit-pool", "human-adl-reverting")])
def test_a_mode_runs_its_recommended_method_on_distal_only_layouts(mode, method, transition):
    """limbkin.estimate(rec, mode=...) gives exactly the recommended method's answers
    (the same arrays as running it by name under its transition)."""
    rec, _ = _recording()
    assert limbkin.recommend("I2A", mode)[:2] == (method, transition)
    got = limbkin.estimate(rec, mode=mode)
    model = with_regimes(rec.model, BUILTIN[transition])
    raw = run_method(method, model, rec.time, rec.Z)
    # ... through the health checks (nothing to screen in a clean recording)
    none, zeros = np.zeros(len(rec.time), bool), np.zeros(len(rec.time), int)
    mean, cov, _ = assess(model, rec.time, rec.Z, raw, none, zeros, zeros)
    assert got.method == method
    np.testing.assert_array_equal(got.mean, mean)
    np.testing.assert_array_equal(got.cov, cov)


def test_both_segment_layouts_use_c_erpf_in_every_mode():
    for layout in ("D2A", "DA"):
        for mode in limbkin.MODES:
            assert limbkin.recommend(layout, mode)[:2] == ("c-erpf", "layout")
    assert limbkin.recommend("IAG", "offline").method == "map-smoother"


def test_overrides_and_their_mistakes():
    rec, _ = _recording(3.0)
    res = limbkin.estimate(rec, method="c-ekf")
    assert res.method == "c-ekf"
    with pytest.raises(InputError, match="offline and cannot answer in mode 'online'"):
        limbkin.estimate(rec, mode="online", method="map-smoother")
    with pytest.raises(InputError, match="does not take transition 'human-reverting'"):
        limbkin.estimate(rec, method="c-erpf", transition="human-reverting")
    with pytest.raises(InputError, match="mode: expected one of"):
        limbkin.recommend("I2A", "fast")
    with pytest.raises(InputError, match="method 'c-ekf' has no option 'lag_s'.*lag-smoother"):
        limbkin.estimate(rec, method="c-ekf", lag_s=1.0)
    with pytest.raises(InputError, match="method 'ekf' has no particles"):
        limbkin.estimate(rec, method="ekf", n_particles=10)


def test_online_filter_streams_the_recommended_method():
    rec, _ = _recording(3.0)
    f = limbkin.online_filter("I2A", "online")      # the raw estimator, no health checks
    got = np.array([f.step(z, t).mean for t, z in zip(rec.time, rec.Z)])
    want = run_method("refit-pool", with_regimes(rec.model, BUILTIN["human-adl-reverting"]), rec.time, rec.Z)
    np.testing.assert_array_equal(got, want.mean)
    s = limbkin.stream("I2A", "online")               # the product path, as estimate()
    got = np.array([a.estimate.mean for t, z in zip(rec.time, rec.Z) for a in s.push(z, t)])
    np.testing.assert_array_equal(got, limbkin.estimate(rec, mode="online").mean)
    lag = limbkin.online_filter("I2A", "lagged")
    assert sum(len(lag.push(z, t)) for t, z in zip(rec.time, rec.Z)) + len(lag.flush()) == len(rec.time)
    with pytest.raises(InputError, match="offline"):
        limbkin.online_filter("I2A", "offline")


def test_registry_declares_every_method_once_with_consistent_defaults():
    """Each class's keyword defaults are its settings' (one declaration), kinds and
    particle counts are the documented ones, and the class knows its registered name."""
    import inspect

    assert len(registry.METHODS) == 12 and set(limbkin.METHODS) == set(registry.METHODS)
    kinds = {m.name: m.kind for m in registry.METHODS.values()}
    assert kinds["map-smoother"] == kinds["rbpf-smoother"] == "offline"
    assert kinds["lag-smoother"] == "lagged" and kinds["refit-pool"] == "online"
    for info in registry.METHODS.values():
        params = inspect.signature(info.factory).parameters
        for name, default in info.defaults.items():
            if name in params and params[name].default is not inspect.Parameter.empty:
                assert params[name].default == default, (info.name, name)
        if isinstance(info.factory, type):
            assert info.factory.method == info.name
    with pytest.raises(ValueError, match="frozen dataclass"):
        registry.register("x", kind="online", settings=dict, summary="")


def test_limbkin_methods_lists_every_method_from_the_registry():
    out = subprocess.run([sys.executable, "-m", "limbkin", "methods"], capture_output=True,
                         text=True, check=True).stdout
    for info in registry.METHODS.values():
        assert re.search(rf"^{re.escape(info.name)}\s+{info.kind}\s", out, re.M), info.name
    assert "refit-pool + human-adl-reverting" in out


def test_cli_estimate_defaults_to_the_offline_recommendation(tmp_path):
    """`limbkin estimate rec.csv --layout I2A -o est.csv` runs map-smoother + human-adl (not
    C-ERPF); --mode online runs refit-pool + human-adl-reverting."""
    from limbkin.cli.main import main
    from limbkin.io import read_states, write_recording

    _, r = _recording(4.0)
    path = tmp_path / "rec.csv"
    write_recording(path, r.time, r.Z, r.channels)
    rec = limbkin.read_recording(path, layout="I2A")       # the readings as the CSV holds them
    for mode, method, tr in (("offline", "map-smoother", "human-adl"), ("online", "refit-pool", "human-adl-reverting")):
        out = tmp_path / f"{mode}.csv"
        args = ["estimate", str(path), "--layout", "I2A", "-o", str(out)]
        assert main(args + ([] if mode == "offline" else ["--mode", mode])) == 0
        want = limbkin.estimate(rec, mode, method=method, transition=tr)
        np.testing.assert_allclose(read_states(out)[1], want.mean, atol=1e-5)


#: honest bands: the +-1 sd / +-2 sd coverage of phi1 within these ranges (nominal 68 / 95 %)
BAND1, BAND2 = (0.60, 0.80), (0.90, 0.98)


def _page_rows(page: Path) -> dict:
    """{row label: (phi1 score, phi2 score, +-1 sd phi1, +-2 sd phi1)} of a generated results
    page's summary table."""
    rows = {}
    for line in page.read_text().splitlines():
        m = re.match(r'\| <a id="([^"]+)"></a>[^|]*\| ([\d.]+) \| ([\d.]+) \| [\d.]+ \| [\d.]+ \| (\d+)% \| (\d+)% \|', line)
        if m:
            rows[m.group(1)] = (float(m.group(2)), float(m.group(3)), int(m.group(4)) / 100, int(m.group(5)) / 100)
    return rows


@pytest.mark.parametrize("mode", ["offline", "lagged", "online"])
def test_the_recommended_method_is_the_best_measured_of_its_kind(mode):
    """On the generated Table 5 pages (reaching and sinusoidal arm motion, I2A; every method
    under the ``human`` transitions, the only ones those pages measure), the distal-only
    recommendation's method is, among the methods that can answer in that mode and whose
    phi1 bands are honest on both motions (+-1 sd within 60-80 %, +-2 sd within 90-98 %),
    the one with the lowest mean angle score (phi1 + phi2)."""
    rec = limbkin.recommend("I2A", mode)
    label = f"{rec.method}+{rec.transition.replace('human-adl', 'human')}"
    pages = [ROOT / "docs" / "results" / f"table5-{m}.md" for m in ("reaching", "sinusoidal")]
    rows = [_page_rows(p) for p in pages]
    assert all(label in r for r in rows), label
    allowed = limbkin.api.MODE_KINDS[mode]

    def honest(k):
        return all(BAND1[0] <= r[k][2] <= BAND1[1] and BAND2[0] <= r[k][3] <= BAND2[1] for r in rows)

    candidates = [k for k in rows[0] if registry.METHODS[k.partition("+")[0]].kind in allowed
                  and all(k in r for r in rows) and honest(k)]
    assert label in candidates, (label, [r[label] for r in rows])
    mean = {k: np.mean([r[k][0] + r[k][1] for r in rows]) for k in candidates}
    assert min(mean, key=mean.get) == label, sorted(mean.items(), key=lambda kv: kv[1])[:3]


def _pooled_cells(page: Path, layout: str, family: str) -> dict:
    """{column label: (phi1, phi2, +-1 sd phi1, phi2, +-2 sd phi1, phi2)} of the generalisation
    page's pooled table of ``layout``, row ``family``."""
    lines = page.read_text().splitlines()
    at = lines.index(f"#### {layout}, all geometries")
    head = [c.strip() for c in lines[at + 2].strip("|").split("|")]
    row = next(ln for ln in lines[at + 4:] if ln.startswith(f"| {family} |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    out = {}
    for h, c in zip(head[1:], cells[1:]):
        m = re.match(r"([\d.]+)/([\d.]+) · 1σ ([\d.]+)/([\d.]+) · 2σ ([\d.]+)/([\d.]+)", c)
        if m:
            out[h] = tuple(float(v) for v in m.groups())
    return out


@pytest.mark.parametrize("mode", ["offline", "lagged", "online"])
def test_the_recommended_transition_keeps_its_bands_on_people_it_never_saw(mode):
    """On the generalisation page (its evidence), the recommendation's transition, fitted by
    the protocol without the scored subjects, holds the truth within +-1 sd 60-80 % of the
    time on real human arm motion (I2A, every geometry pooled, both angles), and within
    +-2 sd at least 85 % (the 90-98 % goal is not met yet); the ``human`` parts it replaced
    held less than half that."""
    rec = limbkin.recommend("I2A", mode)
    page = ROOT / rec.evidence.split("#")[0]
    assert page.name == "generalisation.md", rec.evidence
    cells = _pooled_cells(page, "I2A", "human")
    new = cells[f"{rec.method}+{rec.transition} (folds)"]
    old = cells[f"{rec.method}+{rec.transition.replace('human-adl', 'human')} (shipped)"]
    assert all(BAND1[0] <= v <= BAND1[1] for v in new[2:4]), new
    assert all(v >= 0.85 for v in new[4:6]), new
    assert all(v < 0.5 for v in old[2:4]), old
