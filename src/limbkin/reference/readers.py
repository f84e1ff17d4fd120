"""Reading motion-capture tables for :mod:`limbkin.reference` (CSV/TSV and BIDS motion).

BIDS motion (``*_motion.tsv`` with its ``*_channels.tsv`` / ``*_motion.json``): the TSV has
no time column; time is ``k / SamplingFrequency`` (from the JSON, else the channels table).
Marker position columns are found as ``NAME_POS_x`` (BIDS) or ``NAME_x``.

C3D (the motion-capture binary standard) through the maintained pure-Python ``c3d``
package: marker labels, the point rate, and each frame's positions; a marker whose
residual is negative in a frame (the C3D convention for "not seen") is missing there.
"""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import InputError


def read_table(path, delimiter=None, header_rows=1):
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: file not found")
    sep = delimiter or ("\t" if path.suffix.lower() == ".tsv" else ",")
    try:
        df = pd.read_csv(path, sep=sep, header=header_rows - 1 if header_rows else None,
                         engine="python")
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: cannot read as a table with delimiter {sep!r} ({e})") from None
    df.columns = [str(c).strip() for c in df.columns]
    return df


def numeric(part) -> np.ndarray:
    """A table column (Series) or columns (DataFrame) as floats; unreadable cells -> NaN
    (motion-capture exports mark lost samples with empty or text cells)."""
    if isinstance(part, pd.DataFrame):
        return part.apply(pd.to_numeric, errors="coerce").to_numpy(float)
    return pd.to_numeric(part, errors="coerce").to_numpy(float)


def bids_time(motion_tsv, n):
    """Time stamps of a BIDS motion TSV's n rows from its sampling frequency."""
    p = Path(motion_tsv)
    js = p.with_name(re.sub(r"_motion\.tsv$", "_motion.json", p.name))
    fs = None
    if js.exists():
        fs = json.loads(js.read_text()).get("SamplingFrequency")
    if fs is None:
        ch = p.with_name(re.sub(r"_motion\.tsv$", "_channels.tsv", p.name))
        if ch.exists():
            c = pd.read_csv(ch, sep="\t")
            if "sampling_frequency" in c:
                fs = float(pd.to_numeric(c["sampling_frequency"], errors="coerce").dropna().iloc[0])
    if not fs:
        raise InputError(f"{p}: no SamplingFrequency in {js.name} nor sampling_frequency in the "
                         "channels table: the BIDS motion file has no time base")
    return np.arange(n) / float(fs)


def marker(df, name, path):
    for pat in ("{n}_POS_{a}", "{n}_{a}"):
        cols = [pat.format(n=name, a=a) for a in "xyz"]
        if all(c in df.columns for c in cols):
            return numeric(df[cols])
    raise InputError(f"{path}: marker {name!r}: expected columns {name}_POS_x/y/z or {name}_x/y/z")


def read_c3d(path):
    """(time (T,), {label: positions (T, 3)}) of a C3D file's markers."""
    import warnings

    import c3d

    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: file not found")
    try:
        with open(path, "rb") as fh, warnings.catch_warnings():
            warnings.simplefilter("ignore")
            r = c3d.Reader(fh)
            labels = [str(lab).strip() for lab in r.point_labels]
            frames = [pts.copy() for _, pts, _ in r.read_frames()]
            rate = float(r.point_rate)
    except (ValueError, EOFError, OSError, KeyError) as e:
        raise InputError(f"{path}: not a readable C3D file ({e})") from None
    if not frames:
        raise InputError(f"{path}: the C3D file holds no frames")
    P = np.stack(frames)                          # (T, markers, 5): x y z residual cameras
    P[P[:, :, 3] < 0, :3] = np.nan
    return np.arange(len(frames)) / rate, {lab: P[:, i, :3] for i, lab in enumerate(labels)}
