"""Raw exports read through a layout's declared mapping (synthetic files built here)."""
import json

import numpy as np
import pytest

from limbkin.cli.main import main
from limbkin.errors import InputError
from limbkin.io import read_recording
from limbkin.io.raw import G0, format_from_toml, read_raw
from limbkin.model import LimbModel
from limbkin.simulate import simulate

LAYOUT = """
upper_length = 0.30
[recording]
delimiter = ";"
header_rows = 2
time_column = 1
time_unit = "ms"
{rate}
[[sensors]]
name = "wrist"
type = "accelerometer"
segment = "forearm"
distance = 0.25
noise_var = 0.0036
columns = ["AY", 3]
signs = [-1, 1]
unit = "g"
tilt = {tilt}
[[sensors]]
name = "gyr"
type = "gyroscope"
segment = "forearm"
noise_var = 2.2e-5
columns = ["GZ"]
unit = "deg/s"
"""


def write_raw(path, t_ms, cols, header):
    lines = ["an export; with a title line;;;;", ";".join(header) + ";"]
    for row in zip(t_ms, *cols):
        lines.append(";".join("" if not np.isfinite(v) else f"{v:.10g}" for v in row) + ";")
    path.write_text("\n".join(lines) + "\n")


def synthetic(tmp_path, tilt=0.3, rate=""):
    """Model-frame truth -> a raw file with tilt, sign flip, units g and deg/s, extra columns."""
    lay = tmp_path / "raw.toml"
    lay.write_text(LAYOUT.format(tilt=tilt, rate=rate))
    model = LimbModel.load(lay)
    rec = simulate(model, 6.0, 50.0, 3)
    f = rec.Z[:, :2]                       # model frame, m/s^2
    c, s = np.cos(tilt), np.sin(tilt)      # sensor frame = R(-tilt) f
    m = np.column_stack([c * f[:, 0] + s * f[:, 1], -s * f[:, 0] + c * f[:, 1]])
    # columns: T (ms) | AY: the sensor's x with its sign flipped, in g | Y3: y, in g | GZ (deg/s)
    raw = tmp_path / "raw.csv"
    write_raw(raw, rec.time * 1000, [-m[:, 0] / G0, m[:, 1] / G0, np.degrees(rec.Z[:, 2])],
              header=("T", "AY", "Y3", "GZ"))
    return lay, model, rec, raw


def test_mapping_recovers_the_model_readings(tmp_path):
    lay, model, rec, raw = synthetic(tmp_path)
    fmt = format_from_toml(lay)
    t, Z, reports = read_raw(raw, fmt, model, warn=lambda m: None)
    np.testing.assert_allclose(t, rec.time, atol=1e-9)
    np.testing.assert_allclose(Z, rec.Z, rtol=1e-7, atol=1e-7)
    assert reports == {"wrist": None, "gyr": None}


def test_resampling_from_sample_and_hold(tmp_path):
    lay, model, rec, raw = synthetic(tmp_path, tilt=0.0, rate="rate = 50")
    # the same data held on a 4x faster irregular clock: rows repeat until a new sample
    rng = np.random.default_rng(1)
    t_fast = np.cumsum(rng.uniform(0.0045, 0.0055, 1150))
    k = np.searchsorted(rec.time, t_fast, side="right") - 1
    text = raw.read_text().splitlines()
    rows = text[2:]
    write_lines = text[:2] + [f"{t_fast[i] * 1000:.6f};" + rows[k[i]].split(";", 1)[1] for i in range(len(t_fast))]
    raw.write_text("\n".join(write_lines) + "\n")
    t, Z, reports = read_raw(raw, format_from_toml(lay), model, warn=lambda m: None)
    assert reports["wrist"].median_interval_s == pytest.approx(0.02, abs=0.003)
    ok = np.isfinite(Z).all(axis=1)
    assert ok.mean() > 0.95
    # the grid value lies between the held sample and the next one (first-appearance timing)
    truth_at = np.column_stack([np.interp(t, rec.time, rec.Z[:, j]) for j in range(3)])
    err = np.abs(Z[ok] - truth_at[ok])
    assert np.median(err[:, 0]) < 0.2


def test_unit_contradiction_is_warned(tmp_path):
    lay, model, rec, raw = synthetic(tmp_path, tilt=0.0)
    lay.write_text(lay.read_text().replace('unit = "g"', 'unit = "m/s^2"'))
    msgs = []
    read_raw(raw, format_from_toml(lay), model, warn=msgs.append)
    assert any("looks like a reading in g" in m for m in msgs)


@pytest.mark.parametrize("edit, expect", [
    (('unit = "g"', 'unit = "furlong"'), "sensors[0].unit"),
    (('columns = ["GZ"]', 'columns = ["GZ", 5]'), "sensors[1].columns"),
    (('time_unit = "ms"', 'time_unit = "min"'), "recording.time_unit"),
    (('delimiter = ";"', 'delimiter = ";;"'), "recording.delimiter"),
    (('signs = [-1, 1]', 'signs = [-2, 1]'), "sensors[0].signs"),
    (('header_rows = 2', 'header_rows = 2\ncolour = 1'), "unknown key 'colour'"),
])
def test_mapping_errors_name_the_key(tmp_path, edit, expect):
    lay = tmp_path / "l.toml"
    lay.write_text(LAYOUT.format(tilt=0.0, rate="").replace(*edit))
    with pytest.raises(InputError, match=expect.replace("[", r"\[").replace("]", r"\]")):
        format_from_toml(lay)


def test_missing_column_and_bad_cell_are_reported(tmp_path):
    lay, model, rec, raw = synthetic(tmp_path, tilt=0.0)
    bad = lay.read_text().replace('columns = ["GZ"]', 'columns = ["GYRO"]')
    lay.write_text(bad)
    with pytest.raises(InputError, match="no column named 'GYRO'"):
        read_raw(raw, format_from_toml(lay), model, warn=lambda m: None)
    lines = raw.read_text().splitlines()
    lines[10] = lines[10].replace(lines[10].split(";")[2], "oops", 1)
    raw.write_text("\n".join(lines) + "\n")
    lay.write_text(bad.replace('"GYRO"', '"GZ"'))
    with pytest.raises(InputError, match="row 11, column 3"):
        read_raw(raw, format_from_toml(lay), model, warn=lambda m: None)


def test_convert_and_estimate_take_raw_files(tmp_path):
    lay, model, rec, raw = synthetic(tmp_path)
    out, rep = tmp_path / "rec.csv", tmp_path / "rep.json"
    lay.write_text(lay.read_text().replace("time_unit", "rate = 50\ntime_unit"))
    assert main(["convert", str(raw), "--layout", str(lay), "-o", str(out), "--report", str(rep)]) == 0
    t, Z = read_recording(out, model.channels)
    assert len(t) == len(rec.time) and json.loads(rep.read_text())["sensors"]["wrist"]["samples"] > 250
    assert main(["estimate", str(raw), "--layout", str(lay), "--particles", "200",
                 "-o", str(tmp_path / "est.csv")]) == 0


def test_a_converted_recording_is_read_as_such_with_the_mapping_layout(tmp_path):
    lay, model, rec, raw = synthetic(tmp_path, tilt=0.1)
    out = tmp_path / "rec.csv"
    assert main(["convert", str(raw), "--layout", str(lay), "-o", str(out)]) == 0
    assert main(["estimate", str(out), "--layout", str(lay), "--particles", "100",
                 "-o", str(tmp_path / "est.csv")]) == 0


def test_bids_motion_tsv_as_input(tmp_path):
    import pandas as pd

    m = LimbModel.preset("I2A")
    rec = simulate(m, 4.0, 50.0, 2)
    cols = {"wrist_ACC_x": -rec.Z[:, 2] / G0, "wrist_ACC_y": rec.Z[:, 3] / G0, "wrist_ACC_z": 0.0}
    tsv = tmp_path / "sub-01_task-t_tracksys-imu_motion.tsv"
    pd.DataFrame(cols).to_csv(tsv, sep="\t", index=False)
    (tmp_path / "sub-01_task-t_tracksys-imu_motion.json").write_text('{"SamplingFrequency": 50}')
    lay = tmp_path / "b.toml"
    lay.write_text('upper_length = 0.3\n[recording]\nformat = "bids"\n[[sensors]]\nname = "acc22"\n'
                   'type = "accelerometer"\nsegment = "forearm"\ndistance = 0.25\nnoise_var = 0.0036\n'
                   'columns = ["wrist_ACC_x", "wrist_ACC_y"]\nsigns = [-1, 1]\nunit = "g"\n')
    model = LimbModel.load(lay)
    t, Z, _ = read_raw(tsv, format_from_toml(lay), model, warn=lambda s: None)
    np.testing.assert_allclose(t, rec.time, atol=1e-12)
    np.testing.assert_allclose(Z, rec.Z[:, 2:4], rtol=1e-7, atol=1e-7)
    lay.write_text(lay.read_text().replace('format = "bids"', 'format = "bids"\ntime_column = 1'))
    with pytest.raises(InputError, match="not used with format = 'bids'"):
        format_from_toml(lay)


def test_merge_puts_two_sensors_on_one_time_base(tmp_path):
    from limbkin.io import write_recording

    m = LimbModel.preset("DA")
    rec = simulate(m, 5.0, 50.0, 1)
    write_recording(tmp_path / "a.csv", rec.time, rec.Z[:, :2], m.channels[:2])
    t2 = rec.time + 0.004                       # the other IMU's clock, 4 ms later
    Z2 = np.column_stack([np.interp(t2, rec.time, rec.Z[:, k]) for k in (2, 3)])
    write_recording(tmp_path / "b.csv", t2, Z2, m.channels[2:])
    assert main(["merge", str(tmp_path / "a.csv"), str(tmp_path / "b.csv"), "-o", str(tmp_path / "m.csv")]) == 0
    t, Z = read_recording(tmp_path / "m.csv", m.channels)
    np.testing.assert_allclose(t, rec.time)
    ok = np.isfinite(Z).all(axis=1)
    assert ok[1:].all() and not ok[0]          # before b's first sample: missing, flagged
    np.testing.assert_allclose(Z[1:], rec.Z[1:], atol=0.5)
