"""What a fleet run does to each recording: its wearer, its clock and its chunks.

A long recording is cut into *chunks* of ``chunk_s`` seconds (an hour by default) so that
one wearer-day spreads over many workers and no worker holds more than a chunk.  The cut
is the one the windowed estimation uses (:func:`limbkin.estimators.windowed.window_slices`):
each chunk's *core* is the samples whose time since the first sample falls in
``[j chunk_s, (j+1) chunk_s)``; it is estimated on the core plus ``overlap_s`` seconds of
the recording before it (a warm-up: the estimate has settled from its prior by the time
the first answered sample comes) and, for the lagged and offline modes, ``overlap_s``
after it (a smoother's answers near the end of its data would otherwise be a filter's).
Only the core's rows are written, so every sample is answered exactly once.  A recording
no longer than one chunk is one chunk, estimated exactly as ``limbkin estimate`` does.

Seeds: recording k of a run with seed S uses ``S + k`` for its first chunk (what
``limbkin estimate --seed S+k`` uses) and ``S + k + CHUNK_SEED_STRIDE * j`` for chunk j.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..estimators.windowed import window_slices

#: default chunk length (s) and the overlap each chunk is estimated with (s)
DEFAULT_CHUNK_S = 3600.0
DEFAULT_OVERLAP_S = 30.0
#: chunk j's seed is the recording's seed + CHUNK_SEED_STRIDE * j (far from the seeds of the
#: other recordings, seed + k, and of the gap segments inside a chunk, + 10007 per segment)
CHUNK_SEED_STRIDE = 1_000_003
#: a recording whose first time stamp exceeds this is taken to be stamped in UNIX seconds
UNIX_TIME_MIN = 1e8
DEFAULT_START = "2000-01-01T00:00:00Z"
_WEARER = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")


@dataclass(frozen=True)
class Chunk:
    """One task: ``run`` the slice of the recording estimated, ``keep`` the rows written
    (both positions into the whole recording), ``index`` its number in the recording and
    ``seed`` its filter seed."""

    index: int
    run: slice
    keep: slice
    seed: int


def chunks(time, mode: str, *, chunk_s: float = DEFAULT_CHUNK_S,
           overlap_s: float = DEFAULT_OVERLAP_S, seed: int = 0) -> list[Chunk]:
    """The chunks of a recording with time stamps ``time`` (module doc).

    ``mode`` decides the overlap after a core: none online (an online answer never looks
    ahead), ``overlap_s`` lagged and offline.  ``seed`` is the recording's seed.
    """
    out = []
    for j, (run, keep) in enumerate(window_slices(time, chunk_s, overlap_s)):
        if mode == "online":
            run = slice(run.start, keep.stop)
        out.append(Chunk(j, run, keep, seed + CHUNK_SEED_STRIDE * j))
    return out


def parse_start(text: str | None) -> float:
    """``--start`` (ISO 8601; no offset means UTC) as UNIX seconds."""
    text = text or DEFAULT_START
    try:
        when = datetime.fromisoformat(text)
    except ValueError:
        raise InputError(f"--start: expected an ISO 8601 time such as {DEFAULT_START}, "
                         f"got {text!r}") from None
    if when.tzinfo is None:
        when = when.replace(tzinfo=timezone.utc)
    return when.timestamp()


def utc_ns(time, start_unix: float) -> np.ndarray:
    """Each sample's UTC time as int64 nanoseconds since 1970.

    A recording stamped in UNIX seconds (first stamp above ``UNIX_TIME_MIN``) is taken as
    it is; any other is ``start_unix`` plus its time stamps.
    """
    t = np.asarray(time, float)
    base = 0.0 if len(t) and t[0] > UNIX_TIME_MIN else start_unix
    return np.round((t + base) * 1e9).astype(np.int64)


def wearer_ids(paths, wearer: str | None = None) -> list[str]:
    """The wearer ID of each recording: the file's stem, or ``wearer`` for every input (one
    wearer's recordings, e.g. a file per day: their stems then name its parts and must be
    distinct, :func:`part_source`).

    IDs name output folders (``wearer=ID``), so they must be made of letters, digits, ``.``,
    ``_`` and ``-``, and without ``wearer`` distinct.
    """
    paths = [Path(p) for p in paths]
    ids = [wearer] * len(paths) if wearer is not None else [p.stem for p in paths]
    for p, w in zip(paths, ids):
        if not _WEARER.match(w):
            raise InputError(f"{p}: wearer ID {w!r} must be letters, digits, '.', '_' or '-' "
                             "(it names the output folder wearer=ID); rename the file or give --wearer")
    seen = {}
    for p, w in zip(paths, ids):
        key = (w, p.stem)
        if key in seen:
            raise InputError(f"{p}: wearer ID {w!r} is also that of {seen[key]}: recordings "
                             "must have distinct file stems" if wearer is None else
                             f"{p}: its file stem {p.stem!r} is also that of {seen[key]}: one "
                             f"wearer's recordings must have distinct file stems (they name its parts)")
        seen[key] = p
    for p in paths:
        if wearer is not None and not _WEARER.match(p.stem):
            raise InputError(f"{p}: file stem {p.stem!r} must be letters, digits, '.', '_' or '-' "
                             f"(it names wearer {wearer}'s parts); rename the file")
    return ids


def part_source(path, wearer: str) -> str | None:
    """What names a recording's parts beside their chunk: None where the wearer is the
    file's stem (one file per wearer, parts ``part-<chunk>``), else the stem (a wearer's
    several files, parts ``part-<stem>-<chunk>``: the names do not depend on which of its
    files a run is given)."""
    stem = Path(path).stem
    return None if stem == wearer else stem
