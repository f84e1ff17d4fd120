"""`limbkin features` end to end on a real `limbkin batch` output: written beside the
estimates (and to -o .parquet / .csv, the same table), the documented column order, the
same seed the same table, the batch folder still read as before, and bad input as one
message with exit status 2."""
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.dataset as ds
import pytest

from limbkin.cli.main import main
from limbkin.health.monitor import FLAG_BITS
from limbkin.simulate import protocol_states
from limbkin.summary.features import FOLDER, columns
from limbkin.summary.metrics import BENIGN_FLAGS, DEG

from helpers.batch_output import noisy, write_day

DOCS = Path(__file__).resolve().parents[2] / "docs" / "features.md"


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    """A tiny real batch output: 40 s of simulated reaching on I2A, estimated by c-ekf."""
    root = tmp_path_factory.mktemp("batch")
    rec = root / "ann.csv"
    assert main(["simulate", "--layout", "I2A", "--seed", "3", "--duration", "40", "--motion",
                 "reaching", "-o", str(rec)]) == 0
    out = root / "out"
    assert main(["batch", str(rec), "--layout", "I2A", "--method", "c-ekf", "--workers", "1",
                 "-o", str(out)]) == 0
    return out


def test_features_beside_the_estimates_and_as_one_table(batch, tmp_path, capsys):
    capsys.readouterr()
    assert main(["features", str(batch), "--draws", "4"]) == 0
    printed = capsys.readouterr().out
    assert printed.startswith("8 windows of 5 s every 5 s (method c-ekf layout I2A)")
    assert f"wrote {batch / FOLDER} (8 rows, " in printed
    part = batch / FOLDER / "wearer=ann" / "day=2000-01-01" / "part-0.parquet"
    beside = pd.read_parquet(part)
    meta = {"method": "c-ekf", "layout": "I2A"}
    assert list(beside.columns) == [c for c in columns(meta) if c not in ("wearer", "day")]
    assert main(["features", str(batch), "--draws", "4", "-o", str(tmp_path / "f.parquet")]) == 0
    assert main(["features", str(batch), "--draws", "4", "-o", str(tmp_path / "f.csv")]) == 0
    table = pd.read_parquet(tmp_path / "f.parquet")
    assert list(table.columns) == columns(meta)
    assert (table["wearer"] == "ann").all() and (table["day"] == "2000-01-01").all()
    pd.testing.assert_frame_equal(table.drop(columns=["wearer", "day"]), beside)
    csv = pd.read_csv(tmp_path / "f.csv", dtype={"day": str})
    assert list(csv.columns) == columns(meta)
    assert np.allclose(csv.select_dtypes("number"), table.select_dtypes("number"), equal_nan=True)
    # the same seed, the same table; rerunning replaces the folder and leaves nothing behind
    assert main(["features", str(batch), "--draws", "4"]) == 0
    pd.testing.assert_frame_equal(pd.read_parquet(part), beside)
    assert sorted(p.name for p in batch.iterdir()) == [FOLDER, "manifest.json", "wearer=ann"]
    # the windows are the estimate's own: window 0's mean is the mean of its first 5 s
    est = pd.read_parquet(next((batch / "wearer=ann" / "day=2000-01-01").glob("part-*.parquet")))
    first = est[est["time"] < est["time"].iloc[0] + 5.0 - 1e-9]
    bad = sum(FLAG_BITS[f] for f in FLAG_BITS if f not in BENIGN_FLAGS)
    conf = first[(first["phi1_sd"] <= 0.25) & (first["phi2_sd"] <= 0.25) & ((first["flags"] & bad) == 0)]
    assert len(first) == beside["n_samples"].iloc[0] == 250
    assert beside["n_confident"].iloc[0] == len(conf) > 125 and beside["valid"].all()
    assert beside["shoulder_mean_deg"].iloc[0] == pytest.approx(conf["phi1"].mean() / DEG)
    assert beside["shoulder_mean_deg_sd"].notna().all()
    # the batch folder reads as before: the summaries, and Arrow skips the _features folder
    assert main(["summarize", str(batch), "-o", str(tmp_path / "s.csv"), "--draws", "0"]) == 0
    files = ds.dataset(batch, format="parquet", partitioning="hive", exclude_invalid_files=True).files
    assert files and all(FOLDER not in f for f in files)


def test_every_column_is_documented():
    text = DOCS.read_text()
    documented = set(re.findall(r"`([a-z0-9_]+)`", text))
    missing = [c for c in columns({"method": 1, "layout": 1}) if c not in documented
               and not (c.endswith("_sd") and c[:-3] in documented)]
    assert not missing, missing


@pytest.fixture(scope="module")
def day():
    t, X = protocol_states(30.0, 50.0, np.random.default_rng(5), "reaching")
    E, S = noisy(X, [0.05, 0.05, 0.5, 0.05, 0.05, 0.5], np.random.default_rng(6))
    return t, E, S


@pytest.mark.parametrize("case", ["no folder", "missing column", "no valid window", "bad day",
                                  "bad suffix", "no output folder"])
def test_bad_input_is_one_message_and_exit_2(tmp_path, day, case, capsys):
    t, E, S = day
    out = tmp_path / "out"
    args = []
    if case == "no folder":
        expect = f"{out}: no such folder"
    elif case == "missing column":
        folder = write_day(out, "eve", "2024-03-01", t, E, S, drop=("alpha1_sd",))
        expect = f"{folder / 'part-0.parquet'}: missing column 'alpha1_sd'"
    elif case == "no valid window":
        write_day(out, "eve", "2024-03-01", t, E, np.full_like(S, 1.0))
        expect = "no window with enough confident samples"
    elif case == "bad day":
        write_day(out, "eve", "March-1", t, E, S, start="2024-03-01")
        expect = "day 'March-1' is not a date"
    elif case == "bad suffix":
        write_day(out, "eve", "2024-03-01", t, E, S)
        args = ["-o", str(tmp_path / "f.xlsx")]
        expect = "expected a .parquet or .csv file name"
    else:
        write_day(out, "eve", "2024-03-01", t, E, S)
        args = ["-o", str(tmp_path / "nope" / "f.csv")]
        expect = "does not exist"
    capsys.readouterr()
    assert main(["features", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("limbkin: error:") and expect in err, err
    assert len(err.strip().splitlines()) == 1, err
    assert not (out / FOLDER).exists()


def test_bad_input_from_the_shell_has_no_traceback(tmp_path, day):
    t, E, S = day
    folder = write_day(tmp_path / "out", "eve", "2024-03-01", t, E, S, drop=("alpha2",))
    p = subprocess.run([sys.executable, "-m", "limbkin", "features", str(tmp_path / "out")],
                       capture_output=True, text=True)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert p.stderr.strip() == (f"limbkin: error: {folder / 'part-0.parquet'}: missing column "
                                "'alpha2' (the features need the accelerations: alpha1, alpha2, "
                                "alpha1_sd, alpha2_sd)")
    p = subprocess.run([sys.executable, "-m", "limbkin", "features", str(tmp_path / "out"),
                        "--window", "0"], capture_output=True, text=True)
    assert p.returncode == 2 and "Traceback" not in p.stderr and "--window" in p.stderr
