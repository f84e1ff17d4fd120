"""Export to OpenSim's motion format (``.mot``), so estimates open in biomechanics tools.

A ``.mot`` file is an OpenSim *Storage* text file: a header (name, ``version=1``,
``nRows``, ``nColumns``, ``inDegrees=yes``, ``endheader``), a tab-separated row of column
labels starting with ``time``, then one row per sample.  limbkin writes the two planar
angles as OpenSim coordinates, in degrees:

* phi1 -> ``arm_flex_<side>`` (shoulder flexion, positive forward: the same sign as phi1);
* phi2 -> ``elbow_flex_<side>`` (elbow flexion, 0 = straight: the same sign as phi2),

the coordinate names of OpenSim's upper-limb models (e.g. *arm26*, the full-body models).
Samples whose angle is not finite are written as NaN, which OpenSim reads as missing.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError


def write_mot(path, time, phi1, phi2, side: str = "r", name: str = "limbkin"):
    if side not in ("r", "l"):
        raise InputError(f"side: expected 'r' or 'l', got {side!r}")
    time = np.asarray(time, float)
    cols = np.column_stack([time, np.degrees(phi1), np.degrees(phi2)])
    labels = ["time", f"arm_flex_{side}", f"elbow_flex_{side}"]
    path = Path(path)
    if not path.parent.exists():
        raise InputError(f"{path}: folder {path.parent} does not exist")
    with open(path, "w", newline="\n") as fh:
        fh.write(f"{name}\nversion=1\nnRows={len(time)}\nnColumns={len(labels)}\n"
                 "inDegrees=yes\nendheader\n")
        fh.write("\t".join(labels) + "\n")
        for row in cols:
            fh.write("\t".join(f"{v:.8f}" if np.isfinite(v) else "NaN" for v in row) + "\n")


def read_mot(path):
    """(labels, values (T, k), in_degrees) of a ``.mot`` / ``.sto`` file (for checks)."""
    lines = Path(path).read_text().splitlines()
    try:
        end = next(i for i, l in enumerate(lines) if l.strip().lower() == "endheader")
    except StopIteration:
        raise InputError(f"{path}: no 'endheader' line: not an OpenSim storage file") from None
    header = {k.strip().lower(): v.strip() for k, _, v in
              (l.partition("=") for l in lines[:end] if "=" in l)}
    labels = lines[end + 1].split("\t")
    values = np.array([[float(v) for v in l.split("\t")] for l in lines[end + 2:] if l.strip()])
    return labels, values.reshape(-1, len(labels)), header.get("indegrees", "no") == "yes"
