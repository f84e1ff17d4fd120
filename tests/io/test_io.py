"""File formats: round trips, missing values carried and flagged, errors naming row/column."""
import numpy as np
import pytest

from limbkin.errors import InputError
from limbkin.io import read_recording, read_states, write_recording, write_truth

CH = ("acc21_x", "acc21_y", "acc22_x", "acc22_y")


def _write(tmp_path, text, name="r.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_recording_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    t = np.arange(20) * 0.02
    Z = rng.normal(size=(20, 4))
    write_recording(tmp_path / "r.csv", t, Z, CH)
    t2, Z2 = read_recording(tmp_path / "r.csv", CH)
    np.testing.assert_allclose(t2, t)
    np.testing.assert_allclose(Z2, Z, rtol=1e-8)


@pytest.mark.parametrize("start", [0.0, 1709535600.0])
def test_time_stamps_keep_microseconds_whatever_their_size(tmp_path, start):
    """A recording stamped in UNIX seconds (1.7e9 s) is written with the digits its time
    column needs: read back, every time stamp within 1 us and strictly increasing (with a
    fixed 9 digits, 1709535600.02 would be written as 1.7095356e+09); small times keep the
    9 digits."""
    t = start + np.arange(500) / 50.0 + 1.25e-4
    Z = np.random.default_rng(2).normal(size=(500, 4))
    p = tmp_path / "rec.csv"
    write_recording(p, t, Z, ["acc21_x", "acc21_y", "acc22_x", "acc22_y"])
    t2, Z2 = read_recording(p, ["acc21_x", "acc21_y", "acc22_x", "acc22_y"])
    assert np.all(np.diff(t2) > 0)
    np.testing.assert_allclose(t2, t, rtol=0, atol=1e-6)
    np.testing.assert_allclose(Z2, Z, rtol=1e-8)
    second = p.read_text().splitlines()[2].split(",")[0]
    assert len(second.replace(".", "").lstrip("0")) <= (9 if start == 0.0 else 17)


def test_columns_in_any_order_extra_columns_reported(tmp_path):
    p = _write(tmp_path, "time,acc22_y,acc22_x,temp,acc21_y,acc21_x\n0,4,3,20,2,1\n0.02,8,7,21,6,5\n")
    msgs = []
    t, Z = read_recording(p, CH, warn=msgs.append)
    np.testing.assert_array_equal(Z, [[1, 2, 3, 4], [5, 6, 7, 8]])
    assert any("temp" in m for m in msgs)


def test_missing_values_are_carried_as_nan_and_reported(tmp_path):
    p = _write(tmp_path, "time,acc21_x,acc21_y,acc22_x,acc22_y\n0,1,2,3,4\n0.02,,2,nan,4\n0.04,1,2,3,4\n")
    msgs = []
    t, Z = read_recording(p, CH, warn=msgs.append)
    assert len(t) == 3 and np.isnan(Z[1, 0]) and np.isnan(Z[1, 2]) and not np.isnan(Z[1, 1])
    assert any("2 missing values in 1 rows" in m for m in msgs)


@pytest.mark.parametrize("text, expect", [
    ("time,acc21_x,acc21_y,acc22_x,acc22_y\n0,1,2,3,4\n0.02,1,abc,3,4\n", "row 3, column 'acc21_y'"),
    ("time,acc21_x,acc21_y,acc22_x\n0,1,2,3\n", "column 'acc22_y' missing"),
    ("t,acc21_x,acc21_y,acc22_x,acc22_y\n0,1,2,3,4\n", "first column must be 'time'"),
    ("time,acc21_x,acc21_y,acc22_x,acc22_y\n0,1,2,3,4\n0,1,2,3,4\n", "row 3, column 'time': time must increase"),
    ("time,acc21_x,acc21_y,acc22_x,acc22_y\n0,1,2,3,4\n,1,2,3,4\n", "row 3, column 'time': value missing"),
    ("time,acc21_x,acc21_y,acc22_x,acc22_y\n0,1,2,3,inf\n", "expected a finite number"),
    ("time,acc21_x,acc21_y,acc22_x,acc22_y\n", "no data rows"),
    ("", "empty"),
    ("time,acc21_x,acc21_x,acc22_x,acc22_y\n0,1,2,3,4\n", "more than once"),
])
def test_bad_recordings_name_file_row_and_column(tmp_path, text, expect):
    p = _write(tmp_path, text)
    with pytest.raises(InputError) as e:
        read_recording(p, CH, warn=lambda m: None)
    assert expect in str(e.value) and str(p) in str(e.value)


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="file not found"):
        read_recording(tmp_path / "nope.csv", CH)


def test_truth_round_trip(tmp_path):
    X = np.random.default_rng(1).normal(size=(5, 6))
    write_truth(tmp_path / "t.csv", np.arange(5.0), X)
    t, X2, sd = read_states(tmp_path / "t.csv", with_sd=True)
    np.testing.assert_allclose(X2, X, rtol=1e-8)
    assert sd is None


def test_opensim_mot_export_round_trip(tmp_path):
    from limbkin.cli.main import main
    from limbkin.io import read_mot

    t = np.arange(5) * 0.02
    X = np.zeros((5, 6))
    X[:, 0] = [0.0, 0.1, np.pi / 2, -0.5, np.nan]
    X[:, 3] = [0.0, 1.0, np.pi / 4, 0.2, 0.3]
    write_truth(tmp_path / "t.csv", t, X)
    assert main(["export", str(tmp_path / "t.csv"), "--side", "l", "-o", str(tmp_path / "m.mot")]) == 0
    text = (tmp_path / "m.mot").read_text().splitlines()
    assert text[1:6] == ["version=1", "nRows=5", "nColumns=3", "inDegrees=yes", "endheader"]
    labels, values, deg = read_mot(tmp_path / "m.mot")
    assert labels == ["time", "arm_flex_l", "elbow_flex_l"] and deg
    np.testing.assert_allclose(values[:, 0], t)
    np.testing.assert_allclose(values[:4, 1], [0.0, 5.72957795, 90.0, -28.64788976], atol=1e-7)
    np.testing.assert_allclose(values[:, 2], np.degrees(X[:, 3]), atol=1e-7)
    assert np.isnan(values[4, 1])
