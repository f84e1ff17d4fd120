"""The command line end to end: the README's commands, and errors without tracebacks."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from limbkin.cli.main import main


def product(method, model, time, Z, **kw):
    """The answers of the product path (limbkin.estimate: health checks included), which is
    what `limbkin estimate` writes, for ``method`` on ``model``."""
    import limbkin

    return limbkin.estimate(limbkin.Recording(time, Z, model), "offline", method=method,
                            transition="layout", **kw)


def run(*args):
    return subprocess.run([sys.executable, "-m", "limbkin", *map(str, args)], capture_output=True, text=True)


def test_simulate_estimate_evaluate_plot(tmp_path):
    rec, truth, est, fig = (tmp_path / n for n in ("rec.csv", "truth.csv", "est.csv", "fig.png"))
    assert main(["simulate", "--layout", "I2A", "--seed", "1", "--duration", "30", "-o", str(rec),
                 "--truth", str(truth)]) == 0
    assert main(["estimate", str(rec), "--layout", "I2A", "--method", "c-erpf", "--particles", "400",
                 "-o", str(est)]) == 0
    header = est.read_text().splitlines()[0].split(",")
    assert header[:7] == ["time", "phi1", "omega1", "alpha1", "phi2", "omega2", "alpha2"]
    assert header[7:13] == [f"{c}_sd" for c in header[1:7]] and "ess" in header
    p = run("evaluate", est, truth, "--json")
    assert p.returncode == 0, p.stderr
    scores = json.loads(p.stdout)
    assert set(scores) >= {"score", "rmse", "cover1", "cover2"}
    assert scores["score"]["omega2"] < 0.2   # it tracks the forearm
    assert main(["plot", str(est), "--truth", str(truth), "-o", str(fig)]) == 0
    assert fig.stat().st_size > 10_000 and fig.read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize("method", ["ekf", "c-ekf", "erpf", "bootstrap"])
def test_every_method_and_init_from(tmp_path, method):
    rec, truth, est = (tmp_path / n for n in ("rec.csv", "truth.csv", "est.csv"))
    main(["simulate", "--layout", "IAG", "--duration", "5", "-o", str(rec), "--truth", str(truth)])
    from limbkin.registry import METHODS

    particles = ["--particles", "200"] if METHODS[method].default_particles else []
    assert main(["estimate", str(rec), "--layout", "IAG", "--method", method, *particles,
                 "--init-from", str(truth), "-o", str(est)]) == 0
    rows = est.read_text().splitlines()
    assert len(rows) == 251


def test_custom_layout_file(tmp_path):
    lay = tmp_path / "wrist.toml"
    lay.write_text('upper_length = 0.28\n[[sensors]]\nname = "w"\ntype = "accelerometer"\n'
                   'segment = "forearm"\ndistance = 0.2\nnoise_var = 0.0036\n')
    rec, est = tmp_path / "rec.csv", tmp_path / "est.csv"
    assert main(["simulate", "--layout", str(lay), "--duration", "4", "-o", str(rec)]) == 0
    assert rec.read_text().splitlines()[0] == "time,w_x,w_y"
    assert main(["estimate", str(rec), "--layout", str(lay), "--particles", "100", "-o", str(est)]) == 0


@pytest.mark.parametrize("args, expect", [
    (["estimate", "missing.csv", "-o", "x.csv"], "missing.csv: file not found"),
    (["estimate", "REC", "--method", "ukf", "-o", "x.csv"], "unknown method 'ukf'"),
    (["estimate", "REC", "--layout", "DA", "-o", "x.csv"], "column 'acc12_x' missing"),
    (["estimate", "REC", "--layout", "nope.toml", "-o", "x.csv"], "nope.toml: layout file not found"),
    (["estimate", "REC", "-o", "no/such/dir/x.csv"], "does not exist"),
    (["simulate", "--layout", "XYZ", "-o", "x.csv"], "unknown layout 'XYZ'"),
])
def test_user_errors_give_one_line_and_status_2(tmp_path, args, expect):
    rec = tmp_path / "rec.csv"
    main(["simulate", "--duration", "3", "-o", str(rec)])
    args = [str(rec) if a == "REC" else a for a in args]
    p = subprocess.run([sys.executable, "-m", "limbkin", *args], capture_output=True, text=True, cwd=tmp_path)
    assert p.returncode == 2
    assert expect in p.stderr and "Traceback" not in p.stderr
    assert p.stderr.strip().count("\n") == 0


def test_help_explains_units_and_conventions():
    for cmd in ("simulate", "estimate", "evaluate", "reproduce", "plot"):
        p = run(cmd, "--help")
        assert p.returncode == 0
        assert "rad/s" in p.stdout and "specific force" in p.stdout


def test_evaluate_rejects_mismatched_time_stamps(tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    hdr = "time,phi1,omega1,alpha1,phi2,omega2,alpha2\n"
    a.write_text(hdr + "0,0,0,0,0,0,0\n0.5,0,0,0,0,0,0\n")
    b.write_text(hdr + "0,0,0,0,0,0,0\n0.02,0,0,0,0,0,0\n")
    p = run("evaluate", a, b)
    assert p.returncode == 2 and "row 3" in p.stderr


def test_bench_prints_the_figures():
    root = Path(__file__).resolve().parents[2]
    p = subprocess.run([sys.executable, "benchmarks/bench.py", "--quick"], capture_output=True, text=True,
                       cwd=root)
    assert p.returncode == 0, p.stderr
    for key in ("particle-steps/s", "numba", "numpy", "speed-up", "wearers", "online step", "EKF",
                "lag-smoother", "refit-filter", "refit-pool", "x refit-filter's", "wearers per core", "roofline",
                "multiply-adds/s"):
        assert key in p.stdout


def test_calibrate_command_recovers_a_misplaced_sensor(tmp_path):
    import tomllib

    from limbkin.io import write_recording
    from limbkin.model import LimbModel, Sensor
    from limbkin.simulate import simulate

    true = LimbModel(sensors=(Sensor("acc21", "accelerometer", "forearm", 0.1, 0.0036),
                              Sensor("acc22", "accelerometer", "forearm", 0.3, 0.0036)), name="t")
    rec = simulate(true, 30.0, 50.0, seed=4)
    write_recording(tmp_path / "rec.csv", rec.time, rec.Z, rec.channels)
    main(["simulate", "--duration", "30", "--seed", "4", "-o", str(tmp_path / "x.csv"),
          "--truth", str(tmp_path / "truth.csv")])
    out = tmp_path / "cal.toml"
    assert main(["calibrate", str(tmp_path / "rec.csv"), "--layout", "I2A", "--reference",
                 str(tmp_path / "truth.csv"), "-o", str(out)]) == 0
    doc = tomllib.loads(out.read_text())
    assert abs(doc["sensors"][1]["distance"] - 0.3) < 0.01
    assert main(["estimate", str(tmp_path / "rec.csv"), "--layout", str(out), "--particles", "200",
                 "-o", str(tmp_path / "est.csv")]) == 0


def test_rbpf_with_the_human_transition_and_regime_columns(tmp_path):
    rec, truth, est = (tmp_path / n for n in ("rec.csv", "truth.csv", "est.csv"))
    assert main(["simulate", "--motion", "reaching", "--duration", "4", "--seed", "2", "-o", str(rec),
                 "--truth", str(truth)]) == 0
    assert main(["estimate", str(rec), "--method", "rbpf", "--transition", "human", "--particles", "64",
                 "-o", str(est)]) == 0
    header = est.read_text().splitlines()[0].split(",")
    assert "minor_mode" in header and "p_regime2_forearm" in header
    assert main(["estimate", str(rec), "--method", "map-smoother", "--transition", "human",
                 "--particles", "32", "-o", str(est)]) == 0
    header = est.read_text().splitlines()[0].split(",")
    assert "minor_mode" in header and "phi1_sd" in header
    p = run("estimate", rec, "--method", "rbpf-smoother", "--transition", "walking", "-o", est)
    assert p.returncode == 2 and "invalid choice" in p.stderr


def test_lag_smoother_from_the_command_line_answers_every_sample(tmp_path):
    rec, truth, est = (tmp_path / n for n in ("rec.csv", "truth.csv", "est.csv"))
    assert main(["simulate", "--motion", "sinusoidal", "--duration", "6", "--seed", "2", "-o", str(rec),
                 "--truth", str(truth)]) == 0
    assert main(["estimate", str(rec), "--method", "lag-smoother", "--transition", "human",
                 "--lag", "1", "-o", str(est)]) == 0
    rows = est.read_text().splitlines()
    assert len(rows) == len(rec.read_text().splitlines()) and "minor_mode" in rows[0]
    p = run("estimate", rec, "--method", "lag-smoother", "--lag=-1", "-o", est)
    assert p.returncode == 2 and "--lag" in p.stderr


def test_fit_passes_from_the_command_line(tmp_path):
    """--fit-passes reaches the lagged and online methods: lag-smoother writes the same
    answers as without it (to the CSV's digits), refit-pool other answers for every
    sample; a negative count is a user error naming the option."""
    rec, truth = tmp_path / "rec.csv", tmp_path / "truth.csv"
    assert main(["simulate", "--motion", "reaching", "--duration", "8", "--seed", "3", "-o", str(rec),
                 "--truth", str(truth)]) == 0
    out = {}
    for mode in ("lagged", "online"):
        for extra in ([], ["--fit-passes", "3"]):
            est = tmp_path / f"{mode}{len(extra)}.csv"
            assert main(["estimate", str(rec), "--mode", mode, "--every", "0.5", *extra,
                         "-o", str(est)]) == 0
            out[mode, bool(extra)] = est.read_text()
    assert out["lagged", True] == out["lagged", False]
    assert out["online", True] != out["online", False]
    assert len(out["online", True].splitlines()) == len(rec.read_text().splitlines())
    p = run("estimate", rec, "--mode", "lagged", "--fit-passes", "-1", "-o", tmp_path / "x.csv")
    assert p.returncode == 2 and "--fit-passes" in p.stderr


def test_refit_filter_from_the_command_line_takes_every(tmp_path):
    """--method refit-filter answers every sample; --every reaches it (the answers equal
    the estimator's with that every_s and differ from the default's); --every 0 is a user
    error (exit 2, the option named)."""
    from limbkin.estimators import estimate
    from limbkin.io.csvfiles import read_recording, read_states
    from limbkin.model import LimbModel, with_regimes
    from limbkin.model.regimes import HUMAN
    rec, truth, est = (tmp_path / n for n in ("rec.csv", "truth.csv", "est.csv"))
    assert main(["simulate", "--motion", "reaching", "--duration", "6", "--seed", "2", "-o", str(rec),
                 "--truth", str(truth)]) == 0
    assert main(["estimate", str(rec), "--method", "refit-filter", "--transition", "human",
                 "--every", "1", "-o", str(est)]) == 0
    got = read_states(est)[1]
    time, Z = read_recording(rec, LimbModel.preset("I2A").channels)
    human = with_regimes(LimbModel.preset("I2A"), HUMAN)
    assert got.shape == (len(time), 6)
    np.testing.assert_allclose(got, product("refit-filter", human, time, Z, every_s=1.0).mean,
                               atol=1e-5)
    assert np.max(np.abs(got - estimate("refit-filter", human, time, Z).mean)) > 1e-3
    p = run("estimate", rec, "--method", "refit-filter", "--every", "0", "-o", est)
    assert p.returncode == 2 and "--every" in p.stderr


@pytest.mark.parametrize("method", ["map-smoother", "lag-smoother"])
def test_regime_rounds_reach_the_smoothers_from_the_command_line(tmp_path, method):
    """--regime-rounds 0 turns the regime refinement off: the answers then equal the
    estimator's with regime_rounds=0 and differ from the default's; a negative count is a
    user error (exit 2, the option named)."""
    from limbkin.estimators import estimate
    from limbkin.io.csvfiles import read_recording, read_states
    from limbkin.model import LimbModel, with_regimes
    from limbkin.model.regimes import HUMAN
    rec, truth, est = (tmp_path / n for n in ("rec.csv", "truth.csv", "est.csv"))
    assert main(["simulate", "--motion", "reaching", "--duration", "8", "--seed", "3", "-o", str(rec),
                 "--truth", str(truth)]) == 0
    assert main(["estimate", str(rec), "--method", method, "--transition", "human",
                 "--regime-rounds", "0", "-o", str(est)]) == 0
    got = read_states(est)[1]
    time, Z = read_recording(rec, LimbModel.preset("I2A").channels)
    human = with_regimes(LimbModel.preset("I2A"), HUMAN)
    off = estimate(method, human, time, Z, regime_rounds=0)
    on = estimate(method, human, time, Z)
    np.testing.assert_allclose(got, off.mean, atol=1e-5)
    assert np.max(np.abs(on.mean - off.mean)) > 1e-3
    p = run("estimate", rec, "--method", method, "--regime-rounds=-1", "-o", est)
    assert p.returncode == 2 and "--regime-rounds" in p.stderr


def test_calibrate_fit_q_writes_the_fitted_transition(tmp_path):
    rec, truth, out = (tmp_path / n for n in ("rec.csv", "truth.csv", "cal.toml"))
    main(["simulate", "--motion", "reaching", "--duration", "10", "-o", str(rec), "--truth", str(truth)])
    p = run("calibrate", rec, "--layout", "I2A", "--reference", truth, "--fit-q", "-o", out)
    assert p.returncode == 0, p.stderr
    import tomllib

    q = tomllib.loads(out.read_text())["transition"]["q"]
    assert len(q) == 6 and q[0] < 1e-6   # angles: far tighter than the paper's 1e-4
    p = run("calibrate", rec, "--layout", "I2A", "--fit-q", "-o", out)
    assert p.returncode == 2 and "--fit-q needs --reference" in p.stderr and "Traceback" not in p.stderr


def test_calibrate_fit_posture_writes_a_prior_the_estimators_read(tmp_path):
    rec, truth, out, est = (tmp_path / n for n in ("rec.csv", "truth.csv", "cal.toml", "est.csv"))
    main(["simulate", "--motion", "reaching", "--duration", "6", "-o", str(rec), "--truth", str(truth)])
    p = run("calibrate", rec, "--layout", "I2A", "--reference", truth, "--fit-posture", "-o", out)
    assert p.returncode == 0, p.stderr
    import tomllib

    from limbkin.io import read_states
    from limbkin.model import LimbModel

    post = tomllib.loads(out.read_text())["posture"]
    _, X, _ = read_states(truth)
    # the written prior is the reference's angles' circular mean and sd about it
    A = X[:, [0, 3]]
    mu = np.arctan2(np.sin(A).mean(axis=0), np.cos(A).mean(axis=0))
    np.testing.assert_allclose(post["mean"], mu, atol=1e-9)
    np.testing.assert_allclose(post["sd"], np.sqrt(((A - mu) ** 2).mean(axis=0)), rtol=1e-9)
    assert LimbModel.load(out).posture is not None
    assert main(["estimate", str(rec), "--layout", str(out), "--method", "map-smoother",
                 "--particles", "16", "-o", str(est)]) == 0
    p = run("estimate", rec, "--layout", out, "--method", "ekf", "-o", est)
    assert p.returncode == 0 and "ekf does not use the layout's posture prior" in p.stderr
    p = run("calibrate", rec, "--layout", "I2A", "--fit-posture", "-o", out)
    assert p.returncode == 2 and "--fit-posture needs --reference" in p.stderr and "Traceback" not in p.stderr


def test_reproduce_rejects_unknown_rows():
    p = run("reproduce", "--table", "5", "--runs", "1", "--methods", "c-erpf,rbpf+walking")
    assert p.returncode == 2 and "rbpf+walking" in p.stderr and "Traceback" not in p.stderr


def test_reproduce_passes_the_lag_to_the_lag_smoother_rows(tmp_path, capsys):
    """`reproduce --lag 0` scores the lag smoother answering within a second: the same as
    running that estimator with lag_s = 0 on the run's recording, not the default 2 s."""
    from limbkin.estimators import estimate
    from limbkin.metrics import evaluate
    from limbkin.model import LimbModel, with_regimes
    from limbkin.model.regimes import HUMAN
    from limbkin.simulate import simulate

    out = tmp_path / "r.json"
    assert main(["reproduce", "--table", "5", "--runs", "1", "--duration", "8", "--workers", "1",
                 "--motion", "reaching", "--methods", "lag-smoother+human", "--lag", "0",
                 "--json", str(out)]) == 0
    assert "at least 0 s after it" in capsys.readouterr().out
    got = json.loads(out.read_text())["lag-smoother+human"]["runs"][0]["score"]["phi1"]
    sensors = LimbModel.preset("I2A")
    rec = simulate(sensors, 8.0, 50.0, seed=0, motion="reaching")
    scores = {lag: evaluate(estimate("lag-smoother", with_regimes(sensors, HUMAN), rec.time, rec.Z,
                                     x0=rec.truth[0], lag_s=lag).mean, rec.truth)["score"]["phi1"]
              for lag in (0.0, 2.0)}
    assert got == scores[0.0] and scores[0.0] != scores[2.0]


def test_the_velocity_reverting_transition_from_the_command_line(tmp_path):
    """--transition human-reverting reaches the estimator (refit-filter's answers equal the
    estimator's on that model and differ from human's) and reproduce's rows; the particle
    filters refuse it with one message naming kappa (exit 2, no traceback)."""
    from limbkin.estimators import estimate
    from limbkin.io.csvfiles import read_recording, read_states
    from limbkin.model import LimbModel, with_regimes
    from limbkin.model.regimes import HUMAN, HUMAN_REVERTING
    rec, truth, est = (tmp_path / n for n in ("rec.csv", "truth.csv", "est.csv"))
    assert main(["simulate", "--motion", "sinusoidal", "--duration", "4", "--seed", "2", "-o", str(rec),
                 "--truth", str(truth)]) == 0
    assert main(["estimate", str(rec), "--method", "refit-filter", "--transition", "human-reverting",
                 "-o", str(est)]) == 0
    got = read_states(est)[1]
    time, Z = read_recording(rec, LimbModel.preset("I2A").channels)
    sensors = LimbModel.preset("I2A")
    np.testing.assert_allclose(got, product("refit-filter", with_regimes(sensors, HUMAN_REVERTING),
                                            time, Z).mean, atol=1e-5)
    assert np.max(np.abs(got - estimate("refit-filter", with_regimes(sensors, HUMAN), time, Z).mean)) > 1e-3
    # refit-rbpf by name, with its particle count and seed, and the RBPF's regime columns
    assert main(["estimate", str(rec), "--method", "refit-rbpf", "--transition", "human-reverting",
                 "--particles", "32", "--seed", "5", "-o", str(est)]) == 0
    np.testing.assert_allclose(read_states(est)[1], product(
        "refit-rbpf", with_regimes(sensors, HUMAN_REVERTING), time, Z, n_particles=32, seed=5).mean, atol=1e-5)
    assert "p_regime0_upper" in est.read_text().splitlines()[0]
    # refit-pool likewise (its answers differ from refit-rbpf's: the pool with refit-filter's)
    rb = read_states(est)[1]
    assert main(["estimate", str(rec), "--method", "refit-pool", "--transition", "human-reverting",
                 "--particles", "32", "--seed", "5", "-o", str(est)]) == 0
    np.testing.assert_allclose(read_states(est)[1], product(
        "refit-pool", with_regimes(sensors, HUMAN_REVERTING), time, Z, n_particles=32, seed=5).mean, atol=1e-5)
    assert np.max(np.abs(read_states(est)[1] - rb)) > 1e-4
    p = run("estimate", rec, "--method", "c-erpf", "--transition", "human-reverting", "--particles", "64",
            "-o", est)
    assert p.returncode == 2 and "'c-erpf' does not take transition 'human-reverting'" in p.stderr
    assert "Traceback" not in p.stderr
    out = tmp_path / "r.json"
    assert main(["reproduce", "--table", "5", "--runs", "1", "--duration", "4", "--workers", "1",
                 "--motion", "sinusoidal", "--methods", "c-ekf+human-reverting", "--json", str(out)]) == 0
    assert "c-ekf+human-reverting" in json.loads(out.read_text())
