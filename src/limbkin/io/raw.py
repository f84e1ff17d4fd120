"""Raw recordings (other systems' CSV/TSV exports) read through a mapping declared in the
layout file -- never guessed.

The layout TOML may carry, besides the model (see :mod:`limbkin.model.limb`):

.. code-block:: toml

    [recording]                 # how to read a raw file
    format = "table"            # or "bids": a BIDS *_motion.tsv (tab-separated, one header
                                # line, time from the SamplingFrequency of its JSON)
    delimiter = ";"             # default ","; "\\t" for TSV
    header_rows = 2             # lines before the data (default 1)
    time_column = 1             # 1-based column number, or a header name of the last header line
    time_unit = "s"             # "s" (default), "ms" or "us"
    rate = 50                   # optional: resample every sensor onto a uniform grid (Hz),
                                # from its real update instants (sample-and-hold detection)
    max_gap = 0.1               # optional, s: grid points farther from a real sample are
                                # missing (default 2.5 / rate)

    [[sensors]]
    name = "acc2"
    type = "accelerometer"
    segment = "forearm"
    distance = 0.2
    noise_var = 0.0036
    columns = [6, 7]            # the columns of the sensor's in-plane x and y axes (numbers
                                # or header names); gyroscopes: one column
    signs = [1, -1]             # optional: multiply each column first (default 1)
    unit = "m/s^2"              # "m/s^2" or "g" (accelerometers), "rad/s" or "deg/s" (gyros)
    tilt = 0.0                  # optional, rad: angle from the segment's x axis to the
                                # sensor's x axis in the motion plane (positive towards y);
                                # readings are rotated by it into the model's axes

Conversions: 1 g = 9.80665 m/s^2; deg/s * pi / 180.  A warning is printed when the data
contradict the declared unit (an accelerometer's median magnitude near 1 while declared
m/s^2, near 9.8 while declared g).  Nothing is dropped: invalid cells become missing values
(carried through and flagged), and a per-sensor summary of what was read and repaired is
returned (and printed / saved by the command line).
"""
from __future__ import annotations

import math
import sys
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..model.kinematics import rotate
from .csvfiles import (READING_LIMIT, TIME_LIMIT, check_increasing, check_range, is_blank,
                       parse_numbers, read_rows)
from .resample import to_uniform, uniform_grid

G0 = 9.80665
UNITS = {"accelerometer": {"m/s^2": 1.0, "g": G0}, "gyroscope": {"rad/s": 1.0, "deg/s": math.pi / 180}}
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6}
RECORDING_KEYS = {"format", "delimiter", "header_rows", "time_column", "time_unit", "rate", "max_gap"}
SENSOR_MAPPING_KEYS = {"columns", "signs", "unit", "tilt"}
MAX_GRID = 10**8    # points of a resampling grid: beyond it recording.rate is a mistake


@dataclass(frozen=True)
class SensorMapping:
    name: str
    kind: str
    columns: tuple
    signs: tuple
    scale: float
    tilt: float


@dataclass(frozen=True)
class RawFormat:
    bids: bool = False        # BIDS motion TSV: tab-separated, one header line, no time column
    delimiter: str = ","
    header_rows: int = 1
    time_column: object = 1
    time_scale: float = 1.0
    rate: float | None = None
    max_gap: float | None = None
    sensors: tuple = field(default_factory=tuple)


def _col(v, where):
    if isinstance(v, bool) or not isinstance(v, (int, str)) or (isinstance(v, int) and v < 1):
        raise InputError(f"{where}: expected a 1-based column number or a header name, got {v!r}")
    return v


def format_from_dict(doc: dict, source: str) -> RawFormat | None:
    """The raw-file mapping of a layout document, or None if it declares none."""
    rec = doc.get("recording")
    layout_sensors = doc.get("sensors", [])
    if not isinstance(layout_sensors, list):
        raise InputError(f"{source}: 'sensors' must be an array of tables [[sensors]]")
    mapped = [s for s in layout_sensors if isinstance(s, dict) and "columns" in s]
    if rec is None:
        if mapped:
            raise InputError(f"{source}: sensors declare 'columns' but there is no [recording] table")
        return None
    if not isinstance(rec, dict):
        raise InputError(f"{source}: [recording] must be a table")
    extra = sorted(set(rec) - RECORDING_KEYS)
    if extra:
        raise InputError(f"{source}: recording: unknown key {extra[0]!r} (allowed: {', '.join(sorted(RECORDING_KEYS))})")
    layout_format = rec.get("format", "table")
    if layout_format not in ("table", "bids"):
        raise InputError(f"{source}: recording.format: expected 'table' or 'bids', got {layout_format!r}")
    if layout_format == "bids":
        clash = sorted({"delimiter", "header_rows", "time_column", "time_unit"} & set(rec))
        if clash:
            raise InputError(f"{source}: recording.{clash[0]}: not used with format = 'bids' (tab-"
                             "separated, one header line, time from the sampling frequency)")
    delim = rec.get("delimiter", "\t" if layout_format == "bids" else ",")
    if not isinstance(delim, str) or len(delim) != 1 or delim in '"\r\n':
        raise InputError(f"{source}: recording.delimiter: expected one character (not a quote or a "
                         f"line break), got {delim!r}")
    hdr = rec.get("header_rows", 1)
    if isinstance(hdr, bool) or not isinstance(hdr, int) or hdr < 0:
        raise InputError(f"{source}: recording.header_rows: expected a whole number >= 0, got {hdr!r}")
    tcol = _col(rec.get("time_column", 1), f"{source}: recording.time_column")
    tu = rec.get("time_unit", "s")
    if not isinstance(tu, str) or tu not in TIME_UNITS:
        raise InputError(f"{source}: recording.time_unit: expected one of {', '.join(TIME_UNITS)}, got {tu!r}")
    rate = rec.get("rate")
    if rate is not None and (isinstance(rate, bool) or not isinstance(rate, (int, float))
                             or not 0 < rate < math.inf):
        raise InputError(f"{source}: recording.rate: expected a positive number (Hz), got {rate!r}")
    gap = rec.get("max_gap")
    if gap is not None and (isinstance(gap, bool) or not isinstance(gap, (int, float))
                            or not 0 < gap < math.inf):
        raise InputError(f"{source}: recording.max_gap: expected a positive number (s), got {gap!r}")
    sensors = []
    for i, s in enumerate(layout_sensors):
        w = f"{source}: sensors[{i}]"
        if not isinstance(s, dict):
            raise InputError(f"{w}: expected a table")
        if not isinstance(s.get("name"), str):
            raise InputError(f"{w}.name: expected the sensor's name, got {s.get('name')!r}")
        kind = s.get("type")
        if not isinstance(kind, str) or kind not in UNITS:
            raise InputError(f"{w}.type: expected 'accelerometer' or 'gyroscope', got {kind!r}")
        if "columns" not in s:
            raise InputError(f"{w}: missing key 'columns' (the [recording] table asks every sensor for its columns)")
        n = 2 if kind == "accelerometer" else 1
        cols = s["columns"]
        if not isinstance(cols, list) or len(cols) != n:
            raise InputError(f"{w}.columns: expected {n} column{'s' if n > 1 else ''} "
                             f"({'in-plane x and y' if n == 2 else 'the in-plane rotation axis'}), got {cols!r}")
        cols = tuple(_col(c, f"{w}.columns") for c in cols)
        signs = s.get("signs", [1] * n)
        if (not isinstance(signs, list) or len(signs) != n
                or any(isinstance(v, bool) or v not in (1, -1) for v in signs)):
            raise InputError(f"{w}.signs: expected {n} values, each 1 or -1, got {signs!r}")
        if "unit" not in s:
            raise InputError(f"{w}: missing key 'unit' ({' or '.join(UNITS.get(kind, {}))})")
        unit = s["unit"]
        if not isinstance(unit, str) or unit not in UNITS.get(kind, {}):
            raise InputError(f"{w}.unit: expected {' or '.join(UNITS.get(kind, {}))} for a {kind}, got {unit!r}")
        tilt = s.get("tilt", 0.0)
        if isinstance(tilt, bool) or not isinstance(tilt, (int, float)) or not math.isfinite(tilt):
            raise InputError(f"{w}.tilt: expected an angle in rad, got {tilt!r}")
        if kind != "accelerometer" and tilt != 0.0:
            raise InputError(f"{w}.tilt: only accelerometers have an in-plane tilt")
        sensors.append(SensorMapping(s["name"], kind, cols, tuple(float(v) for v in signs),
                                     UNITS[kind][unit], float(tilt)))
    return RawFormat(layout_format == "bids", delim, hdr, tcol, TIME_UNITS[tu],
                     None if rate is None else float(rate), None if gap is None else float(gap),
                     tuple(sensors))


def format_from_toml(path) -> RawFormat | None:
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text file (a layout is UTF-8 TOML)") from None
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise InputError(f"{path}: cannot read the layout ({e})") from None
    return format_from_dict(doc, str(path))


def _resolve(col, header, width, path, what):
    """The 0-based index of a column (a 1-based number or a name of the last header line)
    among the ``width`` cells of the data rows."""
    if isinstance(col, int):
        if col > width:
            raise InputError(f"{path}: {what}: column {col} does not exist (the data rows have {width} cells)")
        return col - 1
    names = list(header)
    if col not in names:
        raise InputError(f"{path}: {what}: no column named {col!r} in the last header line")
    i = names.index(col)
    if i >= width:
        raise InputError(f"{path}: {what}: column {col!r} is column {i + 1}, but the data rows have "
                         f"{width} cells")
    return i


def read_raw(path, fmt: RawFormat, model, warn=None, grid=None):
    """(time (T,), Z (T, m) in the model's units and axes, {sensor name: RepairReport | None}).

    ``model`` is the :class:`~limbkin.model.LimbModel` whose sensors ``fmt`` maps; Z's
    columns follow ``model.channels``.  ``grid``: resample onto these times instead of the
    file's own uniform grid (to put several files on one time base; needs ``fmt.rate`` or
    ``fmt.max_gap``).
    """
    warn = warn or (lambda msg: print(f"limbkin: warning: {msg}", file=sys.stderr))
    path = Path(path)
    rows = read_rows(path, fmt.delimiter)
    head = rows[:fmt.header_rows]
    data = [(k + 1, cells) for k, cells in enumerate(rows) if k >= fmt.header_rows and not is_blank(cells)]
    if not data:
        raise InputError(f"{path}: no data rows after {fmt.header_rows} header rows")
    width = len(data[0][1])
    for n, cells in data:
        if len(cells) != width:
            raise InputError(f"{path}: row {n}: {len(cells)} cells, but the first data row (row "
                             f"{data[0][0]}) has {width} (delimiter {fmt.delimiter!r})")
    columns = list(zip(*(cells for _, cells in data)))
    lines = np.array([n for n, _ in data])
    header = [h.strip() for h in head[-1]] if head else []

    def column(idx, what, allow_missing):
        return parse_numbers(columns[idx], path, f"{idx + 1} ({what})", lines, allow_missing)

    if fmt.bids:
        from ..reference.readers import bids_time

        if not path.name.endswith("_motion.tsv"):
            raise InputError(f"{path}: recording.format = 'bids' reads a BIDS *_motion.tsv file "
                             "(its time base is in the *_motion.json beside it)")
        t, ti = bids_time(path, len(data)), 0
    else:
        ti = _resolve(fmt.time_column, header, width, path, "recording.time_column")
        t = column(ti, "time", allow_missing=False) * fmt.time_scale
    check_range(t, path, f"{ti + 1} (time)", lines, TIME_LIMIT, "a time in s")
    check_increasing(t, path, f"{ti + 1} (time)", lines)
    by_name = {m.name: m for m in fmt.sensors}
    if grid is not None:
        grid = np.asarray(grid, float)
        if not (fmt.rate or fmt.max_gap):
            raise InputError("read_raw: an explicit grid needs recording.rate or recording.max_gap")
    else:
        if fmt.rate and (t[-1] - t[0]) * fmt.rate > MAX_GRID:
            raise InputError(f"{path}: recording.rate = {fmt.rate:g} Hz puts more than {MAX_GRID:.0e} "
                             f"grid points on the {t[-1] - t[0]:g} s of the recording")
        grid = uniform_grid(t[0], t[-1], fmt.rate) if fmt.rate else t
    max_gap = fmt.max_gap or (2.5 / fmt.rate if fmt.rate else None)
    resample = fmt.rate or grid is not t
    cols, reports, notes = [], {}, []
    for sensor in model.sensors:
        name = sensor.name
        mp = by_name.get(name)
        if mp is None:
            raise InputError(f"{path}: the layout's sensor {name!r} has no 'columns' mapping")
        idx = [_resolve(c, header, width, path, f"sensor {name} columns") for c in mp.columns]
        V = np.column_stack([column(i, name, True) for i in idx])
        for i, v in zip(idx, V.T):     # in the file's unit, before scaling
            check_range(v, path, f"{i + 1} ({name})", lines, READING_LIMIT, "a reading")
        V = V * np.array(mp.signs) * mp.scale
        if mp.kind == "accelerometer":
            V = rotate(V, mp.tilt)
            h = np.hypot(V[:, 0], V[:, 1])
            mag = float(np.median(h[np.isfinite(h)])) if np.isfinite(h).any() else math.nan
            if mp.scale == 1.0 and 0.5 < mag < 2.0:
                notes.append(f"{path}: sensor {name}: median in-plane magnitude {mag:.2f} looks "
                             "like a reading in g, but the layout declares unit = 'm/s^2'")
            elif mp.scale == G0 and 50 < mag < 200:
                notes.append(f"{path}: sensor {name}: median in-plane magnitude {mag / G0:.2f} "
                             "looks like a reading in m/s^2, but the layout declares unit = 'g'")
        if resample:
            V, reports[name] = to_uniform(t, V, grid, max_gap)
        else:
            reports[name] = None
        cols.append(V)
    Z = np.column_stack(cols)
    n_miss = int(np.isnan(Z).any(axis=1).sum())
    if n_miss:
        notes.append(f"{path}: {n_miss} samples with missing channels: carried through and "
                     "flagged in the output (n_missing)")
    for note in notes:      # once the whole file is read: an error comes alone
        warn(note)
    return grid, Z, reports
