"""The recommended methods' rows of benchmarks/bench.py (``--recommended``), on a tiny
recording: one row per mode, naming what :func:`limbkin.recommend` names, with figures that
hang together; and the fleet benchmark's wearers.  Structure only: speed is measured by the
benchmarks, never by a test."""
import math

import numpy as np
import pytest

import limbkin
from benchmarks.bench import (SLICED_PASSES, TARGETS, meets_target, mode_figures,
                              print_recommended, recommended_rows)
from limbkin.model import LimbModel

SECONDS = 4.0


@pytest.fixture(scope="module")
def rows():
    return recommended_rows(SECONDS, settle_s=1.0, warm_s=2.0)


def test_one_row_per_mode_naming_the_recommended_method(rows):
    plain = [r for r in rows if not r["options"]]
    assert [r["mode"] for r in plain] == list(limbkin.MODES)
    sliced = {r["mode"]: r["options"] for r in rows if r["options"]}
    assert sliced == {m: {"fit_passes": p} for m, p in SLICED_PASSES.items()}
    for r in rows:
        advice = limbkin.recommend("I2A", r["mode"])
        assert (r["method"], r["transition"]) == (advice.method, advice.transition)


def test_the_figures_hang_together(rows):
    for r in rows:
        assert r["answers"] == r["samples"] == int(SECONDS * 50), r["mode"]
        assert r["s_per_s"] > 0 and math.isfinite(r["s_per_s"])
        assert r["wearers_per_core"] == pytest.approx(1.0 / r["s_per_s"])
        assert r["peak_MiB"] > 0 and math.isfinite(r["peak_MiB"])
        assert r["c_erpf_s_per_s"] > 0 and math.isfinite(r["c_erpf_s_per_s"])
        assert r["vs_c_erpf"] == pytest.approx(r["s_per_s"] / r["c_erpf_s_per_s"])
        assert r["meets"] == meets_target(r)
        if r["mode"] == "offline":
            assert r["latency_s"] is None
            assert r["s_per_s"] == pytest.approx(r["whole_s"] / r["seconds"])
        else:
            med, p99, worst = r["latency_s"]
            assert 0 < med <= p99 <= worst
            # the steady part's mean per-sample time is at most the slowest sample's
            assert r["s_per_s"] / 50 <= worst * (1 + 1e-9)


def test_offline_is_measured_at_two_lengths(rows):
    (off,) = [r for r in rows if r["mode"] == "offline"]
    short, whole = off["lengths"]
    assert short["samples"] == whole["samples"] // 2 and whole["samples"] == off["samples"]
    assert short["peak_MiB"] > 0 and whole["peak_MiB"] == off["peak_MiB"]


def test_the_table_prints_a_verdict_per_mode(rows):
    lines = []
    print_recommended(rows, lines.append)
    for r in rows:
        opts = "".join(f", {k}={v}" for k, v in r["options"].items())
        (line,) = [x for x in lines if x.startswith(r["mode"] + " ")
                   and f"{r['method']} ({r['transition']}){opts}  " in x]
        assert ("✓" in line) == r["meets"] and ("✗" in line) != r["meets"]
    assert any("at 2 s / 4 s of recording" in x for x in lines)


def test_meets_target_needs_both_the_cost_and_the_online_p99():
    t = TARGETS["online"]
    row = {"mode": "online", "s_per_s": t["s_per_s"] / 2, "latency_s": (0.0, t["p99_s"] / 2, 1.0)}
    assert meets_target(row)
    assert not meets_target(dict(row, latency_s=(0.0, t["p99_s"] * 2, 1.0)))
    assert not meets_target(dict(row, s_per_s=t["s_per_s"] * 2))


def test_a_stream_shorter_than_its_settling_time_is_refused():
    model = LimbModel.preset("I2A")
    t = np.arange(10) / 50.0
    with pytest.raises(ValueError, match="no sample"):
        mode_figures(model, t, np.zeros((10, len(model.channels))), "online", settle_s=1.0)


def test_the_fleet_benchmarks_human_wearers_are_arm_motion_read_by_i2a(tmp_path):
    """benchmarks/fleet.py --motion human: each wearer a recording CSV of I2A channels at
    50 Hz, moving, each wearer's different (another subject, another seed); the same seeds
    give the same bytes."""
    from benchmarks.fleet import make_fleet
    from limbkin.api import read_recording

    runs = []
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        runs.append(make_fleet(tmp_path / name, 2, 0.5, "human"))
    assert [p.read_bytes() for p in runs[0]] == [p.read_bytes() for p in runs[1]]
    recs = [read_recording(p, "I2A") for p in runs[0]]
    for r in recs:
        assert len(r.time) == 1500 and np.allclose(np.diff(r.time), 0.02)
        assert np.all(np.isfinite(r.Z))
        # the forearm's accelerometer reads about g; the arm's motion moves its readings
        assert np.median(np.linalg.norm(r.Z[:, :2], axis=1)) == pytest.approx(9.81, rel=0.15)
        assert np.std(r.Z[:, 0]) > 0.5
    assert not np.allclose(recs[0].Z, recs[1].Z)
