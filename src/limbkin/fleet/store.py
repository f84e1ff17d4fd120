"""The fleet's output: a Parquet dataset partitioned by wearer and day, and its manifest.

Layout (read by ``limbkin summarize`` and anything that reads Hive-partitioned Parquet)::

    OUT/manifest.json
    OUT/wearer=<ID>/day=<YYYY-MM-DD>/part-<chunk>.parquet

Every part holds the rows of one chunk (:mod:`limbkin.fleet.plan`) that fall on one UTC
day, with the columns of :data:`COLUMNS`: ``time`` (s, as in the recording), ``utc``
(timestamp[ns, UTC]), the six states and their standard deviations, ``n_missing``,
``flags`` (the bits of :data:`limbkin.health.FLAG_BITS`) and ``nis``.

A part is written under a hidden temporary name and renamed into place (atomic on one file
system), and only then entered in the manifest, itself rewritten to a temporary file and
renamed.  A part counts as complete only when the manifest has its entry for the same run
settings and the file on disk has the rows and the SHA-256 the entry records: a crash at
any point leaves at worst a part that is redone, never a half-written one taken as done.
Each entry also records ``input_span``, the UTC nanoseconds of its input's first and last
sample, so that a later run refuses another file of the wearer that overlaps it in time
(its samples would be stored twice).
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ..errors import InputError
from ..model.kinematics import STATE_NAMES

SD_COLUMNS = tuple(f"{c}_sd" for c in STATE_NAMES)
#: the columns of every part, in order, with their Arrow types (the contract with readers)
COLUMNS = (("time", pa.float64()), ("utc", pa.timestamp("ns", tz="UTC")),
           *((c, pa.float64()) for c in STATE_NAMES), *((c, pa.float64()) for c in SD_COLUMNS),
           ("n_missing", pa.int64()), ("flags", pa.int64()), ("nis", pa.float64()))
SCHEMA = pa.schema(list(COLUMNS))
MANIFEST = "manifest.json"
MANIFEST_FORMAT = 1
#: the manifest fields that say which run made a part; a part is reused only when all match
RUN_FIELDS = ("method", "transition", "mode", "layout", "limbkin", "seed", "input_sha256",
              "chunk_s", "overlap_s", "particles", "options", "screening", "start")


def sha256_file(path, block: int = 1 << 20) -> str:
    """The SHA-256 of a file's bytes (hex)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while data := fh.read(block):
            h.update(data)
    return h.hexdigest()


def part_path(wearer: str, day: str, chunk: int, source: str | None = None) -> str:
    """A part's path relative to the output folder: ``part-<chunk>``, or
    ``part-<source>-<chunk>`` for one of a wearer's several recordings
    (:func:`limbkin.fleet.plan.part_source`)."""
    name = f"{chunk:05d}" if source is None else f"{source}-{chunk:05d}"
    return f"wearer={wearer}/day={day}/part-{name}.parquet"


def day_of(utc_ns) -> np.ndarray:
    """The UTC day (``YYYY-MM-DD``) of each int64 nanosecond time."""
    return np.datetime_as_string(np.asarray(utc_ns, "datetime64[ns]").astype("datetime64[D]"))


def table(rows: dict, utc_ns) -> pa.Table:
    """The Arrow table of a chunk's rows: ``rows`` as returned by
    :func:`limbkin.fleet.batch.estimate_chunk` (time, mean, sd, n_missing, flags, nis)."""
    cols = {"time": rows["time"], "utc": pa.array(np.asarray(utc_ns, np.int64), pa.int64())
            .cast(pa.timestamp("ns", tz="UTC"))}
    cols.update({c: rows["mean"][:, i] for i, c in enumerate(STATE_NAMES)})
    cols.update({c: rows["sd"][:, i] for i, c in enumerate(SD_COLUMNS)})
    cols.update(n_missing=np.asarray(rows["n_missing"], np.int64),
                flags=np.asarray(rows["flags"], np.int64), nis=np.asarray(rows["nis"], float))
    arrays = [v if isinstance(v, pa.Array) else pa.array(v, t)
              for (c, t), v in zip(COLUMNS, (cols[c] for c, _ in COLUMNS))]
    return pa.Table.from_arrays(arrays, schema=SCHEMA)


class Store:
    """An output folder: writes parts atomically and keeps the manifest (module doc).

    One process (the run's client) writes a store; workers only compute.
    """

    def __init__(self, root):
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.manifest_path = self.root / MANIFEST
        self.parts = self.read_manifest()

    def read_manifest(self) -> dict:
        """The manifest's entries {relative path: entry}; empty for a new folder."""
        if not self.manifest_path.exists():
            return {}
        try:
            doc = json.loads(self.manifest_path.read_text())
            parts = doc["parts"]
            if not isinstance(parts, dict):
                raise TypeError
        except (ValueError, KeyError, TypeError):
            raise InputError(f"{self.manifest_path}: not a limbkin fleet manifest (expected JSON "
                             "with 'parts'); choose another output folder") from None
        return parts

    def check_settings(self, wearer: str, run: dict, source: str | None = None) -> None:
        """Refuse to mix runs: every entry of ``wearer`` already in the manifest must have
        the run fields of ``run`` (else an InputError naming the field that differs; the
        input's checksum only against the entries of the same input), and the entries of
        the same input must have the names ``source`` gives them (:func:`part_path`; a
        store whose parts of a file an earlier limbkin named otherwise would get every
        sample twice)."""
        for rel, e in self.parts.items():
            if e.get("wearer") != wearer:
                continue
            same = e.get("input") == run.get("input")
            if same and rel != part_path(wearer, e.get("day"), e.get("chunk", -1), source):
                raise InputError(
                    f"{self.manifest_path}: {run.get('input')} was written for wearer {wearer} "
                    f"as {Path(rel).name}, this run names its parts "
                    f"{'part-' + source + '-<chunk>' if source else 'part-<chunk>'}; "
                    "write to another output folder (or remove this one)")
            for k in RUN_FIELDS:
                if k == "input_sha256" and not same:
                    continue
                if k in run and k != "seed" and e.get(k) != run[k]:
                    raise InputError(
                        f"{self.manifest_path}: wearer {wearer} was run with {k} = "
                        f"{json.dumps(e.get(k))}, this run has {json.dumps(run[k])}; "
                        "write to another output folder (or remove this one)")

    def input_spans(self, wearer: str, path, sha256: str) -> list:
        """[(first, last, input)]: the UTC nanoseconds of the first and last sample of each
        input already written for ``wearer`` (its entries' ``input_span``) but the file at
        ``path`` with checksum ``sha256`` itself (the same path, or the same bytes under the
        same stem: a rerun that resumes).  Entries written before limbkin recorded the spans
        have none and are not listed."""
        seen = {}
        for e in self.parts.values():
            span, inp = e.get("input_span"), str(e.get("input"))
            if e.get("wearer") != wearer or span is None or inp == str(path):
                continue
            if e.get("input_sha256") == sha256 and Path(inp).stem == Path(path).stem:
                continue
            seen.setdefault(inp, (int(span[0]), int(span[1])))
        return [(a, b, inp) for inp, (a, b) in seen.items()]

    def complete(self, rel: str, run: dict, rows: int) -> bool:
        """True if part ``rel`` is on disk, entered for these run settings, with ``rows``
        rows and the recorded SHA-256 (checked by reading the file)."""
        e = self.parts.get(rel)
        path = self.root / rel
        if (e is None or not e.get("complete") or e.get("rows") != rows
                or any(e.get(k) != v for k, v in run.items()) or not path.is_file()):
            return False
        return sha256_file(path) == e.get("sha256")

    def write(self, rel: str, tab: pa.Table, entry: dict) -> None:
        """Write part ``rel`` (temporary file, then rename), then enter it in the manifest."""
        path = self.root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.tmp")
        pq.write_table(tab, tmp)
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        self.parts[rel] = {**entry, "rows": tab.num_rows, "sha256": sha256_file(path),
                           "complete": True}
        self.save()

    def summary(self) -> dict:
        """The manifest's top-level fields: each run field shared by the parts (``method``,
        ``transition``, ``mode``, ``limbkin``; ``layout`` as its name), several values
        joined by commas."""
        out = {}
        for k in ("method", "transition", "mode", "layout", "limbkin"):
            vals = [e.get(k) for e in self.parts.values()]
            vals = [v["name"] if isinstance(v, dict) else v for v in vals if v is not None]
            if vals:
                out[k] = ",".join(sorted(set(map(str, vals))))
        return out

    def save(self) -> None:
        """Rewrite the manifest atomically (temporary file, then rename)."""
        tmp = self.manifest_path.with_name(f".{MANIFEST}.tmp")
        doc = {"format": MANIFEST_FORMAT, **self.summary(), "parts": dict(sorted(self.parts.items()))}
        tmp.write_text(json.dumps(doc, indent=1) + "\n")
        os.replace(tmp, self.manifest_path)


def part_files(root) -> list[Path]:
    """The complete parts of an output folder, as the manifest lists them (sorted)."""
    root = Path(root)
    parts = Store(root).parts
    return [root / rel for rel, e in sorted(parts.items()) if e.get("complete")]


def read_parts(root):
    """The whole output as one pandas DataFrame, with ``wearer`` and ``day`` columns."""
    import pandas as pd

    frames = []
    for path in part_files(root):
        df = pq.read_table(path).to_pandas()
        df.insert(0, "day", path.parent.name.removeprefix("day="))
        df.insert(0, "wearer", path.parent.parent.name.removeprefix("wearer="))
        frames.append(df)
    if not frames:
        return pd.DataFrame(columns=["wearer", "day", *(c for c, _ in COLUMNS)])
    return pd.concat(frames, ignore_index=True)
